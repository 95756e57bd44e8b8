"""bag_to_map on logs shaped like real robots': every reading used, maps as large as the drive."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from robot_logs import CENTRE_RING, Sensor, line, posts_along, trajectory_cells, write_log, write_ring

from fusion_mapper.bag_to_map import replay
from sonar_fusion_common.extent import window
from sonar_fusion_common.geometry import GridGeometry, quaternion_to_yaw, yaw_to_quaternion

DRIVE = line((0.0, 0.0), (16.9, -9.0), 93.0)      # the log: (0, 0) to (16.9, -9) m in 93 s
POSTS = posts_along(DRIVE, 93.0)


def fused_all(log, **options):
    live = replay(log.path, ring=str(log.ring_yaml), **options)
    c = live.counters.summary()
    dropped = {k: v for k, v in c.items() if k.startswith('dropped_') and v}
    assert c['received'] == c['handled'] == log.readings and not dropped, c
    assert c['fused'] == log.readings - c['too_close'] - c['off_map'] - c['over_max_cells'] > 0
    return live


def test_slow_scans_for_100_s_all_fuse_and_the_map_follows_the_drive(tmp_path):
    log = write_log(tmp_path / 'slow', np.arange(0, 100, 0.25), np.arange(0, 100.01, 0.02), DRIVE, posts=POSTS)
    live = fused_all(log)
    g = live.geometry
    # the drive goes to y = -9 m: the map grew below its 20 x 15 m start
    assert g.origin_y <= -9.0 - 5.0 and g.origin_x <= 0.0 and g.origin_x + g.width * g.resolution >= 16.9
    assert live.counters.grown >= 1 and live.counters.clipped == 0
    # footprint clearing (the default): every cell within 0.12 m of the drive is free
    rows, cols = trajectory_cells(g, DRIVE, 93.0)
    assert len(rows) > 400 and live.grid.visits[rows, cols].min() > 0
    for mapped in (live, fused_all(log, rule='dempster_shafer')):
        assert (mapped.occupancy()[rows, cols] <= 25).all() and (mapped.occupancy()[rows, cols] >= 0).all()


def test_a_30_s_gap_and_late_poses(tmp_path):
    scans = np.concatenate([np.arange(0, 40, 0.25), np.arange(70, 110, 0.25)])
    poses = np.concatenate([np.arange(0, 40.01, 0.1), np.arange(70, 110.01, 0.1)])
    fused_all(write_log(tmp_path / 'gap', scans, poses, line((0, 0), (20, 5), 110), pose_delay=0.3))


def test_poses_at_1_hz_and_ranges_at_20_hz(tmp_path):
    fused_all(write_log(tmp_path / 'p1', np.arange(0, 60, 0.05), np.arange(0, 61, 1.0), DRIVE, posts=POSTS))


def test_poses_arriving_after_their_readings(tmp_path):
    times = np.arange(0, 30, 0.1)
    fused_all(write_log(tmp_path / 'late', times, times, DRIVE, posts=POSTS, pose_delay=0.3))


def test_a_drive_to_minus_30_25_grows_the_map_bitwise_like_a_presized_one(tmp_path):
    traj = line((0.0, 0.0), (-30.0, 25.0), 120.0)
    log = write_log(tmp_path / 'far', np.arange(0, 120, 0.2), np.arange(0, 120.01, 0.05), traj,
                    posts=posts_along(traj, 120.0, n=80))
    grown = fused_all(log)
    g = grown.geometry
    assert g.origin_x <= -30.0 - 5.0 and g.origin_y <= 0.0 and g.origin_y + g.height * g.resolution >= 25.0 + 5.0
    assert round(g.origin_x / g.resolution) * g.resolution == g.origin_x     # on the lattice
    # every point of the drive is on the map and seen
    t = np.linspace(0, 120, 241)
    xy = np.array([traj(v)[:2] for v in t])
    rows, cols = g.world_to_cell(xy[:, 0] + 0.3 * math.cos(traj(0)[2]), xy[:, 1] + 0.3 * math.sin(traj(0)[2]))
    assert g.contains(rows, cols).all() and grown.grid.seen()[rows, cols].all()
    presized = fused_all(log, geometry=g, map_extent='fixed')
    assert presized.geometry == g and presized.counters.grown == 0
    assert np.array_equal(presized.grid._state, grown.grid._state)
    assert np.array_equal(presized.grid.count, grown.grid.count)
    assert np.array_equal(presized.occupancy(), grown.occupancy())
    # fixed at the start extent: readings reaching off it are clipped and counted, and the window
    # of the grown map over that extent is the same map
    fixed = fused_all(log, map_extent='fixed')
    assert fixed.geometry == GridGeometry(200, 150, 0.1) and fixed.counters.clipped > 0
    assert np.array_equal(window(grown.occupancy(), g, fixed.geometry), fixed.occupancy())


def test_max_extent_cells_stops_growth_and_max_cells_refuses_new_tiles_with_warnings(tmp_path, capsys):
    traj = line((0.0, 0.0), (-30.0, 25.0), 60.0)
    log = write_log(tmp_path / 'cap', np.arange(0, 60, 0.5), np.arange(0, 60.01, 0.1), traj)
    live = fused_all(log, max_extent_cells=300 * 300)
    assert live.geometry.width * live.geometry.height <= 300 * 300 and live.counters.clipped > 0
    assert live.counters.over_max_cells == 0
    err = capsys.readouterr().err
    assert 'max_extent_cells = 90000' in err and 'refused' not in err
    # the box grows as it likes; the tiles held stop at 30 (of 1,024 cells)
    live = fused_all(log, max_cells=30 * 1024)
    assert live.geometry.width * live.geometry.height > 300 * 300 and live.counters.clipped == 0
    assert live.counters.over_max_cells > 0 and 0 < live.grid.allocated_cells() <= 30 * 1024
    err = capsys.readouterr().err
    assert f'{live.counters.over_max_cells} readings were refused' in err and 'max_cells = 30720' in err


def test_a_stationary_rig_of_fixed_rangers_with_a_fixed_pose(tmp_path):
    rig = (Sensor('ir_a', 0.0, 0.0, 0.0, fov=0.2, min_range=0.5, max_range=0.5),
           Sensor('ir_b', 0.0, 0.0, math.pi / 2, fov=0.2, min_range=0.5, max_range=0.5),
           Sensor('ir_c', 0.1, 0.0, math.pi, fov=0.2, min_range=0.8, max_range=0.8))
    log = write_log(tmp_path / 'rig', np.arange(0, 20, 0.1), [], line((0, 0), (0, 0), 1.0), sensors=rig,
                    odom=False, values=lambda k, i: -math.inf if i != 1 else math.inf)
    res = subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', '--bag', str(log.path), '--ring',
                          str(log.ring_yaml), '--out', str(tmp_path / 'm')], capture_output=True, text=True)
    assert res.returncode == 2 and '--fixed-pose' in res.stderr and 'Traceback' not in res.stderr
    live = fused_all(log, pose_source='fixed', fixed_pose=(3.05, 2.05, 0.0))    # on a cell centre
    occ, g = live.occupancy(), live.geometry
    assert occ[g.world_to_cell(3.55, 2.05)] > 50        # ir_a: something within 0.5 m ahead
    assert occ[g.world_to_cell(3.15 - 0.8, 2.05)] > 50  # ir_c looks back from x = 3.15
    assert 0 <= occ[g.world_to_cell(3.05, 2.35)] < 50   # ir_b: nothing within 0.5 m
    assert occ[g.world_to_cell(3.05, 1.75)] == -1       # nothing looks that way


def _exact_yaw(a: float) -> float:
    """The yaw a quaternion carries back (what TF and Odometry deliver)."""
    return quaternion_to_yaw(*yaw_to_quaternion(a))


def test_tf_in_a_bag_gives_mounts_and_poses(tmp_path):
    ring = tuple(Sensor(f'sonar_front_{i}', 0.15 * math.cos(a), 0.15 * math.sin(a), _exact_yaw(a))
                 for i, a in enumerate(np.radians([-90, -50, -30, -10, 10, 30, 50, 90])))
    times = np.arange(0, 40, 0.2)
    tf_log = write_log(tmp_path / 'tf', times, times, DRIVE, sensors=ring, posts=POSTS, odom=False, tf=True)
    ref = write_log(tmp_path / 'odom', times, times, DRIVE, sensors=ring, posts=POSTS)
    no_ring = write_ring(tmp_path / 'wrong_ring.yaml', CENTRE_RING)       # names none of the bag's frames
    live = replay(tf_log.path, ring=str(no_ring), pose_source='tf', tf_map_frame='odom', base_frame='base_link')
    assert live.counters.summary()['handled'] == tf_log.readings
    assert np.array_equal(live.occupancy(), fused_all(ref).occupancy())
    with pytest.raises(Exception, match='has no mount for frame_id sonar_front_0, sonar_front_1'):
        replay(ref.path, ring=str(no_ring))        # no TF and a ring that does not match: named


def test_ros1_bag_with_fixed_rangers_inf_and_odometry(tmp_path):
    ring = CENTRE_RING[:4] + (Sensor('ir', 0.0, 0.0, math.pi, fov=0.3, min_range=0.4, max_range=0.4),)

    def values(k, i):
        if i == 4:
            return -math.inf if k % 2 else math.inf
        return math.inf if k % 5 == 0 else 1.0 + 0.01 * (k % 50)
    times = np.arange(0, 20, 0.25)
    ros1 = write_log(tmp_path / 'r1', times, times, DRIVE, sensors=ring, values=values, ros1=True)
    ros2 = write_log(tmp_path / 'r2', times, times, DRIVE, sensors=ring, values=values)
    assert ros1.path.suffix == '.bag'
    live1, live2 = fused_all(ros1), fused_all(ros2)
    assert live1.counters.no_echo == live2.counters.no_echo > 0
    assert np.array_equal(live1.occupancy(), live2.occupancy())


def run_cli(*args):
    return subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', *args], capture_output=True, text=True,
                          timeout=120)


def test_bad_input_is_named(tmp_path):
    times = np.arange(0, 10, 0.25)
    log = write_log(tmp_path / 'b', times, times, DRIVE)
    wrong = tmp_path / 'wrong.yaml'
    wrong.write_text(yaml.safe_dump({'sensors': [{'frame_id': 'front', 'x': 0, 'y': 0, 'yaw': 0}]}))
    res = run_cli('--bag', str(log.path), '--ring', str(wrong), '--out', str(tmp_path / 'o'))
    assert res.returncode == 2 and 'Traceback' not in res.stderr
    assert 'no mount for frame_id us_0, us_1' in res.stderr and len(res.stderr.strip().splitlines()) == 1
    # poses an hour away from every reading: said so, no empty map written
    far = write_log(tmp_path / 'far', times, times + 3600.0, DRIVE)
    res = run_cli('--bag', str(far.path), '--ring', str(far.ring_yaml), '--out', str(tmp_path / 'far_map'))
    assert res.returncode == 2 and 'no reading got a pose' in res.stderr and 'poses' in res.stderr
    assert not (tmp_path / 'far_map.yaml').exists()
    for flag, value in (('--resolution', '0'), ('--resolution', 'nan'), ('--resolution', '-1'),
                        ('--extent', '0,0,inf,5'), ('--extent', '1,2,3'), ('--fixed-pose', '1,2')):
        res = run_cli('--bag', str(log.path), '--out', str(tmp_path / 'x'), flag, value)
        assert res.returncode == 2 and flag in res.stderr.splitlines()[-1] and 'Traceback' not in res.stderr, res
    res = run_cli('--bag', str(log.path), '--out', str(tmp_path / 'x'), '--extent', '5,0,1,5')
    assert res.returncode == 2 and '--extent' in res.stderr


def test_poses_in_utm_coordinates_map_where_the_robot_is(tmp_path):
    """A localiser in a UTM frame: x 500 km, y 5,000 km. The map starts at the robot, not at (0, 0)."""
    x0, y0 = 512_345.67, 5_123_456.78
    traj = line((x0, y0), (x0 + 12.0, y0 - 7.0), 60.0)
    log = write_log(tmp_path / 'utm', np.arange(0, 60, 0.25), np.arange(0, 60.01, 0.05), traj,
                    posts=posts_along(traj, 60.0))
    live = fused_all(log)
    g = live.geometry
    assert g.width * g.height < 1_000_000 and live.counters.clipped == 0
    assert g.origin_x <= x0 - 5.0 and g.origin_x + g.width * g.resolution >= x0 + 12.0 + 5.0
    assert g.origin_y <= y0 - 7.0 - 5.0 and g.origin_y + g.height * g.resolution >= y0 + 5.0
    row, col = g.world_to_cell(*traj(30.0)[:2])
    assert live.grid.seen()[row, col] and 0 <= live.occupancy()[row, col] < 50
    # the same drive near the origin marks about as many cells (they fall otherwise on the lattice)
    near = write_log(tmp_path / 'near', np.arange(0, 60, 0.25), np.arange(0, 60.01, 0.05),
                     line((0.0, 0.0), (12.0, -7.0), 60.0), posts=posts_along(line((0.0, 0.0), (12.0, -7.0), 60.0),
                                                                          60.0))
    assert (live.occupancy() >= 50).sum() == pytest.approx((fused_all(near).occupancy() >= 50).sum(), rel=0.1)


def test_odd_drivers_empty_frame_ids_and_ros1_style_slashes(tmp_path):
    """A driver that leaves frame_id empty (the ring names its topic) and one that writes
    '/sonar_1' while the ring says 'sonar_1': both map like a well-behaved driver."""
    good = tuple(Sensor(f'us_{i}', 0.0, 0.0, i * math.pi / 4) for i in range(3))
    odd = (Sensor('', 0.0, 0.0, 0.0), Sensor('/us_1', 0.0, 0.0, math.pi / 4), good[2])
    times = np.arange(0, 20, 0.25)
    ref = write_log(tmp_path / 'good', times, times, DRIVE, sensors=good, posts=POSTS)
    log = write_log(tmp_path / 'odd', times, times, DRIVE, sensors=odd, posts=POSTS)
    ring = tmp_path / 'odd_ring.yaml'
    ring.write_text(yaml.safe_dump({'sensors': [
        {'topic': '/sonar/range_0', 'x': 0.0, 'y': 0.0, 'yaw': 0.0},
        {'frame_id': 'us_1', 'x': 0.0, 'y': 0.0, 'yaw': math.pi / 4},
        {'frame_id': 'us_2', 'x': 0.0, 'y': 0.0, 'yaw': math.pi / 2}]}))
    live = replay(log.path, ring=str(ring))
    assert live.counters.summary()['handled'] == log.readings and live.counters.summary()['dropped_unknown_frame'] == 0
    assert np.array_equal(live.occupancy(), fused_all(ref).occupancy())
    # without the topic in the ring, the empty frame is named as such
    res = subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', '--bag', str(log.path), '--ring',
                          str(ref.ring_yaml), '--out', str(tmp_path / 'x')], capture_output=True, text=True)
    assert res.returncode == 0 and 'no mount for frame_id "" (empty: name the topic' in res.stderr


def test_readings_without_stamps_use_their_log_time(tmp_path, capsys):
    times = np.arange(0, 10, 0.25)
    log = write_log(tmp_path / 'unstamped', times, times, DRIVE, posts=POSTS, stamp_ranges=False)
    live = fused_all(log)
    assert live.counters.summary()['fused'] > 0 and 'had no stamp' in capsys.readouterr().err


def write_ros1_laser_bag(path, tf_mount: bool = True):
    """A ROS 1 bag of a laser 0.2 m ahead of base_link facing a wall at x = 3 m, its mount only on
    /tf (re-sent, constant, as ROS 1's static_transform_publisher does) beside odom -> base_link."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg('geometry_msgs/TransformStamped[] transforms\n', 'tf2_msgs/msg/TFMessage'))
    t = ts.types
    start = 1_650_000_000_000_000_000

    def header(ns, frame):
        return t['std_msgs/msg/Header'](seq=0, stamp=t['builtin_interfaces/msg/Time'](
            sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    def tf(ns, parent, child, x):
        return t['geometry_msgs/msg/TransformStamped'](header=header(ns, parent), child_frame_id=child, transform=t[
            'geometry_msgs/msg/Transform'](translation=t['geometry_msgs/msg/Vector3'](x=x, y=0.0, z=0.0),
                                           rotation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)))
    angles = np.radians(np.arange(-45, 46, 1.0))
    with Writer1(path) as writer:
        scan = writer.add_connection('/scan', 'sensor_msgs/msg/LaserScan', typestore=ts)
        tfc = writer.add_connection('/tf', 'tf2_msgs/msg/TFMessage', typestore=ts)
        for k in range(21):
            ns = start + k * 100_000_000
            x = 0.01 * k                                      # the robot creeps forward
            transforms = [tf(ns, 'odom', 'base_link', x)] + ([tf(ns, 'base_link', 'laser', 0.2)] if tf_mount else [])
            writer.write(tfc, ns, ts.serialize_ros1(t['tf2_msgs/msg/TFMessage'](transforms=transforms),
                                                    'tf2_msgs/msg/TFMessage'))
            if k == 20:
                break                                         # a pose after the last scan
            ranges = ((3.0 - x - 0.2) / np.cos(angles)).astype(np.float32)
            msg = t['sensor_msgs/msg/LaserScan'](header=header(ns + 1000, 'laser'), angle_min=float(angles[0]),
                                                 angle_max=float(angles[-1]), angle_increment=float(np.radians(1.0)),
                                                 time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=30.0,
                                                 ranges=ranges, intensities=np.zeros(0, dtype=np.float32))
            writer.write(scan, ns + 1000, ts.serialize_ros1(msg, 'sensor_msgs/msg/LaserScan'))
    return path


def test_a_ros1_laser_bag_with_its_mount_only_on_tf(tmp_path):
    bag = write_ros1_laser_bag(tmp_path / 'laser.bag')
    live = replay(bag, scan_topics=['/scan'], range_topics=[], pose_source='tf', clear_footprint=False)
    c = live.counters.summary()
    assert c['received'] == 20 * 91 and c['fused'] == 20 * 91 and c['dropped_unknown_frame'] == 0, c
    g = live.geometry
    occ = live.occupancy()
    # the wall at x = 3 m is where the 0.2 m mount puts it (without the mount it would be 0.2 m nearer)
    assert occ[g.world_to_cell(3.05, 0.05)] > 65 and occ[g.world_to_cell(2.85, 0.05)] < 50
    # a ring that lists the laser under sensors: the message type decides, it is a laser
    ring = tmp_path / 'ring.yaml'
    ring.write_text(yaml.safe_dump({'sensors': [{'frame_id': 'laser', 'x': 0.2, 'y': 0.0, 'yaw': 0.0}]}))
    bare = write_ros1_laser_bag(tmp_path / 'bare.bag', tf_mount=False)
    listed = replay(bare, ring=str(ring), scan_topics=['/scan'], range_topics=[], pose_source='tf',
                    clear_footprint=False)
    assert listed.counters.summary()['fused'] == 20 * 91
    assert np.array_equal(listed.occupancy(), occ)
