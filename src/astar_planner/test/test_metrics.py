"""Path metrics against hand arithmetic, and the Table 1 command end to end."""
from __future__ import annotations

import math

import numpy as np
import pytest

from astar_planner.astar import GridPlanner, PlannerConfig
from astar_planner.metrics import (
    GAMMA,
    TrueMapDistances,
    evaluate_map,
    path_length,
    path_metrics,
    safety_alpha,
    unsafe_points,
)
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.world import World, load_world


def corridor() -> World:
    """A 1 m wide corridor along x: walls in rows 0-1 and 12-13 of a 14 x 40 grid (0.1 m cells)."""
    g = GridGeometry(width=40, height=14, resolution=0.1)
    occ = np.zeros(g.shape, dtype=bool)
    occ[:2] = True
    occ[12:] = True
    occ[:, :2] = True
    occ[:, -2:] = True
    return World('corridor', g, occ, np.ones_like(occ))


def test_alpha_on_a_hand_drawn_corridor_path():
    world = corridor()
    truth = TrueMapDistances(world)
    # a straight path along row 7 (y = 0.75 m), columns 5..34 (30 cells). Perimeter cells (walls
    # touching free cells): row 1, row 12, column 1, column 38. From row 7: row 12 is 5 rows away
    # (0.5 m), row 1 six (0.6 m); columns 5 and 34 are 4 columns from the end walls (0.4 m).
    # alpha = 2 * 1.2^-0.4 + 28 * 1.2^-0.5 = 2 * 0.929562 + 28 * 0.912871 = 27.4793
    cells = np.array([[7, c] for c in range(5, 35)])
    assert truth.to_perimeter[7, 5] == pytest.approx(0.4) and truth.to_perimeter[7, 20] == pytest.approx(0.5)
    expect = 2 * 1.2 ** -0.4 + 28 * 1.2 ** -0.5
    assert safety_alpha(cells, truth.to_perimeter) == pytest.approx(expect, abs=1e-9)
    # move the cell of column 15 up to row 10: 2 rows from row 12 -> 1.2^-0.2 replaces 1.2^-0.5
    bent = cells.copy()
    bent[10] = [10, 15]
    assert safety_alpha(bent, truth.to_perimeter) == pytest.approx(expect - 1.2 ** -0.5 + 1.2 ** -0.2, abs=1e-9)
    with pytest.raises(ValueError, match='gamma'):
        safety_alpha(cells, truth.to_perimeter, gamma=1.0)


def test_path_length_and_metrics_of_a_plan():
    assert path_length(np.array([[0, 0], [3, 4], [3, 5]])) == pytest.approx(6.0)
    world = corridor()
    truth = TrueMapDistances(world)
    planner = GridPlanner(world.true_map(), 0.1, (0.0, 0.0), PlannerConfig(robot_radius=0.25))
    plan = planner.plan((0.55, 0.75), (3.45, 0.75))
    m = path_metrics(plan, truth)
    assert m.length_m == pytest.approx(2.9)           # 29 straight steps along the corridor's centre
    assert m.collisions == 0
    # from row 7 the nearest obstacle cell centres are row 12 (0.5 m) and, at the start cell
    # (column 5), column 1 of the end wall: 0.4 m -> minimum clearance 0.4 m
    assert m.min_clearance_m == pytest.approx(0.4)
    assert m.alpha == pytest.approx(safety_alpha(plan.cells, truth.to_perimeter))
    # a plan that goes through a true obstacle is counted: plan on an empty map, judge on the true one
    blind = GridPlanner(np.zeros(world.geometry.shape), 0.1, (0.0, 0.0), PlannerConfig(robot_radius=0.0))
    through = blind.plan((0.55, 0.15), (3.45, 0.15))
    assert path_metrics(through, truth).collisions == len(through.cells)


def test_a_hole_in_an_obstacle_is_reported_unsafe_where_eq20_is_not():
    """A 1 m block in a room; the map lost the block's middle and one side (a hole in its
    perimeter). The path planned on that map runs through the block: clearance 0, unsafe, while
    eq. 20 rates it about as the safe detour on the true map (the block's inside is far from its
    perimeter)."""
    g = GridGeometry(width=60, height=40, resolution=0.1)
    occ = np.zeros(g.shape, dtype=bool)
    occ[:2] = occ[-2:] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[10:30, 25:35] = True                          # the block, 2 m x 1 m
    world = World('block', g, occ, np.ones_like(occ), pairs=np.array([[[0.55, 2.05], [5.45, 2.05]]]))
    truth = TrueMapDistances(world)
    holed = world.true_map()
    holed[10:30, 25:30] = 0.0                         # the west half and its face: free on the map
    holed[16:24, 30:35] = 0.0                         # and a gap through the east half
    safe = evaluate_map(world.true_map(), world, truth=truth)
    crossing = evaluate_map(holed, world, truth=truth)
    assert crossing.found == safe.found == 1
    assert crossing.collisions > 0 and crossing.unsafe_paths == 1 and crossing.min_clearance_m == 0.0
    assert safe.unsafe_paths == 0 and safe.min_clearance_m >= 0.25
    m = crossing.path_metrics[0]
    assert m.unsafe and crossing.paths()[0] == m.as_dict() and crossing.as_dict()['unsafe_paths'] == 1
    # eq. 20 alone raises no alarm: the crossing scores within 2 % of the safe detour's alpha
    assert abs(crossing.sum_alpha / safe.sum_alpha - 1.0) < 0.02
    # the flag is the clearance against the robot radius of the planner's config
    assert not path_metrics(crossing.plans[0], truth, robot_radius=0.0).unsafe     # 0 m is not below 0 m
    assert path_metrics(safe.plans[0], truth, robot_radius=10.0).unsafe
    # the points a view draws red: those of the crossing within the robot's radius of the block, none of the detour
    red = unsafe_points(crossing.plans[0].points, truth)
    clearance = truth.to_obstacle[crossing.plans[0].cells[:, 0], crossing.plans[0].cells[:, 1]]
    assert red.any() and np.array_equal(red, clearance < 0.25) and not red[0] and not red[-1]
    assert not unsafe_points(safe.plans[0].points, truth).any()
    assert unsafe_points(np.array([[100.0, 100.0]]), truth).tolist() == [False]      # off the true map: not judged


def test_evaluate_map_on_the_true_map_finds_every_pair():
    world = load_world('lab')
    ev = evaluate_map(world.true_map(), world)
    assert ev.fitness.total == 1.0 and ev.found == ev.pairs == 30 and ev.collisions == 0
    assert ev.min_clearance_m >= 0.25
    straight = sum(math.dist(s, g) for s, g in world.pairs)
    assert ev.sum_length_m > straight                 # difficult pairs: forced detours
    assert ev.sum_alpha == pytest.approx(sum(safety_alpha(p.cells, TrueMapDistances(world).to_perimeter, GAMMA)
                                             for p in ev.plans))
