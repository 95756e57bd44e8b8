"""Laser scans through the nodes: the simulator's scanner, a recorded laser bag replayed live."""
from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import LaserScan, Range
from std_msgs.msg import UInt64

from fusion_mapper.bag_to_map import replay
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values, sensor_qos
from sonar_sim.bag_record import main as record_bag
from sonar_sim.laser import Laser

pytestmark = pytest.mark.nodes


def test_a_laser_bag_replayed_live_equals_bag_to_map(ros, tmp_path):
    """Sonar and laser of one bag into the node (every 2nd beam) and into bag_to_map: one map."""
    from ros_harness import mapper_counters
    procs, client = ros
    bag = tmp_path / 'laser_bag'
    assert record_bag(['--points', '300', '--laser', '--out', str(bag)]) == 0
    expected = replay(bag, scan_topics=['/scan'], beam_stride=2).occupancy()
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_qos': 'reliable', 'use_sim_time': True, 'publish_rate': 5.0, 'scan_topics': ['/scan'],
        'beam_stride': 2})
    counters = mapper_counters(client)
    procs.wait_ready(client)
    client.spin_until(lambda: client.node.count_subscribers('/scan') > 0, 60, 'the mapper')
    topics = ','.join(['/odom', '/scan'] + [f'/sonar/range_{i}' for i in range(8)])
    procs.start('sonar_sim', 'bag_player', '--bag', str(bag), '--rate', '4', '--wait-for', topics, '--linger', '300')
    beams = 300 * len(range(0, Laser().beams, 2))
    client.spin_until(lambda: counters.get('handled') == str(300 * 8 + beams), 120,
                      lambda: f'every reading and beam handled (counters {counters})\n' + procs.logs())
    assert int(counters['/scan/received']) == beams and int(counters['/scan/fused']) > 0.9 * beams
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.spin_until(lambda: maps and np.array_equal(grid_values(maps[-1])[0], expected), 30,
                      'the live map to equal bag_to_map')


def test_the_simulator_publishes_scans_the_mapper_fuses_and_an_unknown_scanner_is_counted(ros):
    procs, client = ros
    from ros_harness import mapper_counters
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_qos': 'reliable', 'scan_topics': ['scan', 'stray_scan'], 'clear_on_max_reading': False,
        'fov_scale': 0.3, 'publish_rate': 5.0})
    counters = mapper_counters(client)
    got: list[LaserScan] = []
    client.node.create_subscription(LaserScan, 'scan', got.append, sensor_qos(True))
    for i in range(8):                   # the simulator waits for two subscribers on every topic
        client.node.create_subscription(Range, f'sonar/range_{i}', lambda m: None, sensor_qos(True))
    client.node.create_subscription(Odometry, 'odom', lambda m: None, sensor_qos(True))
    stray = client.node.create_publisher(LaserScan, 'stray_scan', sensor_qos(True))
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 40, 'laser': True, 'wait_for_subscribers': 2,
                                                        'rate': 50.0})
    done: list[UInt64] = []
    client.node.create_subscription(UInt64, '/sonar_sim_node/done', done.append, MAP_QOS)
    procs.wait_ready(client)
    client.spin_until(lambda: done and len(got) == 40, 60, lambda: 'the simulated scans\n' + procs.logs())
    scan = got[0]
    assert scan.header.frame_id == 'laser_link' and len(scan.ranges) == 751
    assert scan.range_min == pytest.approx(0.02) and scan.range_max == pytest.approx(5.6)
    assert scan.angle_increment == pytest.approx(math.radians(0.36))
    ranges = np.array(scan.ranges)
    assert (np.isposinf(ranges) | ((ranges >= 0.02) & (ranges < 5.6))).all()    # REP-117: +inf, no NaN
    odd = LaserScan()
    odd.header.frame_id = 'lidar_rear'
    odd.header.stamp = scan.header.stamp
    odd.angle_min, odd.angle_increment, odd.range_min, odd.range_max = -1.0, 0.01, 0.1, 10.0
    odd.ranges = [1.0] * 201
    client.spin_until(lambda: stray.get_subscription_count() > 0, 30, 'the mapper on stray_scan')
    for _ in range(3):
        stray.publish(odd)
    client.spin_until(lambda: counters.get('handled') == str(40 * 8 + 40 * 751 + 3 * 201), 60,
                      lambda: f'the scans handled (counters {counters})\n' + procs.logs())
    assert int(counters['dropped_unknown_frame']) == 3 * 201 and int(counters['/stray_scan/dropped']) == 603
    assert int(counters['/scan/fused']) > 0.9 * 40 * 751
    mapper_log = procs.procs[0][1].read_text()
    assert mapper_log.count('lidar_rear') == 1                       # named once, then only counted


