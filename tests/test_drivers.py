"""fusion_mapper_node against driver-style streams over DDS (best-effort QoS, its own frames)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2, PointField, Range

from sonar_fusion_common.ring import load_ring
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values, ns_to_stamp, odometry, range_message, sensor_qos

pytestmark = pytest.mark.nodes


def cloud2(points: np.ndarray, stamp, frame: str = 'base_link') -> PointCloud2:
    msg = PointCloud2()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.height, msg.width = 1, len(points)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate('xyz')]
    msg.point_step, msg.row_step, msg.is_dense = 12, 12 * len(points), True
    msg.data = np.asarray(points, dtype='<f4').tobytes()
    return msg


def test_sixteen_sonar_driver_on_best_effort_with_a_cloud_and_an_unknown_frame(ros):
    procs, client = ros
    ring = load_ring('nomad200')
    topics = [f'/nomad/sonar_{i}' for i in range(16)]
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'sensor_ring': 'nomad200', 'range_topics': [*topics, '/nomad/stray'], 'odom_topic': '/nomad/odom',
        'pointcloud2_topics': ['/RosAria/sonar_pointcloud2'], 'publish_rate': 10.0})
    qos = sensor_qos(False)                                        # best effort, as most drivers
    pubs = [client.node.create_publisher(Range, t, qos) for t in topics]
    stray = client.node.create_publisher(Range, '/nomad/stray', qos)
    odom = client.node.create_publisher(Odometry, '/nomad/odom', qos)
    cloud = client.node.create_publisher(PointCloud2, '/RosAria/sonar_pointcloud2', qos)
    counters: dict = {}
    reports = [0]

    def on_diag(m: DiagnosticArray) -> None:
        for status in m.status:
            if status.hardware_id == 'fusion_mapper':
                counters.update({kv.key: kv.value for kv in status.values})
                reports[0] += 1
    client.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    procs.wait_ready(client)
    client.spin_until(lambda: all(p.get_subscription_count() for p in [*pubs, stray, odom, cloud]), 30,
                      lambda: 'the mapper to subscribe\n' + procs.logs())
    # sensor_qos auto (the default) took the drivers' best-effort offer
    assert '/nomad/sonar_0: 1 publisher(s), subscribed best effort' in procs.logs()
    mounts = list(ring.mounts.items())
    sent = [0]

    def publish_scan() -> None:
        stamp = ns_to_stamp(1_000_000_000 + sent[0] * 100_000_000)
        sent[0] += 1
        odom.publish(odometry(np.array([5.0, 5.0, 0.0]), stamp))
        for i, pub in enumerate(pubs):
            value = [2.0, math.inf, -math.inf, math.nan][i % 4]
            pub.publish(range_message(value, stamp, mounts[i][0], math.radians(30), 0.15, 10.0))
        stray.publish(range_message(2.0, stamp, 'nobody_link', math.radians(30), 0.15, 10.0))
        m = mounts[4][1]                                           # a cloud echo on sonar 4's axis at 3 m
        cloud.publish(cloud2(np.array([[m.x + 3 * math.cos(m.yaw), m.y + 3 * math.sin(m.yaw), 0.0]]), stamp))

    # best effort loses what is sent before the mapper's readers match: warm up until every source
    # has arrived once, then count only what follows
    def all_sources_seen() -> bool:
        return all(int(counters.get(f'{t}/received', 0)) > 0 for t in [*topics, '/nomad/stray',
                                                                       '/RosAria/sonar_pointcloud2'])
    while not all_sources_seen():
        publish_scan()
        seen = reports[0]
        client.spin_until(lambda seen=seen: reports[0] > seen, 10, 'the next diagnostics report')
        if sent[0] > 30:
            raise AssertionError(f'sources never all arrived: {counters}\n' + procs.logs())
    seen = reports[0]
    client.spin_until(lambda: reports[0] > seen + 1, 10, 'a settled report')   # nothing in flight any more
    base = dict(counters)
    base_received = int(base['received'])
    delta = lambda k: int(counters[k]) - int(base[k])  # noqa: E731
    scans = 5
    for _ in range(scans):
        publish_scan()
    client.spin_until(lambda: delta('received') == 18 * scans and delta('handled') == 18 * scans, 20,
                      f'the counters of {scans} scans (base {base}, now {counters})')
    assert base_received > 0
    assert delta('dropped_invalid') == 4 * scans                   # NaN readings
    assert delta('dropped_unknown_frame') == scans
    assert delta('too_close') == 4 * scans and delta('no_echo') == 4 * scans
    assert delta('fused') == 9 * scans                             # echoes and no-echo clearing; -inf fuses nothing
    assert delta('/nomad/stray/dropped') == scans
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.spin_until(lambda: maps, 20, 'a map')
    values, g = grid_values(maps[-1])
    m0 = mounts[0][1]
    assert values[g.world_to_cell(5.0 + m0.x + 2.0, 5.0 + m0.y)] > 50        # sonar 0's echo
    m4 = mounts[4][1]
    assert values[g.world_to_cell(5.0 + m4.x + 3.0 * math.cos(m4.yaw), 5.0 + m4.y + 3.0 * math.sin(m4.yaw))] > 50
    procs.stop()
    log = procs.logs()
    assert log.count('"nobody_link" is not in the sensor ring') == 1       # logged once, not per message
    assert 'counters:' in log                                               # and the totals at shutdown
