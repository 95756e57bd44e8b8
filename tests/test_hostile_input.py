"""Input from outside never crashes the mapper or kills mapping: late and duplicate stamps, beams
reaching 1e30 m, poses from the future, odd quaternions, undecodable bytes, symlinked save paths."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from fusion_mapper.bag_replay import typestore
from fusion_mapper.live import LiveMapper
from sonar_fusion_common.geometry import GridGeometry, quaternion_to_yaw
from sonar_fusion_common.mapio import load_map, save_map
from sonar_fusion_common.ring import load_ring

G = GridGeometry(width=100, height=100, resolution=0.1)
FOV = math.radians(30)


def mapper(**kw) -> LiveMapper:
    return LiveMapper(G, load_ring('sim_ring8'), scan_hold_ns=0, **kw)


def test_late_and_duplicate_stamps_are_fused_not_fatal():
    live = mapper()
    for t in range(0, 100, 10):
        live.add_pose(t, (5.0, 5.0, 0.0))
    live.add_range('/a', 'sonar_0_link', 50, 1.0, FOV, 0.15, 10.0, 0)
    live.add_range('/b', 'sonar_1_link', 50, 1.0, FOV, 0.15, 10.0, 0)
    assert live.process(0) == 2
    # a reading older than one already fused, one at an already fused stamp, one newer: one batch
    live.add_range('/a', 'sonar_0_link', 30, 1.0, FOV, 0.15, 10.0, 0)
    live.add_range('/b', 'sonar_1_link', 50, 1.2, FOV, 0.15, 10.0, 0)
    live.add_range('/c', 'sonar_2_link', 60, 1.0, FOV, 0.15, 10.0, 0)
    live.add_range('/c', 'sonar_2_link', 40, 1.0, FOV, 0.15, 10.0, 0)
    assert live.process(0) == 4
    assert live.counters.summary()['fused'] == 6


def test_beams_reaching_1e30_m_are_clipped_not_fatal():
    def fused(value: float, max_range: float, **kw) -> LiveMapper:
        live = mapper(**kw)
        live.add_pose(0, (5.0, 5.0, math.pi / 4))
        live.add_range('/a', 'sonar_0_link', 0, value, FOV, 0.15, max_range, 0)
        assert live.process(0) == 1
        return live
    # the map (10 x 10 m) ends within 7.5 m of the sensor: a beam cut there changes no cell
    reference = fused(math.inf, 20.0, extent='fixed').occupancy()
    assert (reference >= 0).sum() > 900
    for value, max_range in ((math.inf, 1e30), (1e20, 1e30), (3.0e38, 3.4e38)):   # float32's largest too
        live = fused(value, max_range, max_cells=1_000_000)
        assert live.counters.clipped == 1 and live.limit_reached and live.geometry == G     # never grown for it
        assert np.array_equal(live.occupancy(), reference)
    fixed = fused(math.inf, 1e30, extent='fixed')
    assert fixed.counters.clipped == 1 and fixed.geometry == G


def one_range_bag(path, value: float, max_range: float, raw: bytes | None = None):
    t = typestore().types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        rng = w.add_connection('/sonar/range_0', 'sensor_msgs/msg/Range', typestore=typestore())
        odom = w.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=typestore())
        from sonar_sim.bag_record import odom_message
        w.write(odom, 10, typestore().serialize_cdr(odom_message(np.array([5.0, 5.0, 0.7]), 10),
                                                    'nav_msgs/msg/Odometry'))
        header = t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=10),
                                          frame_id='sonar_0_link')
        msg = t['sensor_msgs/msg/Range'](header=header, radiation_type=0, field_of_view=FOV, min_range=0.15,
                                         max_range=max_range, range=value, variance=0.0)
        for k in range(3):
            data = raw if raw is not None else typestore().serialize_cdr(msg, 'sensor_msgs/msg/Range')
            w.write(rng, 11 + k, data)


def run_cli(*args):
    return subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', *args], capture_output=True, text=True,
                          timeout=120)


def test_bag_to_map_survives_a_1e30_beam_and_names_undecodable_bytes(tmp_path):
    one_range_bag(tmp_path / 'huge', math.inf, 1e30)
    res = run_cli('--bag', str(tmp_path / 'huge'), '--out', str(tmp_path / 'm'), '--max-cells', '4000000')
    assert res.returncode == 0, res.stderr
    assert '3 readings fused of 3' in res.stdout and 'clipped' in res.stderr and 'Traceback' not in res.stderr
    rng = np.random.default_rng(1)
    one_range_bag(tmp_path / 'junk', 1.0, 5.0, raw=rng.integers(0, 256, 57, dtype=np.uint8).tobytes())
    res = run_cli('--bag', str(tmp_path / 'junk'), '--out', str(tmp_path / 'j'))
    assert res.returncode == 2 and 'Traceback' not in res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith('bag_to_map: ') and 'decoded' in res.stderr


def test_a_pose_from_the_future_does_not_poison_the_buffer():
    live = mapper()
    hour, tick = 3600 * 10**9, 20_000_000
    for k in range(10):
        assert live.add_pose(k * tick, (5.0, 5.0, 0.0))
    assert live.add_pose(hour, (9.0, 9.0, 0.0))                         # one stamp an hour ahead ...
    assert live.add_pose(hour + tick, (9.0, 9.0, 0.0))                  # ... or two
    for k in range(10, 20):
        assert live.add_pose(k * tick, (5.0 + 0.01 * k, 5.0, 0.0))      # later poses still go in
    live.add_range('/a', 'sonar_0_link', 15 * tick, 1.0, FOV, 0.15, 10.0, 0)
    assert live.process(0) == 1
    c = live.counters.summary()
    assert c['dropped_future_pose'] == 2 and c['dropped_out_of_order_pose'] == 0 and c['poses'] == 20
    # real reordering and real pauses are not jumps: a pose more than 1 s old is refused (one up to
    # 1 s old is put in order), a paused stream goes on
    assert not live.add_pose(19 * tick - 1_500_000_000, (0.0, 0.0, 0.0))
    assert live.counters.dropped['out_of_order_pose'] == 1 and live.counters.time_jumps_back == 0
    assert live.add_pose(60 * 10**9, (6.0, 5.0, 0.0)) and live.add_pose(60 * 10**9 + tick, (6.0, 5.0, 0.0))
    assert live.counters.summary()['dropped_future_pose'] == 2


def test_quaternions_are_normalised_and_zero_ones_refused():
    assert math.degrees(quaternion_to_yaw(0.0, 0.0, 2.0, 2.0)) == pytest.approx(90.0, abs=1e-12)   # not 131.2
    assert math.isnan(quaternion_to_yaw(0.0, 0.0, 0.0, 0.0))
    assert math.isnan(quaternion_to_yaw(0.0, 0.0, math.nan, 1.0))
    live = mapper()
    assert not live.add_pose(0, (1.0, 1.0, quaternion_to_yaw(0.0, 0.0, 0.0, 0.0)))
    assert live.counters.summary()['dropped_invalid_pose'] == 1


def test_save_map_replaces_symlinks_and_never_writes_through_them(tmp_path):
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    (elsewhere / 'precious.yaml').write_text('keep me')
    (elsewhere / 'precious.pgm').write_bytes(b'keep me too')
    out = tmp_path / 'maps'
    out.mkdir()
    os.symlink(elsewhere / 'precious.yaml', out / 'map.yaml')
    os.symlink(elsewhere / 'precious.pgm', out / 'map.pgm')
    values = np.zeros(G.shape, dtype=np.int8)
    save_map(values, G, out / 'map.yaml')
    assert (elsewhere / 'precious.yaml').read_text() == 'keep me'
    assert (elsewhere / 'precious.pgm').read_bytes() == b'keep me too'
    assert not (out / 'map.yaml').is_symlink() and load_map(out / 'map.yaml').data.shape == G.shape
    assert sorted(p.name for p in out.iterdir()) == ['map.pgm', 'map.yaml']      # no temporary left behind


def test_readings_that_change_nothing_are_not_counted_as_fused():
    live = mapper()
    live.add_pose(0, (5.0, 5.0, 0.0))
    for i, value in enumerate((-math.inf, -1.0, 0.0, 1e-40, 1.0)):           # four too close, one echo
        live.add_range('/a', f'sonar_{i}_link', 0, value, FOV, 0.15, 10.0, 0)
    off = LiveMapper(G, load_ring('sim_ring8'), scan_hold_ns=0, extent='fixed')
    off.add_pose(0, (50.0, 50.0, 0.0))                                       # 40 m off a fixed map
    off.add_range('/b', 'sonar_0_link', 0, 1.0, FOV, 0.15, 10.0, 0)
    assert live.process(0) == 5 and off.process(0) == 1
    c, o = live.counters.summary(), off.counters.summary()
    assert c['fused'] == 1 and c['too_close'] == 4 and c['handled'] == c['received'] == 5 and c['pending'] == 0
    assert o['fused'] == 0 and o['off_map'] == 1 and o['handled'] == 1 and (off.occupancy() == -1).all()
