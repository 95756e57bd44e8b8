"""Robots of a fleet, live: each starts at start_pose with odometry in its own odom frame, its
mapper is told where that frame lies (map_from_odom), and their checkpoints merge exactly."""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from ros_harness import executable, mapper_counters
from sensor_msgs.msg import Range
from std_msgs.msg import UInt64
from test_nodes import POINTS as N
from test_nodes import SEED, lab_window, offline_map
from wire import fuse_wire, wire_scans

from fusion_mapper.grids import make_grid
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.extent import window
from sonar_fusion_common.geometry import compose_pairs
from sonar_fusion_common.mapio import load_map, probability_to_occupancy
from sonar_fusion_common.ring import make_ring
from sonar_fusion_common.ros_messages import MAP_QOS, odometry_pose, sensor_qos
from sonar_fusion_common.world import load_world
from sonar_sim.motion import Clearance
from sonar_sim.simulate import Noise, measure, simulate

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
    # a mapper not told to (publish_evidence is off by default) publishes no evidence: its map's
    # publisher is known here, and nothing on evidence beside it
    info = client.node.get_publishers_info_by_topic
    assert info('/map') and not info('/evidence')



FLEET = [([17.5, 12.5, 2.0], 5), ([4.0, 11.0, 0.0], 6)]      # each robot's odom frame in the map, and its seed
FLEET_POINTS = 200


def fleet_reference() -> np.ndarray:
    """One grid fed every robot's readings in the map frame, each robot's footprint along its own
    path: the one-mapper map of the fleet (on the lab's grid)."""
    world = load_world('lab')
    grid = make_grid('bayes', world.geometry, SonarModel())
    for _, seed in FLEET:
        fuse_wire(grid, wire_scans(simulate(world, num_points=FLEET_POINTS, seed=seed, noise=Noise())))
    return probability_to_occupancy(grid.map(), ~grid.seen())


def test_two_robots_checkpoints_merge_into_the_one_mapper_map(ros, tmp_path):
    """Two simulated robots, each in its namespace and odom frame, each with a mapper told where
    that frame lies; merge_evidence of their checkpoints is the map one mapper makes of both."""
    procs, client = ros
    for i, (start, seed) in enumerate(FLEET, 1):
        ns = ('--ros-args', '-r', f'__ns:=/robot{i}')
        procs.start('fusion_mapper', 'fusion_mapper_node', ros_args=ns[1:], params={
            'sensor_qos': 'reliable', 'map_from_odom': start, 'save_dir': str(tmp_path), 'map_name': f'robot{i}',
            'checkpoint_period': 0.5})
        procs.start('sonar_sim', 'sonar_sim_node', ros_args=ns[1:], params={
            'num_points': FLEET_POINTS, 'seed': seed, 'rate': 200.0, 'echo_model': 'axis', 'use_start_pose': True,
            'start_pose': start})

    def complete(i: int) -> bool:
        path = tmp_path / f'robot{i}.checkpoint.npz'
        try:
            with np.load(path) as data:
                meta = json.loads(bytes(data['meta']).decode())
        except (OSError, ValueError, KeyError):
            return False
        return sum(meta['counters']['received'].values()) == FLEET_POINTS * 8

    client.spin_until(lambda: complete(1) and complete(2), 120, lambda: 'both checkpoints complete\n' + procs.logs())
    out = tmp_path / 'fleet'
    res = subprocess.run([str(executable('fusion_mapper', 'merge_evidence')), str(tmp_path / 'robot1.checkpoint.npz'),
                          str(tmp_path / 'robot2.checkpoint.npz'), '--out', str(out)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    merged = load_map(out.with_suffix('.yaml'))
    world = load_world('lab')
    with np.load(out.with_suffix('.npz')) as data:
        occupancy = data['occupancy']
    assert merged.geometry.shape == occupancy.shape
    got = window(occupancy, merged.geometry, world.geometry)
    want = fleet_reference()
    assert np.array_equal(got, want), f'{int((got != want).sum())} cells differ'
