"""The mapper's live core fed driver-style streams: REP-117 values, fixed rangers, poses, clouds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.live import LiveMapper
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ring import load_ring, parse_ring

G = GridGeometry(width=100, height=100, resolution=0.1)
FOV = math.radians(30)


def mapper(ring='nomad200', **kw) -> LiveMapper:
    return LiveMapper(G, load_ring(ring), **kw)


def test_sixteen_ring_with_its_own_frames_and_rep117_values():
    live = mapper()
    live.add_pose(0, (5.0, 5.0, 0.0))
    values = [2.0, math.inf, -math.inf, math.nan] * 4
    for i, v in enumerate(values):
        live.add_range(f'/s{i}', f'sonar_{i}', 0, v, FOV, 0.15, 10.0, 0)
    live.add_range('/x', 'unknown_link', 0, 2.0, FOV, 0.15, 10.0, 0)
    assert live.process(10**9) == 12
    c = live.counters.summary()
    assert c['dropped_invalid'] == 4 and c['dropped_unknown_frame'] == 1 and live.unknown_frames == {'unknown_link'}
    assert c['no_echo'] == 4 and c['too_close'] == 4
    occ = live.occupancy()
    # sonar 0 at yaw 0 on a 0.225 m radius: echo at 2 m -> cell at x = 5.225 + 2.0 marked occupied
    row, col = live.geometry.world_to_cell(5.0 + 0.225 + 2.0, 5.0)
    assert occ[row, col] > 50
    # sonar 1 (yaw 22.5 deg) read +inf: its cone is cleared far out (clear_on_max_reading default)
    a = math.radians(22.5)
    row, col = live.geometry.world_to_cell(5.0 + 4.0 * math.cos(a), 5.0 + 4.0 * math.sin(a))
    assert 0 <= occ[row, col] < 50


def test_fixed_range_sensor():
    ring = parse_ring({'sensors': [{'frame_id': 'ir', 'x': 0.0, 'y': 0.0, 'yaw': 0.0}]})
    live = LiveMapper(G, ring)
    live.add_pose(0, (5.05, 5.05, 0.0))
    live.add_range('/ir', 'ir', 0, -math.inf, math.radians(10), 0.5, 0.5, 0)     # object within 0.5 m
    live.process(0, flush=True)
    occ = live.occupancy()
    assert occ[live.geometry.world_to_cell(5.05 + 0.5, 5.05)] > 50
    live.add_pose(10, (5.05, 5.05, math.pi))
    live.add_range('/ir', 'ir', 10, math.inf, math.radians(10), 0.5, 0.5, 10)   # nothing within 0.5 m
    live.process(10, flush=True)
    assert 0 <= live.occupancy()[live.geometry.world_to_cell(5.05 - 0.3, 5.05)] < 50
    assert live.counters.summary()['too_close'] == 0


def test_poses_late_out_of_order_and_interpolated():
    live = mapper('sim_ring8', pose_timeout_ns=100)
    live.add_pose(1000, (5.0, 5.0, 0.0))
    live.add_pose(3000, (6.0, 5.0, 0.0))
    assert not live.add_pose(2000, (9.0, 9.0, 0.0))                 # out of order: refused, counted
    live.add_range('/r', 'sonar_0_link', 2000, 1.0, FOV, 0.15, 10.0, 0)  # between poses: interpolated
    live.add_range('/r', 'sonar_0_link', 500, 1.0, FOV, 0.15, 10.0, 0)   # older than every pose
    live.add_range('/r', 'sonar_0_link', 9000, 1.0, FOV, 0.15, 10.0, 0)  # no pose yet: waits ...
    assert live.process(50) == 1
    assert live.counters.dropped['stale_pose'] == 1 and live.counters.dropped['out_of_order_pose'] == 1
    assert live.counters.dropped['no_pose'] == 0
    live.process(200)                                                 # ... then times out
    assert live.counters.dropped['no_pose'] == 1
    # the interpolated pose is (5.5, 5, 0): sonar 0 at x 5.75, echo at x 6.75
    assert live.occupancy()[live.geometry.world_to_cell(6.75, 5.0)] > 50


def test_rosaria_pointcloud_maps_points_to_sensors():
    live = mapper('pioneer_p3dx')
    live.add_pose(0, (5.0, 5.0, 0.0))
    ring = live.ring
    front = ring.mounts['sonar_3']                      # (0.166, 0.027) at +10 deg
    echo = (front.x + 2.0 * math.cos(front.yaw), front.y + 2.0 * math.sin(front.yaw))
    far = ring.mounts['sonar_8']                        # a rear sonar: a max-range point (5 m)
    none = (far.x + 5.0 * math.cos(far.yaw), far.y + 5.0 * math.sin(far.yaw))
    cloud = np.array([[*echo, 0.0], [*none, 0.0], [np.nan, 0.0, 0.0]])
    assert live.add_cloud('/RosAria/sonar', 0, cloud, 0) == 2            # the NaN point is dropped
    live.process(0, flush=True)
    c = live.counters.summary()
    assert c['fused'] == 2 and c['no_echo'] == 1 and c['dropped_invalid'] == 1 and c['handled'] == 3
    x, y = 5.0 + echo[0], 5.0 + echo[1]
    assert live.occupancy()[live.geometry.world_to_cell(x, y)] > 50


@pytest.mark.parametrize('preset,count', [('sim_ring8', 8), ('pioneer_p3dx', 16), ('nomad200', 16)])
def test_presets(preset, count):
    ring = load_ring(preset)
    assert len(ring.mounts) == count and ring.mount_array().shape == (count, 3)


def test_set_mount_adopts_a_frame_the_yaml_does_not_know():
    from sonar_fusion_common.ring import Mount
    live = mapper('sim_ring8')
    live.add_pose(0, (5.0, 5.0, 0.0))
    assert live.add_range('/x', 'extra_link', 0, 2.0, FOV, 0.15, 10.0, 0) == 'unknown_frame'
    live.set_mount('extra_link', Mount(0.0, 0.0, math.pi / 2))        # e.g. learnt from TF
    assert live.knows('extra_link') and 'extra_link' not in live.unknown_frames
    assert live.add_range('/x', 'extra_link', 0, 2.0, FOV, 0.15, 10.0, 0) is None
    live.process(0, flush=True)
    assert live.occupancy()[live.geometry.world_to_cell(5.0, 7.0)] > 50           # 2 m straight up (+y)


def test_tf_source_reads_mounts_and_poses_from_a_buffer():
    """tf2 is not on PyPI: a minimal object with tf2_ros.Buffer's lookup_transform stands in,
    returning real geometry_msgs/TransformStamped messages."""
    from geometry_msgs.msg import TransformStamped

    from fusion_mapper.tf_source import TfSource, tf2_available
    from sonar_fusion_common.geometry import yaw_to_quaternion

    def transform(x, y, yaw):
        t = TransformStamped()
        t.transform.translation.x, t.transform.translation.y = x, y
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = yaw_to_quaternion(yaw)
        return t

    class Buffer:
        calls: list = []

        def lookup_transform(self, target, source, time):
            self.calls.append((target, source, time.nanoseconds))
            if (target, source) == ('base_link', 'sonar_3'):
                return transform(0.1, -0.2, 0.5)
            if (target, source) == ('odom', 'base_link'):
                return transform(3.0, 4.0, -1.0)
            raise LookupError(f'{target} -> {source} unknown')

    from builtin_interfaces.msg import Time
    src = TfSource(Buffer())
    m = src.mount('sonar_3')
    assert (m.x, m.y) == (0.1, -0.2) and m.yaw == pytest.approx(0.5)
    assert src.mount('nowhere') is None                              # falls back to the ring YAML
    pose = src.pose(Time(sec=7, nanosec=5))
    assert pose[:2] == (3.0, 4.0) and pose[2] == pytest.approx(-1.0)
    assert Buffer.calls[-1] == ('odom', 'base_link', 7_000_000_005)  # looked up at the reading's stamp
    import importlib.util
    assert tf2_available() == (importlib.util.find_spec('tf2_ros') is not None)
