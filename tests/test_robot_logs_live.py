"""Robot-shaped logs played into the nodes over DDS: the map grows as the robot drives, the planner
follows it, and a stationary rig maps with a fixed pose."""
from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid
from nav_msgs.srv import GetPlan
from robot_logs import Sensor, line, posts_along, write_log
from ros_harness import mapper_counters, pose_stamped

from fusion_mapper.bag_to_map import replay
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values

pytestmark = pytest.mark.nodes


counters_of = mapper_counters


def play(procs, client, log, topics):
    procs.wait_ready(client)
    client.spin_until(lambda: all(client.node.count_subscribers(t) for t in topics), 60, 'the mapper')
    procs.start('sonar_sim', 'bag_player', '--bag', str(log.path), '--rate', '10', '--wait-for', ','.join(topics),
                '--linger', '300')


pose = pose_stamped


def test_the_map_grows_with_the_drive_and_the_planner_follows(ros, tmp_path):
    procs, client = ros
    traj = line((0.0, 0.0), (-30.0, 25.0), 60.0)
    log = write_log(tmp_path / 'drive', np.arange(0, 60, 0.2), np.arange(0, 60.01, 0.05), traj,
                    posts=posts_along(traj, 60.0, n=60))
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_ring': str(log.ring_yaml), 'sensor_qos': 'reliable', 'publish_rate': 5.0,
        'range_topics': [f'/sonar/range_{i}' for i in range(8)]})
    procs.start('astar_planner', 'astar_planner_node', params={'world': 'lab'})
    counters = counters_of(client)
    play(procs, client, log, ['/odom'] + [f'/sonar/range_{i}' for i in range(8)])
    client.spin_until(lambda: counters.get('handled') == str(log.readings), 120,
                      lambda: f'{log.readings} readings fused (counters {counters})\n' + procs.logs())
    expected = replay(log.path, ring=str(log.ring_yaml))
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.spin_until(lambda: maps and grid_values(maps[-1])[1] == expected.geometry, 30, 'the grown map')
    values, g = grid_values(maps[-1])
    assert g.origin_x <= -35.0 and g.origin_y + g.height * g.resolution >= 30.0 and g.width * g.height > 200 * 150
    assert np.array_equal(values, expected.occupancy())                 # live = bag_to_map, grown alike
    # the planner plans on the grown map, far outside the lab's 20 x 15 m
    start, goal = traj(55.0), traj(35.0)
    res = client.call(client.node.create_client(GetPlan, 'plan_path'),
                      GetPlan.Request(start=pose(*start[:2]), goal=pose(*goal[:2])))
    pts = np.array([[p.pose.position.x, p.pose.position.y] for p in res.plan.poses])
    assert len(pts) > 50 and np.hypot(*(pts[-1] - goal[:2])) < 0.1 and (pts[:, 0] < -10).all()


def test_a_stationary_rig_maps_with_pose_source_fixed(ros, tmp_path):
    procs, client = ros
    rig = (Sensor('ir_a', 0.0, 0.0, 0.0, fov=0.2, min_range=0.5, max_range=0.5),
           Sensor('ir_b', 0.0, 0.0, math.pi / 2, fov=0.2, min_range=0.5, max_range=0.5),
           Sensor('ir_c', 0.1, 0.0, math.pi, fov=0.2, min_range=0.8, max_range=0.8))
    log = write_log(tmp_path / 'rig', np.arange(0, 10, 0.1), [], line((0, 0), (0, 0), 1.0), sensors=rig,
                    odom=False, values=lambda k, i: -math.inf if i != 1 else math.inf,
                    topic=lambda i: f'/rig/{rig[i].frame_id}')
    topics = [f'/rig/{s.frame_id}' for s in rig]
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_ring': str(log.ring_yaml), 'sensor_qos': 'reliable', 'range_topics': topics,
        'pose_source': 'fixed', 'fixed_pose': [3.05, 2.05, 0.0], 'publish_rate': 5.0})
    counters = counters_of(client)
    play(procs, client, log, topics)
    client.spin_until(lambda: counters.get('handled') == str(log.readings), 60,
                      lambda: f'all readings fused (counters {counters})\n' + procs.logs())
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    expected = replay(log.path, ring=str(log.ring_yaml), range_topics=topics, pose_source='fixed',
                      fixed_pose=(3.05, 2.05, 0.0)).occupancy()
    client.spin_until(lambda: maps and np.array_equal(grid_values(maps[-1])[0], expected), 30, 'the rig map')
    values, g = grid_values(maps[-1])
    assert values[g.world_to_cell(3.55, 2.05)] > 50 and 0 <= values[g.world_to_cell(3.05, 2.35)] < 50


def test_mounts_and_poses_from_tf_live_equal_bag_to_map(ros, tmp_path):
    """A bag with no ring file and no pose topic: mounts on /tf_static (a chain base_footprint ->
    base_link -> sonar_ring -> each sonar), poses on /tf (odom -> base_footprint), played live."""
    procs, client = ros
    traj = line((1.0, 1.0), (12.0, 4.0), 30.0)
    sonars = tuple(Sensor(f'us_{i}', 0.1 * math.cos(a), 0.1 * math.sin(a), a)
                   for i, a in enumerate(math.radians(d) for d in range(0, 360, 45)))
    times = np.arange(0, 30, 0.2)
    log = write_log(tmp_path / 'tf', times, times, traj, sensors=sonars, posts=posts_along(traj, 30.0), odom=False,
                    tf=True)
    nobody = tmp_path / 'nobody.yaml'
    nobody.write_text('sensors:\n- {frame_id: elsewhere, x: 0, y: 0, yaw: 0}\n')
    topics = [f'/sonar/range_{i}' for i in range(8)]
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_ring': str(nobody), 'sensor_qos': 'reliable', 'range_topics': topics, 'pose_source': 'tf',
        'tf_map_frame': 'odom', 'base_frame': 'base_link', 'publish_rate': 5.0})
    counters = counters_of(client)
    play(procs, client, log, ['/tf', '/tf_static', *topics])
    client.spin_until(lambda: counters.get('handled') == str(log.readings), 120,
                      lambda: f'{log.readings} readings handled (counters {counters})\n' + procs.logs())
    expected = replay(log.path, ring=str(nobody), pose_source='tf', tf_map_frame='odom', base_frame='base_link')
    assert counters['fused'] == str(expected.counters.summary()['fused']), \
        str({k: v for k, v in counters.items() if v != '0' and '/' not in k}) + procs.logs()
    assert counters['dropped_unknown_frame'] == '0'
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.spin_until(lambda: maps and np.array_equal(grid_values(maps[-1])[0], expected.occupancy()), 30,
                      lambda: f'the live map to equal bag_to_map\'s ({counters})')
