"""A mapper started with an empty numba cache (a fresh `colcon build`) subscribes at once and
compiles its rule's kernel meanwhile; readings that come before the kernel is in wait and are
fused (issue 26). Without the thread the node subscribes only after compiling (20-80 s cold)."""
from __future__ import annotations

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import mapper_counters
from sensor_msgs.msg import Range

pytestmark = pytest.mark.nodes

READINGS = 20


def range_msg(i: int) -> Range:
    msg = Range(radiation_type=Range.ULTRASOUND, field_of_view=0.5, min_range=0.05, max_range=5.0, range=1.0 + 0.1 * i)
    msg.header.frame_id = 'sonar_0_link'
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 0
    return msg


def test_a_cold_mapper_subscribes_before_its_kernel_is_compiled_and_fuses_what_came_meanwhile(ros, tmp_path):
    procs, client = ros
    procs.env['NUMBA_CACHE_DIR'] = str(tmp_path / 'empty-cache')
    procs.start('fusion_mapper', 'fusion_mapper_node', params={
        'range_topics': ['/sonar0'], 'sensor_qos': 'reliable', 'pose_source': 'fixed', 'fixed_pose': [1.0, 1.0, 0.0],
        'publish_rate': 5.0})
    pub = client.node.create_publisher(Range, '/sonar0', QoSProfile(depth=READINGS,
                                                                    reliability=ReliabilityPolicy.RELIABLE))
    client.spin_until(lambda: pub.get_subscription_count() > 0, 120, lambda: 'the subscription\n' + procs.logs())
    client.spin_until(lambda: 'subscribed (readings wait' in procs.logs(), 60,
                      lambda: 'the start line\n' + procs.logs())
    # compiling a rule's kernel takes several seconds even on an idle machine: still at it now
    assert 'ready (kernel loaded' not in procs.logs(), procs.logs()
    for i in range(READINGS):
        pub.publish(range_msg(i))
    counters = mapper_counters(client)
    client.spin_until(lambda: counters.get('/sonar0/received') == str(READINGS), 120,
                      lambda: f'every reading received while compiling ({counters})\n' + procs.logs())
    procs.wait_ready(client)
    client.spin_until(lambda: counters.get('fused') == str(READINGS), 60,
                      lambda: f'the waiting readings fused ({counters})\n' + procs.logs())
    assert any((tmp_path / 'empty-cache').rglob('*.nbc')), 'the kernel compiled into the empty cache'
    assert 'Traceback' not in procs.logs()
