"""Bags and live nodes: record live topics, replay a bag into the mapper with /clock."""
from __future__ import annotations

import os
import signal
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from ros_harness import mapper_counters
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Range
from std_msgs.msg import UInt64

from fusion_mapper.bag_replay import typestore
from fusion_mapper.bag_to_map import replay
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values, sensor_qos
from sonar_fusion_common.world import load_world
from sonar_sim.simulate import simulate

JAZZY = typestore()

pytestmark = pytest.mark.nodes
ROOT = Path(__file__).resolve().parents[1]


def test_live_replay_of_a_bundled_bag_equals_bag_to_map(ros):
    procs, client = ros
    bag = ROOT / 'bags' / 'lab'
    expected = replay(bag).occupancy()
    procs.start('fusion_mapper', 'fusion_mapper_node',
                params={'sensor_qos': 'reliable', 'use_sim_time': True, 'publish_rate': 5.0})
    counters: dict = {}
    client.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: counters.update(
        {kv.key: kv.value for s in m.status if s.hardware_id == 'fusion_mapper' for kv in s.values}), 10)
    procs.wait_ready(client)
    client.spin_until(lambda: client.node.count_subscribers('/sonar/range_7') > 0, 60, 'the mapper')
    topics = ','.join(['/odom'] + [f'/sonar/range_{i}' for i in range(8)])
    procs.start('sonar_sim', 'bag_player', '--bag', str(bag), '--rate', '8', '--wait-for', topics, '--linger', '300')
    client.spin_until(lambda: counters.get('handled') == str(4500 * 8), 120,
                      lambda: f'all readings fused (counters {counters})\n' + procs.logs())
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)

    def difference() -> str:
        if not maps:
            return 'no map'
        values, g = grid_values(maps[-1])
        if values.shape != expected.shape:
            return f'a {values.shape} map, bag_to_map {expected.shape}'
        d = values.astype(int) - expected.astype(int)
        return f'{int((d != 0).sum())} cells differ (at most {int(abs(d).max())}) at {np.argwhere(d)[:5].tolist()}'
    client.spin_until(lambda: maps and np.array_equal(grid_values(maps[-1])[0], expected), 30,
                      lambda: f'the live map to equal bag_to_map: {difference()}; counters {counters}\n' + procs.logs())
    assert counters['poses'] == '4500'
    truth: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, '/ground_truth_map', truth.append, MAP_QOS)
    client.spin_until(lambda: truth, 20, 'the re-latched ground_truth_map')


def test_bag_player_at_rate_4_into_a_mapper_with_its_defaults_loses_nothing(ros):
    """`bag_player --rate 4` into a mapper started with no parameters: sensor_qos auto takes the
    player's reliable offer, and every reading arrives (best effort lost 23-60 % of them)."""
    procs, client = ros
    counters = mapper_counters(client)
    procs.start('fusion_mapper', 'fusion_mapper_node')
    procs.wait_ready(client)
    topics = ','.join(['/odom'] + [f'/sonar/range_{i}' for i in range(8)])
    procs.start('sonar_sim', 'bag_player', '--bag', str(ROOT / 'bags' / 'lab'), '--rate', '4', '--wait-for', topics)
    client.spin_until(lambda: counters.get('handled') == str(4500 * 8), 120,
                      lambda: f'all 36,000 readings handled (counters {counters})\n' + procs.logs())
    assert counters['received'] == str(4500 * 8) and 'dropped_transport' not in counters
    held = int(counters['allocated_cells'])         # whole 32 x 32 tiles, at most those of the map
    assert int(counters['map_cells']) >= 200 * 150 and 0 < held and held % 1024 == 0
    assert held <= int(counters['map_cells']) + 2 * 32 * 1024
    assert 'sonar/range_0: 1 publisher(s), subscribed reliable' in procs.procs[0][1].read_text()


def test_recorder_keeps_every_message_and_finalises_on_sigterm(ros, tmp_path):
    procs, client = ros
    out = tmp_path / 'rec'
    recorder = procs.start('sonar_sim', 'bag_recorder', '--out', str(out))
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 100, 'seed': 3, 'rate': 100.0,
                                                        'wait_for_subscribers': 2, 'echo_model': 'axis'})
    got = Counter()
    for i in range(8):
        client.node.create_subscription(Range, f'/sonar/range_{i}', lambda m, i=i: got.update([i]), sensor_qos(True))
    client.node.create_subscription(Odometry, '/odom', lambda m: got.update(['odom']), sensor_qos(True))
    done: list[UInt64] = []
    client.node.create_subscription(UInt64, '/sonar_sim_node/done', done.append, MAP_QOS)
    client.spin_until(lambda: done and sum(got.values()) == 900, 60, lambda: 'the simulation\n' + procs.logs())
    recorded: list[UInt64] = []
    client.node.create_subscription(UInt64, '/bag_recorder/recorded', recorded.append, 10)
    client.spin_until(lambda: recorded and recorded[-1].data == 901, 30, 'the recorder to write all 901 messages')
    os.killpg(recorder.pid, signal.SIGTERM)
    recorder.wait(timeout=20)
    with AnyReader([out], default_typestore=JAZZY) as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
        conn = [c for c in reader.connections if c.topic == '/sonar/range_2'][0]
        values = [reader.deserialize(raw, conn.msgtype).range for _, _, raw in reader.messages(connections=[conn])]
    assert counts == Counter({**{f'/sonar/range_{i}': 100 for i in range(8)}, '/odom': 100, '/ground_truth_map': 1})
    scans = simulate(load_world('lab'), num_points=100, seed=3)
    assert np.array_equal(np.array(values, dtype=np.float32), scans.ranges[:, 2])
