"""fusion_mapper_node against hostile streams, from a separate process as a driver would send them:
a finite pose of 1.7e308 m, thousands of unknown frames, time that jumps back, readings that count
wrongly; and a looped bag. The node must go on, log each class of problem once, count every reading."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from robot_logs import line, write_log
from ros_harness import mapper_counters
from sensor_msgs.msg import LaserScan, Range
from std_srvs.srv import Trigger

from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, range_message, sensor_qos

pytestmark = pytest.mark.nodes
S = 1_000_000_000


def test_one_mapper_survives_hostile_streams_and_counts_them(ros):
    procs, client = ros
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'range_topics': ['/r'], 'scan_topics': ['/scan'], 'odom_topic': '/odom', 'sensor_qos': 'reliable',
        'clear_footprint': False})
    qos = sensor_qos(True)
    pub = client.node.create_publisher(Range, '/r', qos)
    scan_pub = client.node.create_publisher(LaserScan, '/scan', qos)
    odom = client.node.create_publisher(Odometry, '/odom', qos)
    counters = mapper_counters(client)
    client.spin_until(lambda: pub.get_subscription_count() and odom.get_subscription_count() and
                      scan_pub.get_subscription_count(), 120, lambda: 'the mapper\n' + procs.logs())
    sent = 0

    def pose(t: int, x: float) -> None:
        odom.publish(odometry(np.array([x, 5.0, 0.0]), ns_to_stamp(t)))

    def reading(t: int, frame: str = 'sonar_0_link', value: float = 2.0, lo: float = 0.15) -> None:
        nonlocal sent
        pub.publish(range_message(value, ns_to_stamp(t), frame, 0.5, lo, 10.0))
        sent += 1

    # a finite pose of 1.7e308 m between good ones: its readings reach off any map, nothing overflows
    pose(100 * S, 5.0)
    pose(101 * S, 1.7e308)
    pose(102 * S, -1.7e308)
    for k in range(3):
        reading(100 * S + k * S // 2)
    # 2,000 distinct unknown frame ids: counted, not 2,000 log lines
    for k in range(2000):
        reading(102 * S, f'stray_{k}')
    # range -1 with min_range -5: invalid, not off the map
    reading(102 * S, lo=-5.0)
    # a scan of 5,000 ranges whose angle_max says 401 beams (no mount for it: all counted anyway)
    scan = LaserScan()
    scan.header.stamp, scan.header.frame_id = ns_to_stamp(102 * S), 'nowhere'
    scan.angle_min, scan.angle_increment, scan.angle_max = -1.0, 0.005, 1.0
    scan.range_min, scan.range_max = 0.05, 30.0
    scan.ranges = [2.0] * 5000
    scan_pub.publish(scan)
    # time jumps back 90 s (a restarted driver): the mapper goes on with the new timeline
    for k in range(20):
        pose(10 * S + k * S // 10, 5.0 + 0.01 * k)
        reading(10 * S + k * S // 10 + S // 20)
    pose(12 * S, 5.2)
    client.spin_until(lambda: counters.get('handled') == str(sent + 5000), 60,
                      lambda: f'every reading handled (sent {sent}; {counters})\n' + procs.logs())
    assert counters['dropped_unknown_frame'] == str(2000 + 5000)
    assert counters['dropped_invalid'] == '1' and counters['time_jumps_back'] == '1'
    assert int(counters['fused']) >= 20 and counters['pending'] == '0', (counters, procs.logs())
    # alive and answering
    reset = client.call(client.node.create_client(Trigger, '/fusion_mapper_node/reset'), Trigger.Request())
    assert reset.success
    procs.stop()
    log = procs.logs()
    assert 'Traceback' not in log and log.count('is not in the sensor ring') == 3
    assert log.count('further unknown frame warnings are not logged') == 1
    assert log.count('time went back') == 1


def test_a_looped_bag_is_fused_on_every_loop(ros, tmp_path):
    procs, client = ros
    times = np.arange(0.0, 12.0, 0.1)         # longer than the 10 s pose horizon: each loop is a jump back
    log = write_log(tmp_path / 'short', times, np.arange(0.0, 12.11, 0.05), line((2.0, 2.0), (3.0, 2.0), 12.0))
    counters = mapper_counters(client)
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'range_topics': [f'/sonar/range_{i}' for i in range(8)], 'odom_topic': '/odom',
        'sensor_ring': str(log.ring_yaml), 'publish_rate': 5.0})
    client.spin_until(lambda: 'ready (kernel loaded' in procs.logs(), 120, lambda: 'the mapper\n' + procs.logs())
    procs.start('sonar_sim', 'bag_player', '--bag', str(log.path), '--loop', '--rate', '4',
                '--wait-for', '/odom,/sonar/range_0')
    loops = 3
    client.spin_until(lambda: int(counters.get('time_jumps_back', 0)) >= loops, 120,
                      lambda: f'{loops} loops ({counters})\n' + procs.logs())
    # every loop is fused but for readings at the loop's seams: the last ones of a pass, whose pose
    # after them never comes, and those the mapper takes after the next pass's first
    fused, received = int(counters['fused']), int(counters['received'])
    assert int(counters['time_jumps_back']) <= received // log.readings       # each loop's jump counted once
    assert received >= loops * log.readings and fused >= 0.95 * received, \
        str({k: v for k, v in counters.items() if v != '0' and '/' not in k}) + procs.logs()
    assert int(counters['dropped_stale_pose']) == 0, counters
    assert math.isclose(int(counters['received']) - int(counters['handled']), int(counters['pending']))


def test_the_mapper_answers_within_a_second_while_it_fuses_a_million_beam_scan(ros):
    from rcl_interfaces.srv import GetParameters
    procs, client = ros
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'range_topics': [''], 'scan_topics': ['/scan'], 'odom_topic': '/odom', 'sensor_qos': 'reliable'})
    counters = mapper_counters(client)
    ask = client.node.create_client(GetParameters, '/fusion_mapper_node/get_parameters')
    client.call(ask, GetParameters.Request(names=['fusion_rule']), timeout=120)   # the mapper is up
    beams = 1_000_000
    # the driver is a process of its own, as on a robot (a participant that writes 4 MB and asks
    # services in one breath waits behind its own burst: that is DDS, not the mapper)
    driver = procs.start_script(Path(__file__).with_name('big_scan_driver.py'), str(beams))
    worst, deadline = 0.0, time.monotonic() + 120
    while counters.get('handled') != str(beams):
        assert time.monotonic() < deadline, f'the scan was not handled in 120 s: {counters}\n' + procs.logs()
        t0 = time.monotonic()
        client.call(ask, GetParameters.Request(names=['fusion_rule']), timeout=30)
        worst = max(worst, time.monotonic() - t0)
        client.executor.spin_once(timeout_sec=0.02)
        assert procs.procs[0][0].poll() is None and driver.poll() is None, procs.logs()
    assert counters['fused'] == str(beams) and worst < 1.0, (worst, counters)
