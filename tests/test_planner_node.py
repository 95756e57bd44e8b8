"""astar_planner_node over DDS: plan_path, plan_metrics and evaluate, checked from a client."""
from __future__ import annotations

import json

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from ros_harness import pose_stamped
from std_srvs.srv import Trigger

from sonar_fusion_common.ros_messages import MAP_QOS, occupancy_grid
from sonar_fusion_common.world import load_world

pytestmark = pytest.mark.nodes


pose = pose_stamped


@pytest.fixture
def planner(ros):
    """A planner node fed the lab's true map as ``map`` (published before the node starts)."""
    procs, client = ros
    world = load_world('lab')
    map_pub = client.node.create_publisher(OccupancyGrid, 'map', MAP_QOS)
    map_pub.publish(occupancy_grid(world.occupancy_values(), world.geometry, 'odom', Time()))
    procs.start('astar_planner', 'astar_planner_node', params={'world': 'lab'})
    metrics: list[DiagnosticArray] = []
    paths: list[Path] = []
    client.node.create_subscription(DiagnosticArray, 'plan_metrics', metrics.append, 10)
    client.node.create_subscription(Path, 'plan', paths.append, 10)
    srv = client.node.create_client(GetPlan, 'plan_path')
    # ready once the planner holds the latched map: evaluate answers success only then
    evaluate = client.node.create_client(Trigger, 'evaluate')
    client.spin_until(lambda: client.call(evaluate, Trigger.Request()).success, 60, 'the planner to get the map')
    return client, world, srv, metrics, paths, map_pub


def test_plan_path_avoids_obstacles_and_reports_metrics(planner):
    client, world, srv, metrics, paths, _ = planner
    req = GetPlan.Request(start=pose(1.02, 1.02), goal=pose(18.52, 13.52))
    res = client.call(srv, req)
    pts = np.array([[p.pose.position.x, p.pose.position.y] for p in res.plan.poses])
    assert len(pts) > 100
    assert np.allclose(pts[0], [1.05, 1.05], atol=1e-5) and np.allclose(pts[-1], [18.55, 13.55], atol=1e-5)
    row, col = world.geometry.world_to_cell(pts[:, 0], pts[:, 1])
    assert not world.occupied[row, col].any()
    steps = np.abs(np.diff(np.stack([row, col], 1), axis=0))
    assert steps.max() <= 1                              # 8-connected
    client.spin_until(lambda: metrics and paths, 20, 'plan_metrics and plan')
    status = metrics[-1].status[0]
    kv = {k.key: k.value for k in status.values}
    assert kv.pop('unsafe') == 'false' and kv.pop('error_name') == 'NONE'
    kv = {k: float(v) for k, v in kv.items()}
    assert status.level == DiagnosticStatus.OK and kv['error_code'] == 0 and kv['robot_radius_m'] == 0.25
    assert kv['length_m'] == pytest.approx(np.hypot(*np.diff(pts, axis=0).T).sum(), rel=1e-5)
    assert kv['min_clearance_m'] >= 0.25 and kv['expansions'] > 0 and kv['safety_alpha'] > 0
    assert kv['collisions'] == 0
    assert len(paths[-1].poses) == len(pts)


