"""The offline pipeline: simulate a world, fuse the readings with each rule, score the maps."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fusion_mapper.grids import DEFAULT_DOMBI_LAMBDA, FusionGrid, fuse_together, make_grid
from fusion_mapper.laser import fuse_beams
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.fitness import Fitness, fitness
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.world import World
from sonar_sim.simulate import Noise, Scans, simulate

from .echo_models import model_for_echo


@dataclass(frozen=True, eq=False)
class RuleResult:
    """One rule's grid, map and fitness."""

    rule: str
    grid: FusionGrid
    map: np.ndarray
    fitness: Fitness


def fuse_readings(readings: Readings | None, world: World, rules: tuple[str, ...] = RULES,
                  model: SonarModel | None = None, dombi_lambda: float = DEFAULT_DOMBI_LAMBDA,
                  neighbour_safe: bool = True, laser: Readings | None = None,
                  laser_model: SonarModel | None = None) -> dict[str, RuleResult]:
    """Fuse the same readings with every rule (same sensor model) and score each map.

    ``laser``: laser beams fused into the same grids with ``laser_model`` (default
    :func:`fusion_mapper.laser.laser_model`); ``readings`` may then be None (laser alone)."""
    grids = [make_grid(rule, world.geometry, model, dombi_lambda=dombi_lambda, neighbour_safe=neighbour_safe)
             for rule in rules]
    if readings is not None and grids:
        fuse_together(grids, readings)        # one listing of the cones for every rule: the same bits
    out = {}
    for rule, grid in zip(rules, grids, strict=True):
        if laser is not None:
            fuse_beams(grid, laser, laser_model)
        prob = grid.map()
        out[rule] = RuleResult(rule=rule, grid=grid, map=prob, fitness=fitness(prob, world))
    return out


def simulate_and_fuse(world: World, *, num_points: int = 4500, seed: int = 0, noise: Noise | None = None,
                      echo_model: str = 'axis', rules: tuple[str, ...] = RULES,
                      model: SonarModel | None = None,
                      dombi_lambda: float = DEFAULT_DOMBI_LAMBDA) -> tuple[Scans, dict[str, RuleResult]]:
    """Simulate ``num_points`` sensing instants in ``world`` and fuse them with each rule."""
    scans = simulate(world, num_points=num_points, seed=seed, noise=noise, echo_model=echo_model)
    model = model if model is not None else model_for_echo(echo_model)
    return scans, fuse_readings(Readings.from_scans(scans), world, rules, model, dombi_lambda)
