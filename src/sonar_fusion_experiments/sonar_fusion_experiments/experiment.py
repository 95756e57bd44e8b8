"""Table 1's runs: for each world, seed and rule, simulate (or read) the readings, fuse, plan, evaluate."""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from astar_planner.astar import PlannerConfig
from astar_planner.metrics import MapEvaluation, PathMetrics, TrueMapDistances, evaluate_map
from fusion_mapper.laser import scan_readings
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.geometry import compose
from sonar_fusion_common.readings import Readings, Scans
from sonar_fusion_common.world import World
from sonar_sim.laser import Laser, laser_rng, measure_laser
from sonar_sim.simulate import Noise, simulate

from .echo_models import model_for_echo
from .pipeline import fuse_readings

SENSORS = ('sonar', 'laser', 'both')
LASER_STRIDE = 5          # table1 fuses every 5th beam of the 751 (1.8 degree beams): 151 per scan
@dataclass
class Cell:
    """One (world, rule, seed) run."""

    evaluation: MapEvaluation
    map: np.ndarray


def run(worlds: list[World], rules: tuple[str, ...], seeds: list[int], *, points: int, noise: Noise,
        echo_model: str, model: SonarModel | None, dombi_lambda: float, config: PlannerConfig,
        progress: bool | None = None, readings_for=None, sensors: str = 'sonar', laser: Laser | None = None,
        laser_stride: int = LASER_STRIDE, laser_model: SonarModel | None = None) -> dict[str, dict[str, list[Cell]]]:
    """Every (world, rule, seed): simulate (or take ``readings_for(world, seed)``), fuse, evaluate.

    ``sensors``: ``sonar`` (the paper's ring), ``laser`` (a scanner at the same sensing points,
    every ``laser_stride``-th beam) or ``both`` fused into one grid. The sonar readings of a seed
    are the same whatever ``sensors`` says (the laser draws its noise from a stream of its own)."""
    if sensors not in SENSORS:
        raise ValueError(f'sensors must be one of {", ".join(SENSORS)}, got "{sensors}"')
    out: dict[str, dict[str, list[Cell]]] = {w.name: {r: [] for r in rules} for w in worlds}
    model = model if model is not None else model_for_echo(echo_model)
    laser = laser if laser is not None else Laser()
    enabled = sys.stderr.isatty() if progress is None else progress
    with tqdm(total=len(worlds) * len(seeds) * len(rules), desc='table1', disable=not enabled, file=sys.stderr,
              leave=True) as bar:
        for world in worlds:
            truth = TrueMapDistances(world)
            for seed in seeds:
                scans: Scans | None = None
                if readings_for:
                    readings = readings_for(world, seed)
                else:
                    scans = simulate(world, num_points=points, seed=seed, noise=noise, echo_model=echo_model)
                    readings = Readings.from_scans(scans)
                beams = None
                if sensors != 'sonar':
                    if scans is None:
                        raise ValueError('--sensors laser|both simulates the laser: not with --bag')
                    beams = simulated_laser_readings(world, scans.poses, laser, seed, laser_stride)
                fused = fuse_readings(None if sensors == 'laser' else readings, world, rules, model, dombi_lambda,
                                      laser=beams, laser_model=laser_model)
                for rule, res in fused.items():
                    ev = evaluate_map(res.map, world, config=config, truth=truth)
                    out[world.name][rule].append(Cell(ev, res.map))
                    bar.set_postfix_str(f'{world.name} {rule} seed {seed}', refresh=False)
                    bar.update()
                _common_sums(out[world.name], rules)
    return out


def simulated_laser_readings(world: World, poses: np.ndarray, laser: Laser, seed: int, stride: int) -> Readings:
    """The scanner fired at the sonar's sensing ``poses``: its beams (every ``stride``-th) as readings."""
    ranges = measure_laser(world, laser, poses, laser_rng(seed))
    sensor = compose(poses, laser.mount)[:, 0]
    return scan_readings(sensor, laser.angle_min, laser.angle_increment, ranges, laser.range_min, laser.range_max,
                         stride=stride)


def _common_sums(cells: dict[str, list[Cell]], rules: tuple[str, ...]) -> None:
    """Sums over the pairs that every rule with any path found (in this seed): rules then compare
    on the same paths. Rules that found no path at all are left out of the intersection."""
    latest = [cells[r][-1].evaluation for r in rules]
    planners = [ev for ev in latest if ev.found] or latest
    common = [i for i in range(latest[0].pairs) if all(ev.plans[i] is not None for ev in planners)]
    for ev in latest:
        ev.common = len(common) if ev.found else 0
        ev.sum_length_common_m = sum(_found(ev, i).length_m for i in common) if ev.found else 0.0
        ev.sum_alpha_common = sum(_found(ev, i).alpha for i in common) if ev.found else 0.0


def _found(ev: MapEvaluation, i: int) -> PathMetrics:
    """The metrics of pair ``i``'s path, which ``ev`` found (a plan and its metrics are None together)."""
    m = ev.path_metrics[i]
    assert m is not None
    return m
