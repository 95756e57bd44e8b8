"""Tests for astar_planner.astar: an independent Dijkstra oracle, hand-worked cases, inflation, errors."""
from __future__ import annotations

import dataclasses
import math
from collections import Counter

import numpy as np
import pytest
from scipy import sparse
from scipy.sparse import csgraph

from astar_planner import astar
from astar_planner.astar import GridPlanner, Plan, PlannerConfig, inflate, plan_path
from astar_planner.errors import PlanError, PlanningError

SQRT2 = math.sqrt(2.0)
MOVES = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
N_RANDOM_GRIDS = 48


# ----------------------------------------------------------------------------------------------
# Independent reference implementation (plain loops, no code shared with the planner)
# ----------------------------------------------------------------------------------------------

def oracle_blocked(prob: np.ndarray, cfg: PlannerConfig, res: float) -> np.ndarray:
    """Blocked mask by brute force: every cell within robot_radius of a lethal (or banned unknown) centre."""
    unknown = np.isnan(prob) | (prob < 0)
    seeds = (~unknown & (prob >= cfg.lethal_threshold)) | (unknown & (not cfg.allow_unknown))
    rows, cols = prob.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    blocked = np.zeros(prob.shape, dtype=bool)
    for r, c in zip(*np.nonzero(seeds), strict=True):
        blocked |= np.hypot((rr - r) * res, (cc - c) * res) <= cfg.robot_radius + 1e-12
    return blocked


def oracle_multiplier(prob: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """Step-cost multiplier 1 + w * p of entering each cell (unknown -> unknown_cost_value)."""
    unknown = np.isnan(prob) | (prob < 0)
    return 1.0 + cfg.cost_weight * np.where(unknown, cfg.unknown_cost_value, prob)


def oracle_graph(blocked: np.ndarray, mult: np.ndarray, res: float) -> sparse.csr_matrix:
    """8-connected graph with our step costs and the 'either side blocked' corner rule, cell by cell."""
    rows, cols = blocked.shape
    src, dst, wgt = [], [], []
    for r in range(rows):
        for c in range(cols):
            if blocked[r, c]:
                continue
            for dr, dc in MOVES:
                r2, c2 = r + dr, c + dc
                if not (0 <= r2 < rows and 0 <= c2 < cols) or blocked[r2, c2]:
                    continue
                diagonal = dr != 0 and dc != 0
                if diagonal and (blocked[r + dr, c] or blocked[r, c + dc]):
                    continue
                src.append(r * cols + c)
                dst.append(r2 * cols + c2)
                wgt.append(res * (SQRT2 if diagonal else 1.0) * mult[r2, c2])
    n = rows * cols
    return sparse.csr_matrix((wgt, (src, dst)), shape=(n, n))


def path_cost_and_length(cells: np.ndarray, mult: np.ndarray, res: float) -> tuple[float, float]:
    """Recompute a path's cost and length from its cells."""
    cost = length = 0.0
    for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:], strict=True):
        step = res * (SQRT2 if r0 != r1 and c0 != c1 else 1.0)
        length += step
        cost += step * mult[r1, c1]
    return cost, length