def test_occupied_or_outside_goal_gives_empty_plan_and_error(planner):
    client, world, srv, metrics, _, _ = planner
    desk = (2.3, 2.2)                                    # inside the first desk of the front row
    assert world.occupied[world.geometry.world_to_cell(*desk)]
    res = client.call(srv, GetPlan.Request(start=pose(1.0, 1.0), goal=pose(*desk)))
    assert res.plan.poses == []
    client.spin_until(lambda: metrics, 20, 'plan_metrics')
    status = metrics[-1].status[0]
    kv = {k.key: k.value for k in status.values}
    assert status.level == DiagnosticStatus.ERROR and status.message.startswith('GOAL_OCCUPIED: ')
    assert status.message.count('GOAL_OCCUPIED') == 1
    assert (kv['error_code'], kv['error_name']) == ('206', 'GOAL_OCCUPIED')      # Nav2's number
    # with a tolerance (navfn's meaning): the nearest reachable free cell within it
    res = client.call(srv, GetPlan.Request(start=pose(1.0, 1.0), goal=pose(*desk), tolerance=1.0))
    end = np.array([res.plan.poses[-1].pose.position.x, res.plan.poses[-1].pose.position.y])
    assert 0 < np.hypot(*(end - desk)) <= 1.0
    assert not world.occupied[world.geometry.world_to_cell(*end)]
    res = client.call(srv, GetPlan.Request(start=pose(1.0, 1.0), goal=pose(50.0, 2.0)))
    assert res.plan.poses == []
    client.spin_until(lambda: 'GOAL_OUTSIDE_MAP' in metrics[-1].status[0].message, 20, 'GOAL_OUTSIDE_MAP')
    assert {k.key: k.value for k in metrics[-1].status[0].values}['error_code'] == '204'
    # another frame: refused as Nav2's TF_ERROR, naming both frames
    res = client.call(srv, GetPlan.Request(start=pose(1.0, 1.0, 'map'), goal=pose(5.0, 5.0, 'map')))
    assert res.plan.poses == []
    client.spin_until(lambda: 'TF_ERROR' in metrics[-1].status[0].message, 20, 'TF_ERROR')
    message = metrics[-1].status[0].message
    assert 'map' in message and 'odom' in message
    assert {k.key: k.value for k in metrics[-1].status[0].values}['error_code'] == '202'


def test_evaluate_returns_the_table1_json(planner):
    client, _, _, _, _, _ = planner
    res = client.call(client.node.create_client(Trigger, 'evaluate'), Trigger.Request())
    assert res.success, res.message
    doc = json.loads(res.message)
    assert doc['fitness'] == 1.0 and doc['found'] == 30 and doc['collisions'] == 0
    assert doc['sum_length_m'] > 300 and doc['sum_alpha'] > 0
    assert doc['unsafe_paths'] == 0 and doc['min_clearance_m'] >= 0.25
    assert len(doc['paths']) == 30 and all(not p['unsafe'] and p['min_clearance_m'] >= 0.25 for p in doc['paths'])


def test_a_map_that_lost_an_obstacle_gives_unsafe_paths(planner):
    """A map with the desks of the front row erased: paths cross them; the true clearance says so
    in plan_metrics and evaluate, where eq. 20 alone rates such a path as no less safe."""
    client, world, srv, metrics, _, map_pub = planner
    values = world.occupancy_values().copy()
    holed = values.copy()
    row, col = world.geometry.world_to_cell(2.3, 2.2)
    desk = np.zeros_like(world.occupied)
    desk[max(row - 12, 1):row + 12, max(col - 12, 1):col + 30] = True
    holed[desk & world.occupied] = 0
    evaluate = client.node.create_client(Trigger, 'evaluate')
    before = json.loads(client.call(evaluate, Trigger.Request()).message)
    map_pub.publish(occupancy_grid(holed, world.geometry, 'odom', Time()))
    client.spin_until(lambda: json.loads(client.call(evaluate, Trigger.Request()).message)['fitness'] < 1.0, 30,
                      'the holed map')
    doc = json.loads(client.call(evaluate, Trigger.Request()).message)
    assert doc['unsafe_paths'] > 0 and doc['min_clearance_m'] == 0.0 and doc['collisions'] > 0
    unsafe = [p for p in doc['paths'] if p and p['unsafe']]
    assert len(unsafe) == doc['unsafe_paths'] and all(p['min_clearance_m'] < 0.25 for p in unsafe)
    # each path's points, and which of them are unsafe (a view draws them red): some of every unsafe path only
    assert all(len(p['points']) >= 2 and bool(p['unsafe_points']) == p['unsafe'] for p in doc['paths'] if p)
    assert doc['sum_alpha'] <= before['sum_alpha'] * 1.02       # eq. 20 does not see the crossings
    (sx, sy), (gx, gy) = world.pairs[doc['paths'].index(unsafe[0])]        # one of the crossing pairs
    res = client.call(srv, GetPlan.Request(start=pose(float(sx), float(sy)), goal=pose(float(gx), float(gy))))
    assert res.plan.poses
    client.spin_until(lambda: metrics and metrics[-1].status[0].level == DiagnosticStatus.WARN, 20,
                      'an unsafe plan_metrics')
    kv = {k.key: k.value for k in metrics[-1].status[0].values}
    assert kv['unsafe'] == 'true' and float(kv['min_clearance_m']) < 0.25 and 'unsafe' in metrics[-1].status[0].message

