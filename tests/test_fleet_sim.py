"""A simulated robot of a fleet: it starts at start_pose, its odometry in its own odom frame."""
from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import Range
from std_msgs.msg import UInt64

from sonar_fusion_common.geometry import compose_pairs
from sonar_fusion_common.ring import make_ring
from sonar_fusion_common.ros_messages import MAP_QOS, odometry_pose, sensor_qos
from sonar_fusion_common.world import load_world
from sonar_sim.motion import Clearance
from sonar_sim.simulate import Noise, measure

pytestmark = pytest.mark.nodes
START = [17.5, 12.5, 2.0]          # a free point of the lab (x, y in m, yaw in rad)
POINTS = 30


def test_a_robot_starts_at_start_pose_with_odometry_in_its_own_frame(ros):
    procs, client = ros
    odom: list[Odometry] = []
    ranges: dict[int, list[Range]] = {i: [] for i in range(8)}
    maps: list[OccupancyGrid] = []
    done: list[UInt64] = []
    client.node.create_subscription(Odometry, 'odom', odom.append, sensor_qos(True))
    for i in range(8):
        client.node.create_subscription(Range, f'sonar/range_{i}', ranges[i].append, sensor_qos(True))
    client.node.create_subscription(OccupancyGrid, 'ground_truth_map', maps.append, MAP_QOS)
    client.node.create_subscription(UInt64, '/sonar_sim_node/done', done.append, MAP_QOS)
    procs.start('sonar_sim', 'sonar_sim_node', params={
        'mode': 'wander', 'num_points': POINTS, 'rate': 20.0, 'use_start_pose': True, 'start_pose': START,
        'range_noise_std': 0.0, 'bearing_noise_std_deg': 0.0})
    client.spin_until(lambda: done and len(odom) == POINTS and all(len(r) == POINTS for r in ranges.values())
                      and maps, 120, lambda: f'{len(odom)} odometry messages\n' + procs.logs())
    poses = np.array([odometry_pose(m) for m in odom])
    assert np.allclose(poses[0], 0.0, atol=1e-12)                  # the odom frame's origin is the start
    assert np.abs(poses[-1, :2]).max() > 0.2                      # and the robot drove off from it
    assert maps[0].header.frame_id == 'map' and odom[0].header.frame_id == 'odom'
    # in the world the robot stood at START: its first ranges are the noiseless ring's there
    world = load_world('lab')
    want = measure(world, make_ring(8), np.array([START]), np.random.default_rng(0), Noise(0.0, 0.0), 'cone')[0]
    got = np.array([ranges[i][0].range for i in range(8)], dtype=np.float32)
    assert np.allclose(got, want.astype(np.float32), rtol=0, atol=1e-5), (got, want)
    # every odometry pose, taken to the world through START, is a free pose (it never drove into walls)
    in_world = compose_pairs(np.broadcast_to(np.array(START), poses.shape), poses)
    clearance = Clearance(world)
    assert all(clearance.at(x, y) > 0.2 for x, y, _ in in_world)
    assert math.isclose(in_world[0, 2], START[2], abs_tol=1e-9)


def test_a_mapper_takes_a_robots_odometry_to_the_map(ros):
    """The simulator's random points sent in an odom frame at START, the mapper told where that
    frame lies (map_from_odom): its map is the one-frame map of the same readings."""
    from ros_harness import mapper_counters
    from test_nodes import POINTS as N
    from test_nodes import SEED, lab_window, offline_map
    procs, client = ros
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': N, 'seed': SEED, 'rate': 200.0,
                                                        'echo_model': 'axis', 'use_start_pose': True,
                                                        'start_pose': START})
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'sensor_qos': 'reliable', 'publish_rate': 5.0,
                                                               'map_from_odom': START})
    procs.wait_ready(client)
    counters = mapper_counters(client)
    client.spin_until(lambda: counters.get('handled') == str(N * 8), 90,
                      lambda: f'{N * 8} readings handled (counters {counters})\n' + procs.logs())
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    expected = offline_map('bayes')
    # the poses go to the odom frame and back: about 1e-15 m of rounding, which no cell's value shows
    client.spin_until(lambda: maps and np.array_equal(lab_window(maps[-1]), expected), 30,
                      lambda: 'the map to equal the one-frame map: '
                              f'{int((lab_window(maps[-1]) != expected).sum()) if maps else "no map"} cells differ')
    assert 'in an odom frame at (17.5, 12.5, 2) of the map' in procs.procs[1][1].read_text()
