"""The paper's path metrics (length, safety alpha_d of eq. 20) and the map evaluation of Table 1."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from sonar_fusion_common.fitness import Fitness, fitness, perimeter_cells
from sonar_fusion_common.world import World

from .astar import GridPlanner, Plan, PlannerConfig
from .errors import PlanError, PlanningError

GAMMA = 1.2


class TrueMapDistances:
    """Distances (m) on the TRUE map, computed once per world.

    ``to_perimeter``: from every cell centre to the nearest perimeter cell P (eq. 20's d_min);
    ``to_obstacle``: from every cell centre to the nearest obstacle cell centre (clearance).
    """

    def __init__(self, world: World):
        res = world.geometry.resolution
        perim = perimeter_cells(world.occupied & world.known, world.free)
        self.to_perimeter = ndimage.distance_transform_edt(~perim) * res
        self.to_obstacle = ndimage.distance_transform_edt(~world.occupied) * res
        self.occupied = world.occupied
        self.geometry = world.geometry

    def cells(self, points: np.ndarray) -> np.ndarray:
        """(n, 2) true-map cells (row, col) under world points, those off the true map left out
        (a map that grew beyond the true map plans there, where nothing is known to judge)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        row, col = self.geometry.world_to_cell(points[:, 0], points[:, 1])
        inside = self.geometry.contains(row, col)
        return np.stack([row[inside], col[inside]], axis=1)


def safety_alpha(cells: np.ndarray, to_perimeter: np.ndarray, gamma: float = GAMMA) -> float:
    """alpha_d(P) = sum over the path's cells of gamma^(-d_min(C)) (eq. 20), d_min in metres."""
    if not gamma > 1:
        raise ValueError(f'gamma must be > 1, got {gamma}')
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return float(np.sum(gamma ** (-to_perimeter[cells[:, 0], cells[:, 1]])))


def path_length(points: np.ndarray) -> float:
    """Length in metres of a polyline (n, 2)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.hypot(*np.diff(points, axis=0).T).sum()) if len(points) > 1 else 0.0


@dataclass(frozen=True)
class PathMetrics:
    """One planned path judged on the true map.

    ``min_clearance_m`` is the true clearance: the smallest distance from a cell centre of the
    path to a true obstacle cell centre (the true map's distance transform); the path is
    ``unsafe`` when it is below the robot's radius, i.e. the robot following it would touch an
    obstacle. Eq. 20's alpha cannot see that: a cell inside an obstacle is far from its
    perimeter and counts as safe there."""

    length_m: float
    alpha: float
    min_clearance_m: float
    collisions: int
    unsafe: bool = False

    def as_dict(self) -> dict:
        """The JSON fields of one path."""
        return {'length_m': self.length_m, 'alpha': self.alpha, 'collisions': self.collisions,
                'min_clearance_m': None if math.isinf(self.min_clearance_m) else self.min_clearance_m,
                'unsafe': self.unsafe}


def unsafe_points(points: np.ndarray, truth: TrueMapDistances,
                  robot_radius: float = PlannerConfig().robot_radius) -> np.ndarray:
    """(n,) bool: the path's points whose true clearance is below the robot's radius (those off
    the true map are not judged: False); a path is unsafe (:func:`path_metrics`) where any is."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    row, col = truth.geometry.world_to_cell(points[:, 0], points[:, 1])
    inside = truth.geometry.contains(row, col)
    out = np.zeros(len(points), dtype=bool)
    out[inside] = truth.to_obstacle[row[inside], col[inside]] < robot_radius
    return out


def path_metrics(plan: Plan, truth: TrueMapDistances, gamma: float = GAMMA,
                 robot_radius: float = PlannerConfig().robot_radius) -> PathMetrics:
    """Length, safety (eq. 20), true clearance, unsafe flag and cells on true obstacles of a plan.

    The path is judged on the true map by its world points, so the map it was planned on may
    have any extent; the parts off the true map are not judged (clearance inf if none is on it)."""
    cells = truth.cells(plan.points)
    clearance = float(truth.to_obstacle[cells[:, 0], cells[:, 1]].min()) if len(cells) else math.inf
    return PathMetrics(length_m=path_length(plan.points), alpha=safety_alpha(cells, truth.to_perimeter, gamma),
                       min_clearance_m=clearance, collisions=int(truth.occupied[cells[:, 0], cells[:, 1]].sum()),
                       unsafe=bool(clearance < robot_radius))


@dataclass
class MapEvaluation:
    """Table 1 for one map: fitness, and sums over the paths that were found."""

    fitness: Fitness
    pairs: int
    found: int = 0
    sum_length_m: float = 0.0
    sum_alpha: float = 0.0
    collisions: int = 0
    unsafe_paths: int = 0                 # paths whose true clearance is below the robot radius
    min_clearance_m: float = math.inf
    plans: list[Plan | None] = field(default_factory=list)
    path_metrics: list[PathMetrics | None] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    common: int = 0                       # set by Table 1: pairs every rule found ...
    sum_length_common_m: float = 0.0      # ... and the sums over those pairs only
    sum_alpha_common: float = 0.0

    def as_dict(self) -> dict:
        """The JSON fields of the evaluation."""
        return {'fitness': self.fitness.total, 'fitness_free': self.fitness.free,
                'fitness_perimeter': self.fitness.perimeter, 'sum_length_m': self.sum_length_m,
                'sum_alpha': self.sum_alpha, 'found': self.found, 'pairs': self.pairs,
                'collisions': self.collisions, 'unsafe_paths': self.unsafe_paths,
                'min_clearance_m': None if math.isinf(self.min_clearance_m) else self.min_clearance_m}

    def paths(self) -> list[dict | None]:
        """Per start/goal pair, the path's JSON fields (None where no path was found)."""
        return [None if m is None else m.as_dict() for m in self.path_metrics]


def evaluate_map(prob_map: np.ndarray, world: World, *, config: PlannerConfig | None = None,
                 truth: TrueMapDistances | None = None, unknown: np.ndarray | None = None,
                 gamma: float = GAMMA) -> MapEvaluation:
    """Fitness of a map and the world's start/goal pairs planned on it (Table 1's row).

    Lengths and safety are summed over the paths found; ``found`` says how many, ``unsafe_paths``
    how many of them pass closer to a true obstacle than the robot's radius.
    ``unknown`` marks never-seen cells (planned through or not, as ``config.allow_unknown``).
    """
    config = config if config is not None else PlannerConfig()
    truth = truth if truth is not None else TrueMapDistances(world)
    prob = np.asarray(prob_map, dtype=np.float64)
    if unknown is not None:
        prob = np.where(unknown, np.nan, prob)
    g = world.geometry
    planner = GridPlanner(prob, g.resolution, (g.origin_x, g.origin_y), config)
    ev = MapEvaluation(fitness=fitness(prob_map, world), pairs=len(world.pairs))
    for start, goal in world.pairs:
        try:
            plan = planner.plan(tuple(start), tuple(goal))
        except PlanningError as exc:
            ev.plans.append(None)
            ev.path_metrics.append(None)
            ev.errors.append(PlanError(exc.code).name)
            continue
        m = path_metrics(plan, truth, gamma, config.robot_radius)
        ev.plans.append(plan)
        ev.path_metrics.append(m)
        ev.found += 1
        ev.sum_length_m += m.length_m
        ev.sum_alpha += m.alpha
        ev.collisions += m.collisions
        ev.unsafe_paths += m.unsafe
        ev.min_clearance_m = min(ev.min_clearance_m, m.min_clearance_m)
    return ev
