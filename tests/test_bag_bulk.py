"""bag_to_map's chunk-at-a-time MCAP reader gives exactly the map and counters of the message-
by-message reader, on ordinary and on awkward bags, and really bypasses per-message parsing."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from robot_logs import CENTRE_RING, line, posts_along, write_log
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

import fusion_mapper.bag_to_map as b2m
import fusion_mapper.intake as intake
from fusion_mapper.bag_replay import typestore
from fusion_mapper.cdr import parse_grid_info, parse_pose, parse_range
from fusion_mapper.mcap_bulk import blocks, parse_poses, parse_ranges, read_summary
from sonar_sim.bag_record import main as record_bag

JAZZY = typestore()

ROOT = Path(__file__).resolve().parents[1]
DRIVE = line((0.0, 0.0), (12.0, -6.0), 40.0)


def same_result(bag, monkeypatch, **options):
    """Replay both ways; the bulk one must not parse a Range message on its own."""
    slow = b2m.replay(bag, bulk=False, **options)
    calls = []
    monkeypatch.setattr(intake, 'parse_range', lambda raw: calls.append(1) or parse_range(raw))
    fast = b2m.replay(bag, **options)
    monkeypatch.undo()
    assert fast.counters.summary() == slow.counters.summary()
    assert fast.counters.fused == slow.counters.fused
    assert fast.counters.dropped_by_topic == slow.counters.dropped_by_topic
    assert fast.geometry == slow.geometry
    assert np.array_equal(fast.grid._state, slow.grid._state) and np.array_equal(fast.grid.count, slow.grid.count)
    assert np.array_equal(fast.grid.visits, slow.grid.visits)
    assert fast.unknown_frames == slow.unknown_frames
    return fast, len(calls)


def test_bundled_bag_bulk_equals_message_by_message(monkeypatch):
    live, singles = same_result(ROOT / 'bags' / 'lab', monkeypatch)
    assert singles == 0 and live.counters.summary()['received'] == 36_000


def test_awkward_log_bulk_equals_message_by_message(tmp_path, monkeypatch):
    """Two sensors per topic (frames alternate within a topic), NaN / -inf / +inf / negative
    ranges, late poses, and a second topic whose frame no ring knows."""
    def values(k, i):
        return [math.nan, -math.inf, math.inf, -1.0][k % 4] if (k + i) % 7 == 0 else None

    log = write_log(tmp_path / 'odd', np.arange(0, 40, 0.1), np.arange(0, 40.01, 0.05), DRIVE,
                    posts=posts_along(DRIVE, 40.0), pose_delay=0.3, topic=lambda i: f'/us/{i % 4}',
                    values=lambda k, i: values(k, i) if values(k, i) is not None else 1.0 + 0.3 * i)
    live, singles = same_result(log.path, monkeypatch, ring=str(log.ring_yaml))
    c = live.counters.summary()
    assert singles == 0 and c['received'] == log.readings and c['dropped_invalid'] > 0 and c['too_close'] > 0
    stray = write_log(tmp_path / 'stray', np.arange(0, 20, 0.1), np.arange(0, 20.01, 0.05), DRIVE,
                      posts=posts_along(DRIVE, 20.0))
    ring = tmp_path / 'half_ring.yaml'
    ring.write_text('sensors:\n' + ''.join(f'  - {{frame_id: {s.frame_id}, x: {s.x}, y: {s.y}, yaw: {s.yaw}}}\n'
                                           for s in CENTRE_RING[:5]))
    live, _ = same_result(stray.path, monkeypatch, ring=str(ring))
    assert live.unknown_frames == {'us_5', 'us_6', 'us_7'} and live.counters.dropped['unknown_frame'] == 3 * 200


def test_unstamped_readings_tf_poses_and_undecodable_bytes(tmp_path, monkeypatch):
    log = write_log(tmp_path / 'tf', np.arange(0, 20, 0.1), np.arange(0, 20.01, 0.05), DRIVE,
                    posts=posts_along(DRIVE, 20.0), odom=False, tf=True, stamp_ranges=False)
    live, _ = same_result(log.path, monkeypatch, ring=str(log.ring_yaml), pose_source='tf',
                          base_frame='base_footprint')
    assert live.counters.summary()['fused'] > 0
    # a Range topic whose every fifth message is junk (rejected as invalid, in both readers)
    src = ROOT / 'bags' / 'lab'
    junk = tmp_path / 'junk'
    rng = np.random.default_rng(3)
    with AnyReader([src], default_typestore=JAZZY) as reader, \
            Writer(junk, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=JAZZY) for c in reader.connections}
        for k, (c, t, raw) in enumerate(reader.messages()):
            if c.topic == '/sonar/range_3' and k % 5 == 0:
                raw = bytes([0, 1, 0, 0]) + rng.integers(0, 256, 9, dtype=np.uint8).tobytes()
            writer.write(conns[c.topic], t, raw)
    live, singles = same_result(junk, monkeypatch)
    assert singles > 0 and live.counters.dropped['invalid'] > 0


def test_chunks_overlapping_in_time_are_merged_in_order(tmp_path, monkeypatch):
    """Odometry written after all the ranges: its chunk spans the whole drive."""
    src = ROOT / 'bags' / 'lab'
    out = tmp_path / 'late_odom'
    with AnyReader([src], default_typestore=JAZZY) as reader, \
            Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=JAZZY) for c in reader.connections}
        everything = list(reader.messages())
        for c, t, raw in sorted(everything, key=lambda m: m[0].topic == '/odom'):
            writer.write(conns[c.topic], t, raw)
    summary = read_summary(next(out.glob('*.mcap')))
    assert len(summary.chunks) > 2
    times = np.concatenate([b.log_time for b in blocks(summary, set(summary.channels))])
    assert len(times) == len(everything) and (np.diff(times) >= 0).all()
    same_result(out, monkeypatch)


def test_bulk_parsers_equal_the_one_message_parsers(tmp_path):
    bag = tmp_path / 'laser'
    assert record_bag(['--points', '60', '--laser', '--out', str(bag)]) == 0
    summary = read_summary(next(bag.glob('*.mcap')))
    kinds = {cid: ty for cid, (_, ty) in summary.channels.items()}
    n_range = n_pose = 0
    for block in blocks(summary, set(kinds)):
        ty = np.array([kinds[c] for c in block.channel.tolist()])
        for want in ('sensor_msgs/msg/Range', 'nav_msgs/msg/Odometry'):
            rows = np.flatnonzero(ty == want)
            raws = [block.data[block.offset[i]:block.offset[i] + block.length[i]].tobytes() for i in rows]
            if want.endswith('Range'):
                ok, stamp, frame_of, f0, fn, vals = parse_ranges(block.data, block.offset[rows], block.length[rows],
                                                                 block.channel[rows])
                for k, raw in enumerate(raws):
                    one = parse_range(raw)
                    frame = block.data[f0[frame_of[k]]:f0[frame_of[k]] + fn[frame_of[k]]].tobytes().decode()
                    assert ok[k] and (stamp[k], frame, *vals[k]) == one
                n_range += len(raws)
            else:
                ok, stamp, vals = parse_poses(block.data, block.offset[rows], block.length[rows], True)
                for k, raw in enumerate(raws):
                    assert ok[k] and (stamp[k], *vals[k]) == parse_pose(raw, True)
                n_pose += len(raws)
    assert n_range == 60 * 8 and n_pose == 60
    with AnyReader([bag], default_typestore=JAZZY) as reader:
        (conn,) = [c for c in reader.connections if c.msgtype == 'nav_msgs/msg/OccupancyGrid']
        (_, _, raw), = list(reader.messages(connections=[conn]))
        info = reader.deserialize(raw, conn.msgtype).info
        assert parse_grid_info(raw) == (info.resolution, info.width, info.height, info.origin.position.x,
                                        info.origin.position.y)
    assert parse_grid_info(b'\x00\x01\x00\x00' + bytes(12)) is None      # cut short


def test_a_laser_bag_bulk_equals_message_by_message(tmp_path, monkeypatch):
    bag = tmp_path / 'laser'
    assert record_bag(['--points', '200', '--laser', '--out', str(bag)]) == 0
    live, _ = same_result(bag, monkeypatch, scan_topics=['/scan'], beam_stride=4)
    assert live.counters.received['/scan'] > 0


@pytest.mark.parametrize('cut', ['footer', 'chunk'])
def test_damage_is_read_up_to_the_last_good_chunk(tmp_path, cut):
    src = ROOT / 'bags' / 'lab'
    bag = tmp_path / cut
    shutil.copytree(src, bag)
    path = next(bag.glob('*.mcap'))
    data = bytearray(path.read_bytes())
    summary = read_summary(path)
    if cut == 'chunk':                        # the summary is intact, the third chunk is not
        third = sorted(summary.chunks, key=lambda c: c.chunk_start_offset)[2]
        middle = third.chunk_start_offset + third.chunk_length // 2
        data[middle:middle + 32] = bytes(b ^ 0xFF for b in data[middle:middle + 32])
    else:                                     # no summary: the message-by-message salvage reads it
        data = data[:len(data) - 200]
    path.write_bytes(bytes(data))
    assert (read_summary(path) is None) == (cut == 'footer')
    live = b2m.replay(bag)
    c = live.counters.summary()
    assert c['received'] == c['handled']
    if cut == 'chunk':
        assert 0 < c['received'] < 36_000
    else:                                     # every chunk before the summary is still whole
        assert c['received'] == 36_000
