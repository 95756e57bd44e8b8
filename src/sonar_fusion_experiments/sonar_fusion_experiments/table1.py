"""``table1``: the paper's Table 1 reproduced, with seeded intervals and paper-style figures.

For each world and rule: simulate the ring at ``--points`` random points, fuse the same readings
with every rule (same sensor model), plan the world's 30 start/goal pairs with A* on each map and
report Sum Len(P), Sum alpha_d(P) (eq. 20, gamma 1.2), fitness (eq. 19), paths found, cells
of the paths on true obstacles, unsafe paths (true clearance below the robot radius) and the
smallest true clearance, next to the paper's numbers. Writes DIR/table1.md,
DIR/table1.json and PNG figures.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, replace
from pathlib import Path

from astar_planner.astar import PlannerConfig
from fusion_mapper.grids import DEFAULT_DOMBI_LAMBDA
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.world import BUNDLED_WORLDS, load_world
from sonar_sim.simulate import Noise

from .echo_models import AXIS_FOV_SCALE, model_for_echo
from .experiment import LASER_STRIDE, SENSORS, run
from .figures import figures
from .report import markdown
from .statistics import summarise


def _parser() -> argparse.ArgumentParser:
    """The command line's options."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0].strip('`'))
    parser.add_argument('--out', type=Path, default=Path('out/table1'), help='output folder')
    parser.add_argument('--seeds', type=int, default=1, help='number of seeds (mean and 95%% interval)')
    parser.add_argument('--seed', type=int, default=1, help='first seed')
    parser.add_argument('--points', type=int, default=4500, help='sensing points per run')
    parser.add_argument('--world', default=','.join(BUNDLED_WORLDS), help='comma-separated worlds or map YAMLs')
    parser.add_argument('--rules', default=','.join(RULES), help='comma-separated rules')
    parser.add_argument('--range-noise', type=float, default=Noise().range_std, help='range noise std (m)')
    parser.add_argument('--bearing-noise', type=float, default=math.degrees(Noise().bearing_std),
                        help='direction noise std (deg)')
    parser.add_argument('--echo-model', choices=('axis', 'cone'), default='axis')
    parser.add_argument('--dombi-lambda', type=float, default=DEFAULT_DOMBI_LAMBDA)
    base = SonarModel()
    parser.add_argument('--k-e', type=float, default=base.k_e, help='sensor model k_E (same for every rule)')
    parser.add_argument('--k-o', type=float, default=base.k_o, help='sensor model k_O')
    parser.add_argument('--delta-r', type=float, default=base.delta_r, help='sensor model delta_r (m)')
    parser.add_argument('--fov-scale', type=float, default=None,
                        help="the model's cone as a fraction of the field of view (default: the echo model's, "
                             f"{AXIS_FOV_SCALE} for axis, 1 for cone)")
    parser.add_argument('--lethal', type=float, default=PlannerConfig().lethal_threshold,
                        help='map value from which a cell is blocked (default 0.65, as map_saver)')
    parser.add_argument('--cost-weight', type=float, default=PlannerConfig().cost_weight,
                        help='w in step cost = length x (1 + w p)')
    parser.add_argument('--bag', default=None,
                        help='comma-separated bags, one per --world, to map from instead of simulating')
    parser.add_argument('--sensors', choices=SENSORS, default='sonar',
                        help='sonar (the paper\'s ring), laser (a Hokuyo-like scanner at the same points) or both')
    parser.add_argument('--laser-stride', type=int, default=LASER_STRIDE,
                        help='fuse every n-th of the 751 laser beams (the beam widens to n steps)')
    parser.add_argument('--no-figures', action='store_true')
    parser.add_argument('--convergence', action='store_true',
                        help='instead of the table: fitness, pairs found and cells known after every --step sensing '
                        'points, per rule (convergence.json, convergence_<world>.png)')
    parser.add_argument('--step', type=int, default=250, help='--convergence: sensing points between measurements')
    return parser


def _bag_source(parser: argparse.ArgumentParser, bag: str, worlds: list, seeds: list[int], model: SonarModel):
    """readings_for(world, seed) of --bag: one bag per world, read once (the parser exits on a bad one)."""
    from fusion_mapper.bag_replay import BagError
    from fusion_mapper.bag_to_map import bag_readings
    bags = bag.split(',')
    if len(bags) != len(worlds) or len(seeds) != 1:
        parser.error('--bag needs one bag per --world and a single seed')
    try:
        by_world = {w.name: bag_readings(b, model=model) for w, b in zip(worlds, bags, strict=True)}
    except BagError as exc:
        parser.exit(2, f'table1: {exc}\n')

    def readings_for(world, seed, by_world=by_world):
        return by_world[world.name]
    return readings_for


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``ros2 run sonar_fusion_experiments table1``, or ``table1`` in the venv)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.points < 1 or args.laser_stride < 1:
        parser.error('--seeds, --points and --laser-stride must be >= 1')
    if args.convergence and (args.bag or args.step < 1):
        parser.error('--convergence simulates its readings (not with --bag) and needs --step >= 1')
    if args.bag and args.sensors != 'sonar':
        parser.error('--sensors laser|both simulates the laser, --bag reads sonar readings: choose one')
    rules = tuple(r for r in args.rules.split(',') if r)
    bad = [r for r in rules if r not in RULES]
    if bad:
        parser.error(f'unknown rule(s) {", ".join(bad)}; choose from {", ".join(RULES)}')
    try:
        worlds = [load_world(w) for w in args.world.split(',') if w]
        noise = Noise(range_std=args.range_noise, bearing_std=math.radians(args.bearing_noise))
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    missing = [w.name for w in worlds if len(w.pairs) == 0]
    if missing:
        parser.error(f'world(s) {", ".join(missing)} have no start/goal pairs (<world>_pairs.yaml; make_pairs)')
    seeds = list(range(args.seed, args.seed + args.seeds))
    try:
        model = replace(model_for_echo(args.echo_model), k_e=args.k_e, k_o=args.k_o,
                        delta_r=args.delta_r)
        if args.fov_scale is not None:
            model = replace(model, fov_scale=args.fov_scale)
        config = PlannerConfig(lethal_threshold=args.lethal, cost_weight=args.cost_weight)
    except ValueError as exc:
        parser.error(str(exc))
    readings_for = _bag_source(parser, args.bag, worlds, seeds, model) if args.bag else None
    t0 = time.perf_counter()
    if args.convergence:
        return _convergence(args, worlds, rules, seeds, noise, model, config, t0)
    results = run(worlds, rules, seeds, points=args.points, noise=noise, echo_model=args.echo_model, model=model,
                  dombi_lambda=args.dombi_lambda, config=config, readings_for=readings_for, sensors=args.sensors,
                  laser_stride=args.laser_stride)
    doc = summarise(results, seeds)
    doc['settings'] = {'bag': args.bag, 'points': args.points, 'echo_model': args.echo_model,
                       'sensors': args.sensors, 'laser_stride': args.laser_stride,
                       'range_noise_m': args.range_noise,
                       'bearing_noise_deg': args.bearing_noise, 'dombi_lambda': args.dombi_lambda,
                       'sensor_model': asdict(model), 'planner': asdict(config)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'table1.json').write_text(json.dumps(doc, indent=1))
    table = markdown(doc)
    (args.out / 'table1.md').write_text(table)
    if not args.no_figures:
        for world in worlds:
            figures(args.out, world, {r: results[world.name][r][0] for r in rules})
    print(table, flush=True)
    print(f'wrote {args.out}/table1.md, table1.json{"" if args.no_figures else ", fig_*.png"} '
          f'({time.perf_counter() - t0:.1f} s)')
    return 0


def _convergence(args, worlds, rules, seeds, noise, model, config, t0: float) -> int:
    from .convergence import convergence, figure
    doc = convergence(worlds, rules, seeds, points=args.points, step=args.step, noise=noise,
                      echo_model=args.echo_model, model=model, dombi_lambda=args.dombi_lambda, config=config,
                      sensors=args.sensors, laser_stride=args.laser_stride)
    doc['settings'] = {'points': args.points, 'step': args.step, 'sensors': args.sensors,
                       'echo_model': args.echo_model, 'sensor_model': asdict(model), 'planner': asdict(config)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'convergence.json').write_text(json.dumps(doc, indent=1))
    for world in worlds:
        entry = doc['worlds'][world.name]
        print(f'{world.name} ({args.sensors}, {len(seeds)} seeds): fitness after '
              + ', '.join(f'{int(p)}' for p in entry['points'][::4]) + ' sensing points')
        for rule, values in entry['rules'].items():
            print(f'  {rule:16s} ' + ' '.join(f'{v:.3f}' for v in values['fitness']['mean'][::4])
                  + f'   found at the end {values["found"]["mean"][-1]:.1f}')
        if not args.no_figures:
            figure(doc, world.name, args.out,
                   f'{world.name}, {args.sensors}: {len(seeds)} seeds, mean and 95% interval')
    print(f'wrote {args.out}/convergence.json{"" if args.no_figures else ", convergence_*.png"} '
          f'({time.perf_counter() - t0:.1f} s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