def assert_valid_path(plan: Plan, start: tuple, goal: tuple, blocked: np.ndarray, mult: np.ndarray,
                      res: float, origin: tuple = (0.0, 0.0)) -> None:
    """Connected 8-neighbour steps from start to goal, only free cells, no corner cuts, honest cost."""
    cells = plan.cells
    assert cells.ndim == 2 and cells.shape[1] == 2
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    steps = np.diff(cells, axis=0)
    assert np.all(np.abs(steps).max(axis=1) == 1), 'every step must move to one of the 8 neighbours'
    assert not blocked[cells[:, 0], cells[:, 1]].any(), 'path enters a blocked or inflated cell'
    for (r, c), (dr, dc) in zip(cells[:-1], steps, strict=True):
        if dr and dc:
            assert not blocked[r + dr, c] and not blocked[r, c + dc], f'corner cut at {(r, c)}'
    cost, length = path_cost_and_length(cells, mult, res)
    assert plan.cost == pytest.approx(cost, rel=1e-12, abs=1e-12)
    assert plan.length_m == pytest.approx(length, rel=1e-12, abs=1e-12)
    expected_points = np.column_stack((origin[0] + (cells[:, 1] + 0.5) * res,
                                       origin[1] + (cells[:, 0] + 0.5) * res))
    np.testing.assert_allclose(plan.points, expected_points, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# Random grids checked against scipy Dijkstra
# ----------------------------------------------------------------------------------------------

def random_case(seed: int) -> tuple[np.ndarray, float, PlannerConfig]:
    """A seeded random grid of assorted size, obstacle density, unknown share and planner settings."""
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(2, 40)), int(rng.integers(2, 40))
    cfg = PlannerConfig(lethal_threshold=float(rng.choice([0.5, 0.65, 0.9, 1.0])),
                        cost_weight=float(rng.choice([0.0, 0.5, 1.0, 3.0])),
                        robot_radius=float(rng.choice([0.0, 0.1, 0.15, 0.25, 0.3])),
                        allow_unknown=bool(rng.random() < 0.6),
                        unknown_cost_value=float(rng.random()))
    res = float(rng.choice([0.05, 0.1, 0.2]))
    prob = rng.random((rows, cols)) * cfg.lethal_threshold * 0.999  # free cells with assorted costs
    density = rng.choice([0.0, 0.05, 0.15, 0.3, 0.45]) * (0.3 if cfg.robot_radius >= 0.15 else 1.0)
    lethal = rng.random((rows, cols)) < density
    prob[lethal] = rng.uniform(cfg.lethal_threshold, 1.0, size=int(lethal.sum()))
    unknown = rng.random((rows, cols)) < rng.choice([0.0, 0.05, 0.15])
    prob[unknown] = rng.choice([np.nan, -1.0])
    if seed % 4 == 0 and cols >= 5:  # a full wall: guaranteed unreachable pairs
        prob[:, cols // 2] = 1.0
    return prob, res, cfg


def random_queries(rng: np.random.Generator, blocked: np.ndarray) -> list[tuple[tuple, tuple]]:
    """Uniform random pairs (may hit blocked cells) plus pairs of free cells, plus a start == goal."""
    rows, cols = blocked.shape

    def any_cell() -> tuple[int, int]:
        return int(rng.integers(rows)), int(rng.integers(cols))

    queries = [(any_cell(), any_cell()) for _ in range(4)]
    free = np.argwhere(~blocked)
    if len(free):
        picks = free[rng.integers(len(free), size=(6, 2))]
        queries += [(tuple(map(int, a)), tuple(map(int, b))) for a, b in picks]
        queries.append((tuple(map(int, free[0])), tuple(map(int, free[0]))))
    return queries


def check_random_grid(seed: int) -> Counter:
    """Run every query of one random grid against the oracle; return a tally of the outcomes."""
    prob, res, cfg = random_case(seed)
    planner = GridPlanner(prob, res, config=cfg)
    blocked = oracle_blocked(prob, cfg, res)
    np.testing.assert_array_equal(planner.blocked, blocked)
    mult = oracle_multiplier(prob, cfg)
    graph = oracle_graph(blocked, mult, res)
    cols = prob.shape[1]
    outcomes: Counter = Counter()
    for start, goal in random_queries(np.random.default_rng(seed + 1000), blocked):
        dists = csgraph.dijkstra(graph, directed=True, indices=start[0] * cols + start[1])
        dist = dists[goal[0] * cols + goal[1]]
        expected = (PlanError.START_OCCUPIED if blocked[start] else PlanError.GOAL_OCCUPIED if blocked[goal]
                    else PlanError.NO_VALID_PATH if math.isinf(dist) else PlanError.NONE)
        outcomes[expected] += 1
        if expected != PlanError.NONE:
            with pytest.raises(PlanningError) as err:
                planner.plan_cells(start, goal)
            assert err.value.code == expected, (seed, start, goal)
            continue
        plan = planner.plan_cells(start, goal)
        assert plan.cost == pytest.approx(dist, rel=1e-9, abs=1e-12), (seed, start, goal)
        assert_valid_path(plan, start, goal, blocked, mult, res)
        outcomes['same' if start == goal else 'path'] += 1
    return outcomes


@pytest.mark.parametrize('seed', range(N_RANDOM_GRIDS))
def test_tolerance_plans_to_the_nearest_reachable_free_cell(seed: int) -> None:
    """A blocked or unreachable goal with a tolerance: the path ends at the reachable free cell
    nearest to the goal within the tolerance (first in row-major order on ties), found here by
    brute force over the oracle's distances; none there -> the error of a zero tolerance."""
    prob, res, cfg = random_case(seed)
    planner = GridPlanner(prob, res, config=cfg)
    blocked = oracle_blocked(prob, cfg, res)
    graph = oracle_graph(blocked, oracle_multiplier(prob, cfg), res)
    rows, cols = prob.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    rng = np.random.default_rng(seed + 2000)
    free = np.argwhere(~blocked)
    outcomes: Counter = Counter()
    for _ in range(8 if len(free) else 0):
        start = tuple(map(int, free[rng.integers(len(free))]))
        dists = csgraph.dijkstra(graph, directed=True, indices=start[0] * cols + start[1]).reshape(rows, cols)
        hard = np.argwhere(blocked | np.isinf(dists))          # goals a zero tolerance cannot reach
        if not len(hard):
            continue
        goal = tuple(map(int, hard[rng.integers(len(hard))]))
        tolerance = float(rng.choice([1.05, 2.1, 4.2])) * res      # off the lattice's distances
        d = np.hypot((rr - goal[0]) * res, (cc - goal[1]) * res)
        d = np.where((d <= tolerance) & np.isfinite(dists), d, np.inf)
        if np.isinf(d).all():
            with pytest.raises(PlanningError) as err:
                planner.plan_cells(start, goal, tolerance=tolerance)
            assert err.value.code == (PlanError.GOAL_OCCUPIED if blocked[goal] else PlanError.NO_VALID_PATH)
            outcomes['none'] += 1
            continue
        best = np.unravel_index(np.argmin(d), d.shape)
        plan = planner.plan_cells(start, goal, tolerance=tolerance)
        assert tuple(plan.cells[-1]) == tuple(map(int, best)), (seed, start, goal, tolerance)
        assert plan.cost == pytest.approx(dists[best], rel=1e-9, abs=1e-12)
        outcomes['nearest'] += 1
    if blocked.any() and len(free) > 1 and seed % 4 == 0:
        assert outcomes['nearest'] + outcomes['none'] > 0


def test_tolerance_by_hand(walled: GridPlanner) -> None:
    # goal (2, 3) lies on the wall: 0.1 m away are (2, 2) (reachable from (1, 1)) and (2, 4) (behind
    # the wall); the reachable one wins; with no tolerance, GOAL_OCCUPIED
    with pytest.raises(PlanningError) as err:
        walled.plan_cells((1, 1), (2, 3))
    assert err.value.code is PlanError.GOAL_OCCUPIED
    assert tuple(walled.plan_cells((1, 1), (2, 3), tolerance=0.1).cells[-1]) == (2, 2)
    # a free goal behind the wall: the nearest reachable cell, (2, 2), is 0.3 m away
    assert tuple(walled.plan_cells((1, 1), (2, 5), tolerance=0.31).cells[-1]) == (2, 2)
    with pytest.raises(PlanningError) as err:
        walled.plan_cells((1, 1), (2, 5), tolerance=0.25)
    assert err.value.code is PlanError.NO_VALID_PATH
    # world points: the goal (0.35, 0.25) is the wall cell's centre
    assert tuple(walled.plan((0.15, 0.15), (0.35, 0.25), tolerance=0.11).cells[-1]) == (2, 2)
    with pytest.raises(ValueError, match='tolerance'):
        walled.plan_cells((1, 1), (2, 2), tolerance=-1.0)


@pytest.mark.parametrize('seed', range(N_RANDOM_GRIDS))
def test_random_grid_matches_dijkstra(seed: int) -> None:
    check_random_grid(seed)


def test_random_grids_cover_every_outcome() -> None:
    """The random suite really exercises paths, unreachable goals and blocked starts/goals."""
    tally: Counter = Counter()
    for seed in range(N_RANDOM_GRIDS):
        tally += check_random_grid(seed)
    assert tally['path'] >= 200
    assert tally['same'] >= 20
    assert tally[PlanError.NO_VALID_PATH] >= 20
    assert tally[PlanError.START_OCCUPIED] >= 10
    assert tally[PlanError.GOAL_OCCUPIED] >= 10


def test_many_queries_reuse_buffers_and_survive_stamp_wraparound() -> None:
    """Costs do not depend on query order or on the per-query stamp counter restarting."""
    prob, res, cfg = random_case(3)
    rng = np.random.default_rng(7)
    reference = GridPlanner(prob, res, config=cfg)
    free = np.argwhere(~reference.blocked)
    pairs = [(tuple(free[i]), tuple(free[j])) for i, j in rng.integers(len(free), size=(30, 2))]

    def costs(planner: GridPlanner, order: list[int]) -> dict[int, float]:
        out = {}
        for i in order:
            try:
                out[i] = planner.plan_cells(*pairs[i]).cost
            except PlanningError as err:
                out[i] = err.code.name
        return out

    expected = {i: costs(GridPlanner(prob, res, config=cfg), [i])[i] for i in range(len(pairs))}
    assert costs(reference, list(range(len(pairs)))) == expected
    assert costs(reference, list(reversed(range(len(pairs))))) == expected
    # White-box: force the stamp counter to restart. Query tags 1.. are reused, so stale stamps
    # left by the first queries of a planner would collide without the reset.
    assert all(isinstance(expected[i], float) for i in range(3))
    for i in range(3):
        wrapping = GridPlanner(prob, res, config=cfg)
        assert costs(wrapping, [i]) == {i: expected[i]}  # query 1 stamps the cells it explores
        wrapping._query = astar._MAX_QUERY
        both = [i, (i + 1) % len(pairs)]
        assert costs(wrapping, both) == {j: expected[j] for j in both}
        assert wrapping._query == 2


# ----------------------------------------------------------------------------------------------
# Hand-worked cases
# ----------------------------------------------------------------------------------------------

def test_hand_worked_3x3_weighted() -> None:
    """res = 0.5 m, w = 2, no inflation, from (0, 0) to (2, 2) on

        p = [[0.0, 0.5, 0.0],
             [0.1, 0.6, 0.2],
             [0.0, 0.3, 0.0]]      (nothing reaches the 0.65 lethal threshold)

    Straight step into b: 0.5 * (1 + 2 p[b]); diagonal: 0.5 * sqrt2 * (1 + 2 p[b]). By first step:
    * via (0, 1): 0.5 * 2.0 = 1.0; best continuation (1,2) 0.5 sqrt2 * 1.4 + (2,2) 0.5 -> 2.49
    * via (1, 1): 0.5 sqrt2 * 2.2 = 1.556, then (2,2) 0.5 sqrt2 * 1.0 = 0.707 -> 1.6 sqrt2 = 2.263
    * via (1, 0): 0.5 * 1.2 = 0.6, then (2,1) 0.5 sqrt2 * 1.6 = 1.131, (2,2) 0.5 -> 1.1 + 0.8 sqrt2
      = 2.231 (the alternatives from (1, 0): (2,0),(2,1),(2,2) 0.5 + 0.8 + 0.5 -> 2.4; (1,1) 1.1 -> > 2.4)
    So the optimum is 1.1 + 0.8 sqrt2 with length 0.5 + 0.5 sqrt2 + 0.5 = 1 + 0.5 sqrt2.
    """
    p = np.array([[0.0, 0.5, 0.0], [0.1, 0.6, 0.2], [0.0, 0.3, 0.0]])
    plan = plan_path(p, 0.5, (0, 0), (2, 2), PlannerConfig(cost_weight=2.0, robot_radius=0.0))
    assert plan.cells.tolist() == [[0, 0], [1, 0], [2, 1], [2, 2]]
    assert plan.cost == pytest.approx(1.1 + 0.8 * SQRT2, rel=1e-14)
    assert plan.length_m == pytest.approx(1.0 + 0.5 * SQRT2, rel=1e-14)
    np.testing.assert_allclose(plan.points, [[0.25, 0.25], [0.25, 0.75], [0.75, 1.25], [1.25, 1.25]])


def test_hand_worked_unweighted_takes_the_diagonal() -> None:
    """w = 0: cost = length; the pure diagonal (0,0)->(1,1)->(2,2) costs 2 * 0.5 sqrt2 = sqrt2."""
    p = np.array([[0.0, 0.5, 0.0], [0.1, 0.6, 0.2], [0.0, 0.3, 0.0]])
    plan = plan_path(p, 0.5, (0, 0), (2, 2), PlannerConfig(cost_weight=0.0, robot_radius=0.0))
    assert plan.cells.tolist() == [[0, 0], [1, 1], [2, 2]]
    assert plan.cost == pytest.approx(SQRT2, rel=1e-14)
    assert plan.length_m == pytest.approx(SQRT2, rel=1e-14)


def test_corner_rule_forbids_diagonal_if_either_side_is_blocked() -> None:
    """Centre lethal, res 1, w 0. (1,0)->(2,1) diagonally passes between (2,0) (free) and (1,1)
    (lethal): forbidden under the EITHER rule, so the path is (1,0)->(2,0)->(2,1), cost 2 (a
    'both sides' rule would allow the sqrt2 diagonal)."""
    p = np.zeros((3, 3))
    p[1, 1] = 0.9
    plan = plan_path(p, 1.0, (1, 0), (2, 1), PlannerConfig(cost_weight=0.0, robot_radius=0.0))
    assert plan.cells.tolist() == [[1, 0], [2, 0], [2, 1]]
    assert plan.cost == pytest.approx(2.0)
    # Going round the blocked centre from corner to corner: four straight steps, no diagonal.
    plan = plan_path(p, 1.0, (0, 1), (2, 1), PlannerConfig(cost_weight=0.0, robot_radius=0.0))
    assert plan.cost == pytest.approx(4.0) and len(plan.cells) == 5


def test_unknown_cells_cost_or_block() -> None:
    """1x3 map [0, unknown, 0], res 1, w 1: passable unknown costs 1 * (1 + 0.5) + 1 * (1 + 0) = 2.5."""
    for unknown in (np.nan, -1.0):
        p = np.array([[0.0, unknown, 0.0]])
        plan = plan_path(p, 1.0, (0, 0), (0, 2), PlannerConfig(robot_radius=0.0, unknown_cost_value=0.5))
        assert plan.cost == pytest.approx(2.5) and plan.length_m == pytest.approx(2.0)
        with pytest.raises(PlanningError) as err:
            plan_path(p, 1.0, (0, 0), (0, 2), PlannerConfig(robot_radius=0.0, allow_unknown=False))
        assert err.value.code == PlanError.NO_VALID_PATH


def test_start_equals_goal_is_a_one_cell_plan() -> None:
    cfg = PlannerConfig(robot_radius=0.0)
    plan = plan_path(np.zeros((4, 5)), 0.1, (2, 3), (2, 3), cfg, origin=(1.0, -1.0))
    assert plan.cells.tolist() == [[2, 3]]
    np.testing.assert_allclose(plan.points, [[1.35, -0.75]])
    assert plan.length_m == 0.0 and plan.cost == 0.0 and plan.expansions == 0


def test_world_coordinates_use_origin_and_floor() -> None:
    """cell = floor((x - ox) / res): origin (-1, 2), res 0.1: x = -0.76 -> col 2, y = 2.33 -> row 3."""
    planner = GridPlanner(np.zeros((5, 6)), 0.1, origin=(-1.0, 2.0), config=PlannerConfig(robot_radius=0.0))
    plan = planner.plan((-0.76, 2.33), (-0.45, 2.05))
    assert tuple(plan.cells[0]) == (3, 2) and tuple(plan.cells[-1]) == (0, 5)
    np.testing.assert_allclose(plan.points[0], [-0.75, 2.35])
    np.testing.assert_allclose(plan.points[-1], [-0.45, 2.05])
    assert plan.cost == planner.plan_cells((3, 2), (0, 5)).cost


# ----------------------------------------------------------------------------------------------
# Inflation
# ----------------------------------------------------------------------------------------------

def test_inflate_single_cell_radius_025_at_res_01_blocks_21_cells() -> None:
    """0.25 m / 0.1 m = 2.5 cells. A cell at offset (dr, dc) is blocked iff dr^2 + dc^2 <= 6.25, i.e.
    dr^2 + dc^2 in {0, 1, 2, 4, 5}: 1 (centre) + 4 (distance 1) + 4 (sqrt2) + 4 (distance 2) + 8 (sqrt5)
    = 21. (2, 2) has distance sqrt8 = 2.83 > 2.5 and (0, 3) has 3 > 2.5, so both stay free."""
    lethal = np.zeros((11, 11), dtype=bool)
    lethal[5, 5] = True
    mask = inflate(lethal, 0.25, 0.1)
    assert mask.sum() == 21
    dr, dc = np.mgrid[-5:6, -5:6]
    np.testing.assert_array_equal(mask, dr**2 + dc**2 <= 6.25)
    assert not mask[7, 7] and not mask[5, 8] and mask[7, 6]
    prob = np.where(lethal, 1.0, 0.0)
    planner = GridPlanner(prob, 0.1, config=PlannerConfig(robot_radius=0.25))
    np.testing.assert_array_equal(planner.blocked, mask)


def test_inflate_boundary_is_inclusive() -> None:
    """0.2 m at 0.1 m: the cells exactly 2 cells away are blocked (<=): 1 + 4 + 4 + 4 = 13 cells."""
    lethal = np.zeros((9, 9), dtype=bool)
    lethal[4, 4] = True
    mask = inflate(lethal, 0.2, 0.1)
    assert mask.sum() == 13 and mask[4, 6] and mask[2, 4] and not mask[6, 5]


def test_inflate_small_radius_zero_radius_and_empty() -> None:
    lethal = np.zeros((5, 5), dtype=bool)
    lethal[0, 0] = lethal[4, 2] = True
    np.testing.assert_array_equal(inflate(lethal, 0.0, 0.1), lethal)
    np.testing.assert_array_equal(inflate(lethal, 0.099, 0.1), lethal)  # under one cell: nothing added
    assert inflate(lethal, 0.1, 0.1).sum() == 2 + 2 + 3  # corner cell gains 2, edge cell gains 3
    assert not inflate(np.zeros((3, 4), dtype=bool), 1.0, 0.1).any()


def test_inflated_cells_block_start_and_goal() -> None:
    prob = np.zeros((11, 11))
    prob[5, 5] = 1.0
    planner = GridPlanner(prob, 0.1, config=PlannerConfig(robot_radius=0.25))
    with pytest.raises(PlanningError) as err:
        planner.plan_cells((7, 6), (0, 0))  # offset (2, 1): sqrt5 * 0.1 = 0.224 m <= 0.25 m
    assert err.value.code == PlanError.START_OCCUPIED
    plan = planner.plan_cells((7, 7), (3, 3))  # offset (2, 2): 0.283 m > 0.25 m, free
    assert not planner.blocked[plan.cells[:, 0], plan.cells[:, 1]].any()


# ----------------------------------------------------------------------------------------------
# Errors, configuration and API details
# ----------------------------------------------------------------------------------------------

@pytest.fixture
def walled() -> GridPlanner:
    """6x7 map, res 0.1, lethal wall in column 3 and a lethal cell at (0, 0); no inflation."""
    prob = np.zeros((6, 7))
    prob[:, 3] = 0.8
    prob[0, 0] = 1.0
    return GridPlanner(prob, 0.1, config=PlannerConfig(robot_radius=0.0))


@pytest.mark.parametrize(('start', 'goal', 'code', 'named'), [
    ((-1, 0), (1, 1), PlanError.START_OUTSIDE_MAP, 'column 0, row -1'),
    ((6, 0), (1, 1), PlanError.START_OUTSIDE_MAP, 'column 0, row 6'),
    ((1, 7), (0, 0), PlanError.START_OUTSIDE_MAP, 'column 7, row 1'),  # off-map wins over an occupied goal
    ((1, 1), (2, -1), PlanError.GOAL_OUTSIDE_MAP, 'column -1, row 2'),
    ((0, 0), (9, 9), PlanError.GOAL_OUTSIDE_MAP, 'column 9, row 9'),  # off-map goal wins over an occupied start
    ((0, 0), (1, 1), PlanError.START_OCCUPIED, 'column 0, row 0'),
    ((2, 3), (1, 1), PlanError.START_OCCUPIED, 'column 3, row 2'),
    ((1, 1), (4, 3), PlanError.GOAL_OCCUPIED, 'column 3, row 4'),
    ((0, 0), (4, 3), PlanError.START_OCCUPIED, 'column 0, row 0'),
    ((1, 1), (4, 5), PlanError.NO_VALID_PATH, 'column 5, row 4'),
])
def test_error_codes(walled: GridPlanner, start: tuple, goal: tuple, code: PlanError, named: str) -> None:
    with pytest.raises(PlanningError) as err:
        walled.plan_cells(start, goal)
    assert err.value.code is code
    assert named in str(err.value) and code.name in str(err.value)
    if code in (PlanError.START_OUTSIDE_MAP, PlanError.GOAL_OUTSIDE_MAP):     # width x height, as the grid
        assert f'{walled.shape[1]}x{walled.shape[0]} map' in str(err.value)


def test_world_point_errors_name_the_point(walled: GridPlanner) -> None:
    for start, goal, code in [((-0.01, 0.15), (0.15, 0.15), PlanError.START_OUTSIDE_MAP),
                              ((0.15, 0.15), (0.15, 0.61), PlanError.GOAL_OUTSIDE_MAP),
                              ((0.15, 0.15), (0.71, 0.05), PlanError.GOAL_OUTSIDE_MAP),
                              ((math.nan, 0.1), (0.15, 0.15), PlanError.START_OUTSIDE_MAP),
                              ((0.05, 0.05), (0.15, 0.15), PlanError.START_OCCUPIED),
                              ((0.15, 0.15), (0.55, 0.35), PlanError.NO_VALID_PATH)]:
        with pytest.raises(PlanningError) as err:
            walled.plan(start, goal)
        assert err.value.code is code
        assert str(start if code is PlanError.START_OUTSIDE_MAP or code is PlanError.START_OCCUPIED
                   else goal) in str(err.value)


def test_search_exhaustion_also_reports_no_valid_path(walled: GridPlanner) -> None:
    """An unreachable free goal: the kernel floods the start's side of the wall and gives up."""
    with pytest.raises(PlanningError) as err:
        walled.plan_cells((1, 1), (4, 5))
    assert err.value.code is PlanError.NO_VALID_PATH
    assert walled.plan_cells((1, 1), (5, 2)).cost > 0  # the planner is still usable afterwards


def test_planning_error_carries_code() -> None:
    err = PlanningError(PlanError.GOAL_OCCUPIED, 'cell column 2, row 1 is blocked')
    assert isinstance(err, Exception) and err.code is PlanError.GOAL_OCCUPIED
    assert 'GOAL_OCCUPIED' in str(err) and 'column 2, row 1' in str(err)
    # the numbers of nav2_msgs/action/ComputePathToPose (Jazzy), in its order
    assert {c.name: c.value for c in PlanError} == {
        'NONE': 0, 'UNKNOWN': 200, 'INVALID_PLANNER': 201, 'TF_ERROR': 202, 'START_OUTSIDE_MAP': 203,
        'GOAL_OUTSIDE_MAP': 204, 'START_OCCUPIED': 205, 'GOAL_OCCUPIED': 206, 'TIMEOUT': 207, 'NO_VALID_PATH': 208}
    assert str(err).count('GOAL_OCCUPIED') == 1


@pytest.mark.parametrize(('kwargs', 'name'), [
    ({'cost_weight': -0.1}, 'cost_weight'),
    ({'cost_weight': math.inf}, 'cost_weight'),
    ({'lethal_threshold': 0.0}, 'lethal_threshold'),
    ({'lethal_threshold': 1.2}, 'lethal_threshold'),
    ({'lethal_threshold': -0.5}, 'lethal_threshold'),
    ({'lethal_threshold': math.nan}, 'lethal_threshold'),
    ({'robot_radius': -0.01}, 'robot_radius'),
    ({'unknown_cost_value': 1.5}, 'unknown_cost_value'),
    ({'allow_unknown': 'yes'}, 'allow_unknown'),
])
def test_bad_config_raises_value_error_naming_parameter(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PlannerConfig(**kwargs)


def test_config_edges_are_accepted() -> None:
    config = PlannerConfig(lethal_threshold=1.0, cost_weight=0.0, robot_radius=0.0, unknown_cost_value=0.0)
    assert (config.lethal_threshold, config.cost_weight, config.robot_radius, config.unknown_cost_value) == \
        (1.0, 0.0, 0.0, 0.0)
    # at the edges the planner still plans: no weight means the shortest path, a threshold of 1 blocks nothing
    plan = GridPlanner(np.full((3, 4), 0.99), 0.1, config=config).plan_cells((0, 0), (2, 3))
    assert plan.cells[0].tolist() == [0, 0] and plan.cells[-1].tolist() == [2, 3] and len(plan.cells) == 4


@pytest.mark.parametrize(('prob', 'res', 'name'), [
    (np.zeros(5), 0.1, 'prob_map'), (np.zeros((0, 3)), 0.1, 'prob_map'),
    (np.zeros((3, 3)), 0.0, 'resolution'), (np.zeros((3, 3)), -0.1, 'resolution'),
])
def test_bad_planner_inputs(prob: np.ndarray, res: float, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        GridPlanner(prob, res)


def test_blocked_is_read_only_and_plan_is_frozen(walled: GridPlanner) -> None:
    with pytest.raises(ValueError):
        walled.blocked[1, 1] = True
    with pytest.raises(AttributeError):
        walled.blocked = np.zeros((6, 7), dtype=bool)
    plan = walled.plan_cells((1, 1), (5, 2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.cost = 0.0


def test_plan_fields_and_plan_path_agree_with_planner() -> None:
    prob = np.full((12, 15), 0.2)
    prob[3:9, 5] = 0.9
    prob[8, 5:12] = 0.7
    prob[0:2, 11] = np.nan
    cfg = PlannerConfig(robot_radius=0.1)
    planner = GridPlanner(prob, 0.1, origin=(0.3, -0.2), config=cfg)
    start, goal = (6, 1), (10, 9)
    plan = planner.plan_cells(start, goal)
    same = plan_path(prob, 0.1, start, goal, cfg, origin=(0.3, -0.2))
    np.testing.assert_array_equal(plan.cells, same.cells)
    assert plan.cost == same.cost and plan.length_m == same.length_m and plan.expansions == same.expansions
    assert plan.cells.dtype.kind == 'i' and plan.points.dtype == np.float64 and plan.time_s >= 0
    assert plan.expansions >= len(plan.cells) - 1
    assert_valid_path(plan, start, goal, planner.blocked, oracle_multiplier(prob, cfg), 0.1, (0.3, -0.2))
    world = planner.plan(tuple(plan.points[0]), tuple(plan.points[-1]))
    np.testing.assert_array_equal(world.cells, plan.cells)


def test_kernel_is_compiled_once_for_all_argument_types() -> None:
    """Python ints, numpy ints and different maps must all reuse one compiled kernel signature."""
    for dtype in (int, np.int32, np.int64):
        planner = GridPlanner(np.zeros((4, 6)), 0.1, config=PlannerConfig(robot_radius=0.0))
        planner.plan_cells((dtype(0), dtype(0)), (dtype(3), dtype(5)))
        planner.plan((0.05, 0.05), (np.float32(0.55), 0.35))
    assert len(astar._astar_kernel.signatures) == 1
    assert len(astar._trace.signatures) == 1


def test_a_planner_reusing_older_buffers_plans_exactly_as_a_fresh_one() -> None:
    """A live planner hands its buffers to the planner of the next map: stale stamps of the old
    queries must never leak into the new searches."""
    rng = np.random.default_rng(7)
    old = None
    for _ in range(6):
        prob = rng.random((30, 40)) * 0.6
        prob[rng.random((30, 40)) < 0.15] = 1.0
        cfg = PlannerConfig(robot_radius=0.1)
        fresh = GridPlanner(prob, 0.1, config=cfg)
        reused = GridPlanner(prob, 0.1, config=cfg, reuse=old)
        if old is not None:
            gone = np.argwhere(~old.blocked)
            with pytest.raises(RuntimeError, match='buffers'):
                old.plan_cells(tuple(gone[0]), tuple(gone[1]))
        free = np.argwhere(~fresh.blocked)
        for a, b in free[rng.integers(len(free), size=(8, 2))]:
            try:
                want = fresh.plan_cells(tuple(a), tuple(b))
            except PlanningError as exc:
                with pytest.raises(PlanningError) as err:
                    reused.plan_cells(tuple(a), tuple(b))
                assert err.value.code == exc.code
                continue
            got = reused.plan_cells(tuple(a), tuple(b))
            np.testing.assert_array_equal(got.cells, want.cells)
            assert got.cost == want.cost and got.expansions == want.expansions
        old = reused
    assert old._query > 8                      # the query counter went on across the maps
