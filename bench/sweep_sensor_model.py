"""Sweep the inverse sonar model's constants on the lab world and print a table (README: "sweep").

Every rule fuses the same readings with the same model. The score is the mean over the four
rules of (f_B + f_P) / 2: fitness over free cells and over obstacle perimeters weighed equally,
because eq. 19 alone is dominated by free cells (an all-free map already scores ~0.93 there).
The sweep uses seed 100, which Table 1 never uses.

    python bench/sweep_sensor_model.py [--quick]
"""
from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.world import load_world
from sonar_fusion_experiments.pipeline import fuse_readings
from sonar_sim.simulate import simulate

SEED = 100


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='a small grid of values')
    parser.add_argument('--echo-model', default='axis', choices=('axis', 'cone'))
    args = parser.parse_args()
    world = load_world('lab')
    readings = Readings.from_scans(simulate(world, seed=SEED, echo_model=args.echo_model))
    k_es = (0.2, 0.5) if args.quick else (0.1, 0.2, 0.3, 0.45, 0.6, 0.8)
    k_os = (0.9,) if args.quick else (0.5, 0.7, 0.9, 1.0)
    drs = (0.15,) if args.quick else (0.1, 0.15, 0.25)
    clears = (True, False)
    rows = []
    t0 = time.perf_counter()
    print(f'{"k_E":>5} {"k_O":>5} {"dr":>5} {"clear":>5} | ' + ' '.join(f'{r[:11]:>11}' for r in RULES)
          + ' |  score  (each rule: f_total/f_B/f_P -> (f_B+f_P)/2)')
    for k_e, k_o, dr, clear in itertools.product(k_es, k_os, drs, clears):
        model = SonarModel(k_e=k_e, k_o=k_o, delta_r=dr, clear_on_max_reading=clear)
        res = fuse_readings(readings, world, RULES, model)
        balanced = [(r.fitness.free + r.fitness.perimeter) / 2 for r in res.values()]
        score = float(np.mean(balanced))
        rows.append((score, k_e, k_o, dr, clear))
        pairs = zip(res.values(), balanced, strict=True)
        cells = ' '.join(f'{r.fitness.total:.2f}/{b:.2f}'.rjust(11) for r, b in pairs)
        print(f'{k_e:5.2f} {k_o:5.2f} {dr:5.2f} {str(clear):>5} | {cells} | {score:.4f}', flush=True)
    best = max(rows)
    print(f'best: k_E={best[1]} k_O={best[2]} delta_r={best[3]} clear_on_max_reading={best[4]} '
          f'score={best[0]:.4f} ({time.perf_counter() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
