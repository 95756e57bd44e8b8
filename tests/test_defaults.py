"""Defaults that fit together: the simulator, the mapper and the planner started with plain
`ros2 run` (no parameters but the run's length) give the launch file's map, and a mapper started
after the simulator misses no reading."""
from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid
from ros_harness import mapper_counters
from test_nodes import lab_window
from wire import wire_occupancy

from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.ros_messages import MAP_QOS
from sonar_fusion_common.world import load_world
from sonar_sim.simulate import Noise, simulate

pytestmark = pytest.mark.nodes
POINTS = 400      # the run's length (the default 4500 takes 45 s at the default 100 Hz)


def test_plain_ros2_run_of_the_three_nodes_gives_the_launch_files_map(ros):
    procs, client = ros
    sim = procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': POINTS})  # else the defaults
    sim_log = procs.procs[-1][1]
    # the simulator waits for its subscribers before the first reading (no mapper yet)
    client.spin_until(lambda: 'waiting for 1 subscriber(s)' in sim_log.read_text(), 60,
                      lambda: 'the simulator to say it waits\n' + procs.logs())
    assert 'sensing starts' not in sim_log.read_text() and sim.poll() is None
    procs.start('fusion_mapper', 'fusion_mapper_node')
    procs.start('astar_planner', 'astar_planner_node')
    counters = mapper_counters(client)
    procs.wait_ready(client)
    client.spin_until(lambda: counters.get('handled') == str(POINTS * 8), 120,
                      lambda: f'{POINTS * 8} handled readings (last counters {counters})\n' + procs.logs())
    # the launch file's map: cone echoes (the simulator's default) under a real sonar's model (the
    # mapper's defaults: whole cone, clearing on silence), as the launch file configures them
    world = load_world('lab')
    scans = simulate(world, num_points=POINTS, seed=1, noise=Noise(), echo_model='cone')
    expected = wire_occupancy(world, scans, 'bayes', SonarModel())
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.spin_until(lambda: maps and np.array_equal(lab_window(maps[-1]), expected), 60,
                      lambda: 'the published map to equal the offline cone-echo map: '
                              f'{int((lab_window(maps[-1]) != expected).sum()) if maps else "no map"} cells differ')
    for name in ('dropped_no_pose', 'dropped_stale_pose', 'dropped_unknown_frame'):
        assert counters[name] == '0', (name, counters)
    assert 'dropped_transport' not in counters        # no best-effort input to estimate losses on
    log = procs.procs[1][1].read_text()              # the mapper's whole log
    # the mapper's auto QoS took the simulator's reliable offer: nothing lost even to a late match
    assert 'sonar/range_0: 1 publisher(s), subscribed reliable' in log and 'odom: 1 publisher(s)' in log