def test_the_simulated_laser_can_be_a_utm_30lx(ros):
    """laser_angle_increment_deg 0.25 and laser_range_max 30: 1,081 beams to 30 m (bench_fleet's
    laser robots), every range +inf or within it."""
    procs, client = ros
    got: list[LaserScan] = []
    client.node.create_subscription(LaserScan, 'scan', got.append, sensor_qos(True))
    for i in range(8):                   # the simulator waits for a subscriber on every topic
        client.node.create_subscription(Range, f'sonar/range_{i}', lambda m: None, sensor_qos(True))
    client.node.create_subscription(Odometry, 'odom', lambda m: None, sensor_qos(True))
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 5, 'laser': True, 'wait_for_subscribers': 1,
                                                        'rate': 20.0, 'world': 'hospital',
                                                        'laser_angle_increment_deg': 0.25, 'laser_range_max': 30.0})
    done: list[UInt64] = []
    client.node.create_subscription(UInt64, '/sonar_sim_node/done', done.append, MAP_QOS)
    client.spin_until(lambda: done and len(got) == 5, 60, lambda: 'the simulated scans\n' + procs.logs())
    assert all(len(s.ranges) == 1081 and s.range_max == pytest.approx(30.0) for s in got)
    assert got[0].angle_increment == pytest.approx(math.radians(0.25))
    ranges = np.concatenate([np.array(s.ranges) for s in got])
    assert (np.isposinf(ranges) | ((ranges >= 0.02) & (ranges < 30.0))).all()
    assert (ranges[np.isfinite(ranges)] > 5.6).any()          # farther than the URG reaches


def test_max_cells_bounds_the_tiles_a_live_map_holds(ros, tmp_path):
    """A mapper with max_cells of 12 tiles, fed a laser bag: it refuses and counts what would need
    more (over_max_cells, one warning), handles every reading, and the published map's known cells
    lie in at most 12 tiles of 32 x 32 cells."""
    from ros_harness import mapper_counters
    procs, client = ros
    bag = tmp_path / 'laser_bag'
    assert record_bag(['--points', '200', '--laser', '--out', str(bag)]) == 0
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_qos': 'reliable', 'use_sim_time': True, 'publish_rate': 5.0, 'scan_topics': ['/scan'],
        'max_cells': 12 * 1024})
    counters = mapper_counters(client)
    procs.wait_ready(client)
    client.spin_until(lambda: client.node.count_subscribers('/scan') > 0, 60, 'the mapper')
    topics = ','.join(['/odom', '/scan'] + [f'/sonar/range_{i}' for i in range(8)])
    procs.start('sonar_sim', 'bag_player', '--bag', str(bag), '--rate', '4', '--wait-for', topics, '--linger', '300')
    total = 200 * 8 + 200 * Laser().beams
    client.spin_until(lambda: counters.get('handled') == str(total), 120,
                      lambda: f'every reading and beam handled (counters {counters})\n' + procs.logs())
    assert int(counters['over_max_cells']) > 0 and int(counters['fused']) > 0
    assert 0 < int(counters['allocated_cells']) <= 12 * 1024
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)

    def tiles_known() -> int:
        values = grid_values(maps[-1])[0]
        rows, cols = np.nonzero(values >= 0)
        return len(set(zip((rows // 32).tolist(), (cols // 32).tolist(), strict=True)))
    client.spin_until(lambda: maps and tiles_known() > 0, 30, 'the map')
    assert tiles_known() <= 12
    warned = 'readings that would need more are refused'
    client.spin_until(lambda: warned in procs.procs[0][1].read_text(), 30, 'the warning')
    assert procs.procs[0][1].read_text().count(warned) == 1
