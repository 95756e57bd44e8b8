"""``fuse_world``: simulate a world, fuse with all four rules, print fitness, write PNG maps."""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from fusion_mapper.render import save_png
from fusion_mapper.rules import RULES
from sonar_fusion_common.world import DEFAULT_WORLD, load_world
from sonar_sim.simulate import Noise

from .pipeline import simulate_and_fuse


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.strip('`').split('\n')[0])
    parser.add_argument('--world', default=DEFAULT_WORLD, help='lab | hospital | path to a map YAML')
    parser.add_argument('--points', type=int, default=4500, help='sensing instants (default 4500)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--echo-model', choices=('axis', 'cone'), default='axis')
    parser.add_argument('--range-noise', type=float, default=Noise().range_std, help='m')
    parser.add_argument('--bearing-noise', type=float, default=math.degrees(Noise().bearing_std), help='deg')
    parser.add_argument('--rules', default=','.join(RULES), help='comma-separated rules')
    parser.add_argument('--out', type=Path, default=Path('out'), help='folder for the PNG maps')
    args = parser.parse_args(argv)
    world = load_world(args.world)
    rules = tuple(r for r in args.rules.split(',') if r)
    noise = Noise(range_std=args.range_noise, bearing_std=math.radians(args.bearing_noise))
    t0 = time.perf_counter()
    scans, results = simulate_and_fuse(world, num_points=args.points, seed=args.seed, noise=noise,
                                       echo_model=args.echo_model, rules=rules)
    elapsed = time.perf_counter() - t0
    n = scans.ranges.size
    print(f'world {world.name}: {len(scans)} sensing points x {len(scans.ring)} sonars = {n} readings, '
          f'seed {args.seed}, echo model {args.echo_model} ({elapsed:.1f} s)')
    print(f'{"rule":<16} {"fitness":>8} {"free B":>8} {"perim P":>8}  map')
    save_png(world.true_map(), args.out / f'{world.name}_true.png')
    for rule, res in results.items():
        path = save_png(res.map, args.out / f'{world.name}_{rule}.png')
        f = res.fitness
        print(f'{rule:<16} {f.total:8.4f} {f.free:8.4f} {f.perimeter:8.4f}  {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
