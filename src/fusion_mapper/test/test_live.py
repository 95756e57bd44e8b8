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
    s = 1_000_000_000
    live.add_pose(1 * s, (5.0, 5.0, 0.0))
    live.add_pose(3 * s, (6.0, 5.0, 0.0))
    assert not live.add_pose(s + s // 2, (9.0, 9.0, 0.0))           # 1.5 s out of order: refused, counted
    live.add_range('/r', 'sonar_0_link', 2 * s, 1.0, FOV, 0.15, 10.0, 0)  # between poses: interpolated
    live.add_range('/r', 'sonar_0_link', s // 2, 1.0, FOV, 0.15, 10.0, 0)  # older than every pose
    live.add_range('/r', 'sonar_0_link', 9 * s, 1.0, FOV, 0.15, 10.0, 0)  # no pose yet: waits ...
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
    assert 'extra_link' in live.ring.mounts and 'extra_link' not in live.unknown_frames
    assert live.add_range('/x', 'extra_link', 0, 2.0, FOV, 0.15, 10.0, 0) is None
    live.process(0, flush=True)
    assert live.occupancy()[live.geometry.world_to_cell(5.0, 7.0)] > 50           # 2 m straight up (+y)


def test_a_cloud_of_one_point_per_sonar_is_in_sonar_order_and_zero_points_are_dead():
    live = mapper('pioneer_p3dx')
    live.add_pose(0, (5.0, 5.0, 0.0))
    mounts = list(live.ring.mounts.values())
    cloud = np.zeros((16, 3))                           # the rear ring (8-15) not fitted: (0, 0, 0)
    for i in range(8):
        m = mounts[i]
        cloud[i, :2] = m.x + 2.0 * math.cos(m.yaw), m.y + 2.0 * math.sin(m.yaw)
    # point 3 lies on sonar 4's axis, 1 m out: in sonar order it is still sonar 3's reading, at its
    # distance from sonar 3 (by nearest axis it would be sonar 4's echo at 1 m)
    m3, m4 = mounts[3], mounts[4]
    cloud[3, :2] = m4.x + math.cos(m4.yaw), m4.y + math.sin(m4.yaw)
    assert live.add_cloud('/RosAria/sonar', 0, cloud, 0) == 8
    q = live.queue.pending.arrays()
    assert q['sensor'].tolist() == list(range(8))
    assert q['value'][3] == pytest.approx(math.hypot(cloud[3, 0] - m3.x, cloud[3, 1] - m3.y))
    live.process(0, flush=True)
    c = live.counters.summary()
    assert c['received'] == 16 and c['dead_points'] == 8 and c['fused'] == 8 and c['handled'] == 16
    # nothing was fused at the robot (a dead point fused as an echo would mark 0.2 m from it)
    assert (live.grid.count[live.geometry.world_to_cell(5.0, 5.0)]) == 0
    # a cloud of another size goes by nearest axis
    live.add_cloud('/RosAria/sonar', 10, cloud[3:4], 10)
    assert live.queue.pending.arrays()['sensor'].tolist() == [4]


def test_poses_stepping_back_a_little_are_put_in_order_and_every_reading_fused():
    """A logger whose clock steps back 0.1-0.9 s, each scan with a pose at its exact stamp."""
    live = mapper('sim_ring8', pose_timeout_ns=None, scan_hold_ns=None)
    s = 1_000_000_000
    stamps = [*range(0, 10 * s, s // 10), *range(9_100_000_000, 20 * s, s // 10),
              *range(19_600_000_000, 30 * s, s // 10)]     # back 0.9 s, then 0.4 s
    for k, t in enumerate(stamps):
        live.add_pose(t, (5.0 + 0.01 * k, 5.0, 0.0))
        live.add_range('/r', 'sonar_0_link', t, 2.0, FOV, 0.15, 10.0, t)
        if k % 25 == 0:
            live.process(t)
    live.process(stamps[-1], flush=True)
    c = live.counters.summary()
    assert c['fused'] == len(stamps) and c['dropped_out_of_order_pose'] == 0 and c['dropped_stale_pose'] == 0
    assert c['poses'] == len(stamps)                  # every pose taken (a repeated stamp replaces the first)
    # a pose that came late, 0.5 s back, is exactly the pose at its stamp (not the interpolation)
    late = mapper('sim_ring8')
    late.add_pose(1 * s, (1.0, 0.0, 0.0))
    late.add_pose(2 * s, (2.0, 0.0, 0.0))
    assert late.add_pose(s + s // 2, (7.0, 0.0, 0.0))
    assert late.poses.lookup_many(np.array([s + s // 2]))[1][0, 0] == 7.0
    assert not late.add_pose(s // 2, (9.0, 0.0, 0.0))           # 1.5 s back: out of order, counted
    assert late.counters.dropped['out_of_order_pose'] == 1


def test_time_that_jumps_back_clears_poses_and_waiting_readings_and_fusing_goes_on():
    """A looped bag: the second pass's stamps start 30 s before the first pass ended."""
    live = mapper('sim_ring8', pose_timeout_ns=None, scan_hold_ns=None)
    s = 1_000_000_000
    for loop in range(3):
        for k in range(300):                                 # 30 s at 10 Hz
            t = 100 * s + k * s // 10
            live.add_pose(t, (5.0 + 0.01 * k, 5.0, 0.0))
            live.add_range('/r', 'sonar_0_link', t + s // 20, 2.0, FOV, 0.15, 10.0, loop * 30 * s + t)
            if k % 25 == 0:
                live.process(loop * 30 * s + t)
        live.add_range('/r', 'sonar_0_link', 100 * s + 300 * s // 10, 2.0, FOV, 0.15, 10.0, 0)   # waits
    live.process(0, flush=True)
    c = live.counters.summary()
    assert c['time_jumps_back'] == 2
    # every reading of every pass fused but the one left waiting at the end of each pass: the
    # first two given up at the jumps (their poses never come), the last at the end of the stream
    assert c['fused'] == 3 * 299 and c['dropped_no_pose'] == 3 + 3 and c['dropped_stale_pose'] == 0, c
    notes = live.take_notes()
    assert len(notes) == 2 and 'time went back 29.9 s on the poses' in notes[0] and live.take_notes() == []


def test_a_laser_listed_under_sensors_is_a_laser_and_angle_max_bounds_the_beams():
    ring = parse_ring({'sensors': [{'frame_id': 'laser', 'x': 0.0, 'y': 0.0, 'yaw': 0.0}]})
    live = LiveMapper(G, ring)
    live.add_pose(0, (5.0, 5.0, 0.0))
    ranges = np.full(5000, 2.0, dtype=np.float32)
    inc = math.radians(0.5)
    # angle_max says 401 beams (-100 .. 100 degrees); the other 4,599 are not beams of this scan
    assert live.add_scan('/scan', 'laser', 0, -math.radians(100), inc, ranges, 0.05, 30.0, 0,
                         angle_max=math.radians(100)) is None
    live.process(0, flush=True)
    c = live.counters.summary()
    assert c['received'] == 5000 and c['fused'] == 401 and c['dropped_invalid'] == 4599 and c['handled'] == 5000
    assert live.surplus_beams == 4599


def test_a_negative_min_range_is_invalid_not_off_the_map():
    live = mapper('sim_ring8')
    live.add_pose(0, (5.0, 5.0, 0.0))
    live.add_range('/r', 'sonar_0_link', 0, -1.0, FOV, -5.0, 10.0, 0)
    live.process(0, flush=True)
    c = live.counters.summary()
    assert c['dropped_invalid'] == 1 and c['off_map'] == 0 and c['handled'] == 1


def test_a_huge_scan_is_fused_in_pieces_and_a_budget_leaves_the_rest_for_later():
    ring = parse_ring({'lasers': [{'frame_id': 'laser', 'x': 0.0, 'y': 0.0, 'yaw': 0.0}]})
    whole = LiveMapper(G, ring, pose_timeout_ns=None)
    sliced = LiveMapper(G, ring, pose_timeout_ns=None)
    ranges = np.full(40_000, 3.0, dtype=np.float32)
    for live in (whole, sliced):
        live.add_pose(0, (5.0, 5.0, 0.0))
        live.add_scan('/scan', 'laser', 0, -math.pi, 2 * math.pi / 40_000, ranges, 0.05, 30.0, 0)
    assert len(sliced.queue.scans) == 3                       # 16384 + 16384 + 7232 beams
    assert whole.process(0) == 40_000
    calls = []
    while sliced.queue.scans:
        calls.append(sliced.process(0, laser_budget=20_000))
    assert calls == [16384, 16384, 7232]
    np.testing.assert_array_equal(sliced.grid._state, whole.grid._state)


def test_poses_in_the_robots_odom_frame_are_taken_to_the_map():
    """map_from_odom (a robot of a fleet started elsewhere): one pose or many, each composed with
    the odom frame's pose in the map, and the readings land where the map-frame poses put them."""
    frame = (3.0, -1.0, math.pi / 2)
    odom = np.array([[1.0, 2.0, 0.1], [2.0, 2.0, 0.2], [3.0, 2.5, -3.0]])
    in_map = np.column_stack([3.0 - odom[:, 1], -1.0 + odom[:, 0], odom[:, 2] + math.pi / 2])
    one, many, plain = mapper(), mapper(), mapper()
    one.map_from_odom = many.map_from_odom = frame
    for i, pose in enumerate(odom.tolist()):
        assert one.add_pose(i * 10**8, tuple(pose))
        plain.add_pose(i * 10**8, tuple(in_map[i]))
    many.add_poses(np.arange(3) * 10**8, odom)
    for live in (one, many):
        _, got = live.poses.lookup_many(np.arange(3) * 10**8)
        assert np.allclose(got, in_map, atol=1e-12, rtol=0)
        live.add_range('/s0', 'sonar_0', 10**8, 2.0, FOV, 0.15, 10.0, 0)
        live.process(10**9, flush=True)
    plain.add_range('/s0', 'sonar_0', 10**8, 2.0, FOV, 0.15, 10.0, 0)
    plain.process(10**9, flush=True)
    assert plain.counters.fused['/s0'] == 1
    for live in (one, many):
        assert np.array_equal(live.grid.count, plain.grid.count)
        assert np.abs(live.grid.map() - plain.grid.map()).max() < 1e-9
