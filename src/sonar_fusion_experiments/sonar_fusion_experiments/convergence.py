"""``table1 --convergence``: how fast each rule's map gets good, as the robot senses.

For each world, seed and rule, the readings of Table 1's run are fused ``step`` sensing points at a
time (one grid per rule, as table1 fuses them); after every step: the fitness (eq. 19), the
planner's pairs found (of the world's 30) and the fraction of the map's cells known (touched by a
reading). Writes DIR/convergence.json (mean and 95% interval over seeds at every step) and
DIR/convergence_<world>.png (one curve per rule, the interval shaded).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from astar_planner.astar import PlannerConfig
from astar_planner.metrics import TrueMapDistances, evaluate_map
from fusion_mapper.grids import fuse_together, make_grid
from fusion_mapper.laser import fuse_beams
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.fitness import fitness
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.world import World
from sonar_sim.laser import Laser
from sonar_sim.simulate import Noise, simulate

from .experiment import LASER_STRIDE, simulated_laser_readings
from .statistics import _interval

STEP = 250                  # sensing points between two measurements
MEASURES = ('fitness', 'found', 'known')


def _upto(readings: Readings, points: int) -> int:
    """Index of the first reading of sensing point ``points`` (readings are in sensing order)."""
    return int(np.searchsorted(readings.scan, points))


def curves(world: World, rules: tuple[str, ...], seed: int, *, points: int, step: int = STEP, noise: Noise,
           echo_model: str, model: SonarModel, dombi_lambda: float, config: PlannerConfig, sensors: str = 'sonar',
           laser_stride: int = LASER_STRIDE, truth: TrueMapDistances | None = None,
           bar=None) -> dict[str, dict[str, list[float]]]:
    """One seed's curves: rule -> measure -> values after each step (and ``points`` -> the steps)."""
    scans = simulate(world, num_points=points, seed=seed, noise=noise, echo_model=echo_model)
    sonar = None if sensors == 'laser' else Readings.from_scans(scans)
    beams = None if sensors == 'sonar' else simulated_laser_readings(world, scans.poses, Laser(), seed, laser_stride)
    grids = [make_grid(rule, world.geometry, model, dombi_lambda=dombi_lambda) for rule in rules]
    truth = truth if truth is not None else TrueMapDistances(world)
    out: dict[str, dict[str, list[float]]] = {r: {m: [] for m in MEASURES} for r in rules}
    steps = [*range(step, points, step), points]
    done_sonar = done_laser = 0
    for k in steps:
        if sonar is not None:
            end = _upto(sonar, k)
            if end > done_sonar:
                fuse_together(grids, sonar.subset(slice(done_sonar, end)))
            done_sonar = end
        if beams is not None:
            end = _upto(beams, k)
            for grid in grids:
                if end > done_laser:
                    fuse_beams(grid, beams.subset(slice(done_laser, end)))
            done_laser = end
        for rule, grid in zip(rules, grids, strict=True):
            prob = grid.map()
            ev = evaluate_map(prob, world, config=config, truth=truth)
            out[rule]['fitness'].append(fitness(prob, world).total)
            out[rule]['found'].append(float(ev.found))
            out[rule]['known'].append(float(grid.seen().mean()))
            if bar is not None:
                bar.update()
    out['points'] = {'steps': [float(s) for s in steps]}
    return out


def convergence(worlds: list[World], rules: tuple[str, ...], seeds: list[int], *, points: int, step: int = STEP,
                **kwargs) -> dict:
    """The JSON document: per world, the steps and, per rule and measure, the mean, the 95%
    interval and every seed's values at each step."""
    doc: dict = {'seeds': seeds, 'step': step, 'worlds': {}}
    steps = len([*range(step, points, step)]) + 1
    with tqdm(total=len(worlds) * len(seeds) * len(rules) * steps, desc='convergence', file=sys.stderr,
              disable=not sys.stderr.isatty()) as bar:
        for world in worlds:
            truth = TrueMapDistances(world)
            runs = [curves(world, rules, seed, points=points, step=step, truth=truth, bar=bar, **kwargs)
                    for seed in seeds]
            entry: dict = {'points': runs[0]['points']['steps'], 'rules': {}}
            for rule in rules:
                entry['rules'][rule] = {}
                for m in MEASURES:
                    per_seed = [run[rule][m] for run in runs]
                    stats = [_interval(list(col)) for col in zip(*per_seed, strict=True)]
                    entry['rules'][rule][m] = {'mean': [s[0] for s in stats], 'ci95': [s[1] for s in stats],
                                               'per_seed': per_seed}
            doc['worlds'][world.name] = entry
    return doc


def figure(doc: dict, world: str, out: Path, title: str = '') -> Path:
    """convergence_<world>.png: fitness, pairs found and cells known against sensing points."""
    return figure_rows([('', doc)], world, out / f'convergence_{world}.png',
                       title or f'{world}: {len(doc["seeds"])} seeds, mean and 95% interval')


def figure_rows(rows: list[tuple[str, dict]], world: str, path: Path, title: str) -> Path:
    """One row of the three measures per (label, convergence document), e.g. one per sensor set."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(rows), 3, figsize=(13, 3.4 * len(rows)), squeeze=False)
    labels = {'fitness': 'fitness (eq. 19)', 'found': 'pairs found (of 30)', 'known': 'cells known (fraction)'}
    for row, (label, doc) in zip(axes, rows, strict=True):
        entry = doc['worlds'][world]
        x = np.array(entry['points'])
        for ax, m in zip(row, MEASURES, strict=True):
            for rule, values in entry['rules'].items():
                mean = np.array(values[m]['mean'])
                lo, hi = np.array(values[m]['ci95']).T
                if m != 'fitness':                # a t-interval of 3 seeds may reach past what can be
                    top = 30 if m == 'found' else 1
                    lo, hi = np.clip(lo, 0, top), np.clip(hi, 0, top)
                ax.plot(x, mean, label=rule)
                ax.fill_between(x, lo, hi, alpha=0.2)
            ax.set_title(f'{label}: {labels[m]}' if label else labels[m])
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('sensing points')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m sonar_fusion_experiments.convergence OUT.png WORLD LABEL=convergence.json ...``:
    one figure of several runs (e.g. sonar, laser, both), one row each."""
    import json
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 3:
        raise SystemExit(__doc__.splitlines()[0] + '\nusage: convergence OUT.png WORLD LABEL=convergence.json ...')
    out, world = Path(args[0]), args[1]
    rows = [(label, json.loads(Path(file).read_text())) for label, file in (a.split('=', 1) for a in args[2:])]
    seeds = len(rows[0][1]['seeds'])
    figure_rows(rows, world, out, f'{world}: {seeds} seeds, mean and 95% interval, every '
                f'{rows[0][1]["step"]} sensing points')
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['MEASURES', 'STEP', 'convergence', 'curves', 'figure']
