"""MCAP bags: recording, bundled bags, offline replay, and every kind of bad input."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import QosDurability
from wire import wire_occupancy

from fusion_mapper.bag_replay import typestore
from fusion_mapper.bag_to_map import replay
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.extent import window
from sonar_fusion_common.world import load_world
from sonar_sim.bag_record import ODOM, odom_message, write_bag
from sonar_sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
POINTS, SEED = 300, 4


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    world = load_world('lab')
    scans = simulate(world, num_points=POINTS, seed=SEED)
    path = write_bag(tmp_path_factory.mktemp('bags') / 'lab', world, scans, rate=50.0)
    return world, scans, path


def test_same_seed_same_bytes(recorded, tmp_path):
    world, scans, path = recorded
    again = write_bag(tmp_path / 'lab', world, scans, rate=50.0)
    for name in ('lab.mcap', 'metadata.yaml'):
        assert (path / name).read_bytes() == (again / name).read_bytes()


def test_round_trip_with_rosbags_and_mcap(recorded):
    _, scans, path = recorded
    with AnyReader([path], default_typestore=typestore()) as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
        conns = [c for c in reader.connections if c.topic == '/sonar/range_3']
        values = [reader.deserialize(raw, c.msgtype).range for c, _, raw in reader.messages(connections=conns)]
        latched = [c for c in reader.connections if c.topic == '/ground_truth_map'][0]
        assert latched.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
    assert counts == Counter({**{f'/sonar/range_{i}': POINTS for i in range(8)}, '/odom': POINTS,
                              '/ground_truth_map': 1})
    assert np.array_equal(np.array(values, dtype=np.float32), scans.ranges[:, 3])
    # an independent reader: the mcap library, decoding CDR with rosbags' typestore
    with (path / 'lab.mcap').open('rb') as fh:
        raw_counts = Counter()
        odom_x = []
        for schema, channel, message in make_reader(fh).iter_messages():
            raw_counts[channel.topic] += 1
            if channel.topic == '/odom':
                odom_x.append(typestore().deserialize_cdr(message.data, schema.name).pose.pose.position.x)
    assert raw_counts == counts
    assert np.array_equal(odom_x, scans.poses[:, 0])


def test_bundled_bags_equal_a_fresh_recording(tmp_path):
    for name in ('lab', 'hospital'):
        world = load_world(name)
        fresh = write_bag(tmp_path / name, world, simulate(world, num_points=4500, seed=1))
        for f in (f'{name}.mcap', 'metadata.yaml'):
            assert (ROOT / 'bags' / name / f).read_bytes() == (fresh / f).read_bytes(), (name, f)


@pytest.mark.parametrize('rule', ['bayes', 'dempster_shafer', 'fuzzy_dombi'])
def test_bag_to_map_equals_the_in_memory_pipeline(recorded, rule):
    world, scans, path = recorded
    model = SonarModel(clear_on_max_reading=False)
    live = replay(path, rule=rule, model=model, map_extent='fixed', clear_footprint=False)   # the paper's model
    c = live.counters.summary()
    assert c['handled'] == c['received'] == POINTS * 8 and c['pending'] == 0
    assert c['fused'] == POINTS * 8 - c['too_close'] - c['no_echo_ignored'] and c['no_echo_ignored'] > 0
    assert live.geometry == world.geometry                       # taken from /ground_truth_map
    assert np.array_equal(live.occupancy(), wire_occupancy(world, scans, rule, model, footprint=False))
    # the default auto extent grows past the walls (cones reach beyond them): the true map's
    # window of the grown map is bitwise the fixed map
    grown = replay(path, rule=rule, model=model, clear_footprint=False)
    assert grown.counters.grown >= 1 and grown.geometry.width > world.geometry.width
    assert np.array_equal(window(grown.occupancy(), grown.geometry, world.geometry), live.occupancy())
    assert live.counters.clipped > 0 and grown.counters.clipped == 0


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', *args], capture_output=True,
                          text=True, timeout=120)


def test_cli_writes_map_and_evidence(recorded, tmp_path):
    _, _, path = recorded
    res = run_cli('--bag', str(path), '--rule', 'dempster_shafer', '--out', str(tmp_path / 'm' / 'lab_ds'))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / 'm' / 'lab_ds.yaml').exists() and (tmp_path / 'm' / 'lab_ds.pgm').exists()
    ev = np.load(tmp_path / 'm' / 'lab_ds.npz')
    assert ev['state'].shape[0] == 3 and ev['state'].shape[1:] == ev['occupancy'].shape and ev['count'].sum() > 0
    assert f'readings fused of {POINTS * 8} (' in res.stdout and 'dropped: none' in res.stdout
    held = re.search(r'memory: (\d+) cells in tiles that hold evidence \((\d+) % of the map\)', res.stdout)
    seen_tiles = len(np.unique(np.argwhere((ev['count'] > 0) | (ev['visits'] > 0)) // 32, axis=0))
    assert held and int(held.group(1)) == seen_tiles * 1024, res.stdout


def assert_one_line_error(res: subprocess.CompletedProcess, *words: str) -> None:
    assert res.returncode != 0
    assert 'Traceback' not in res.stderr
    line = res.stderr.strip()
    assert '\n' not in line and line.startswith('bag_to_map: '), res.stderr
    for w in words:
        assert w in line, (w, line)


def test_bad_inputs_give_one_line_errors(recorded, tmp_path):
    _, _, path = recorded
    no_meta = tmp_path / 'nometa'
    shutil.copytree(path, no_meta)
    (no_meta / 'metadata.yaml').unlink()
    # no metadata.yaml (a recorder killed with SIGKILL): the .mcap file is read directly, with a warning
    res = run_cli('--bag', str(no_meta), '--out', str(tmp_path / 'o'))
    assert res.returncode == 0 and 'no metadata.yaml' in res.stderr and f'fused of {POINTS * 8} (' in res.stdout
    for f in no_meta.glob('*.mcap'):
        f.unlink()
    assert_one_line_error(run_cli('--bag', str(no_meta), '--out', str(tmp_path / 'o')), 'nometa', 'metadata.yaml')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'this is not a bag at all' * 100)
    assert_one_line_error(run_cli('--bag', str(junk), '--out', str(tmp_path / 'o')), 'junk.mcap')
    assert_one_line_error(run_cli('--bag', str(tmp_path / 'missing'), '--out', str(tmp_path / 'o')), 'missing')
    assert_one_line_error(run_cli('--bag', str(path), '--range-topics', '/odom', '--out', str(tmp_path / 'o')),
                          '/odom', 'nav_msgs/msg/Odometry', 'not sensor_msgs/msg/Range')
    # a bag without Range topics
    norange = tmp_path / 'norange'
    with Writer(norange, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/odom', ODOM, typestore=typestore())
        writer.write(conn, 1, typestore().serialize_cdr(odom_message(np.zeros(3), 1), ODOM))
    assert_one_line_error(run_cli('--bag', str(norange), '--out', str(tmp_path / 'o')), 'norange',
                          'no sensor_msgs/msg/Range topics')
    assert_one_line_error(run_cli('--bag', str(path), '--range-topics', '/nothere', '--out', str(tmp_path / 'o')),
                          'no topic /nothere')


def test_truncated_and_corrupt_bags_use_the_readable_prefix(tmp_path):
    path = ROOT / 'bags' / 'lab'               # 4500 points: several 1 MiB chunks
    data = (path / 'lab.mcap').read_bytes()
    total = 4500 * 8
    cut = tmp_path / 'cut'
    shutil.copytree(path, cut)
    (cut / 'lab.mcap').write_bytes(data[: len(data) * 2 // 3])
    res = run_cli('--bag', str(cut), '--out', str(tmp_path / 'cut_map'), '--clear-on-max', 'off')
    assert res.returncode == 0, res.stderr
    assert 'Traceback' not in res.stderr and 'warning:' in res.stderr and 'messages' in res.stderr
    fused = int(res.stdout.split(' readings fused')[0].split()[-1])
    assert 0 < fused < total
    flipped = tmp_path / 'flipped'
    shutil.copytree(path, flipped)
    bad = bytearray(data)
    middle = len(bad) // 2
    bad[middle:middle + 64] = bytes(b ^ 0xFF for b in bad[middle:middle + 64])
    (flipped / 'lab.mcap').write_bytes(bytes(bad))
    res = run_cli('--bag', str(flipped), '--out', str(tmp_path / 'flip_map'))
    assert 'Traceback' not in res.stderr
    if res.returncode == 0:
        assert 'warning:' in res.stderr
        assert int(res.stdout.split(' readings fused')[0].split()[-1]) < total
    else:
        assert_one_line_error(res, 'flipped')


def test_table1_from_a_bag_equals_table1_simulated(tmp_path):
    import json

    from sonar_fusion_experiments.table1 import main as table1_main
    assert table1_main(['--bag', str(ROOT / 'bags' / 'lab'), '--world', 'lab', '--rules', 'bayes,dempster_shafer',
                        '--no-figures', '--out', str(tmp_path / 'bag')]) == 0
    assert table1_main(['--world', 'lab', '--rules', 'bayes,dempster_shafer', '--seed', '1', '--no-figures',
                        '--out', str(tmp_path / 'sim')]) == 0
    bag = json.loads((tmp_path / 'bag' / 'table1.json').read_text())['worlds']['lab']
    sim = json.loads((tmp_path / 'sim' / 'table1.json').read_text())['worlds']['lab']
    for rule in ('bayes', 'dempster_shafer'):
        # the bag carries float32 ranges and beam geometry: the same table to rounding
        assert bag[rule]['fitness'] == pytest.approx(sim[rule]['fitness'], abs=2e-4)
        assert bag[rule]['found'] == sim[rule]['found']


def test_fast_range_parser_equals_rosbags(recorded):
    from fusion_mapper.cdr import parse_range
    from sonar_fusion_common.stamps import stamp_to_ns
    _, _, path = recorded
    with AnyReader([path], default_typestore=typestore()) as reader:
        conns = [c for c in reader.connections if c.msgtype == 'sensor_msgs/msg/Range']
        n = 0
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            want = (stamp_to_ns(m.header.stamp), m.header.frame_id, m.field_of_view, m.min_range, m.max_range, m.range)
            got = parse_range(raw)
            assert got[:2] == want[:2] and np.array_equal(np.float32(got[2:]), np.float32(want[2:]), equal_nan=True)
            n += 1
    assert n == POINTS * 8
    assert parse_range(b'\x00\x00\x00\x00' + b'\x01' * 8) is None     # big-endian or short: not parsed


def test_sqlite3_bags_are_read_too(recorded, tmp_path):
    """The same messages stored as rosbag2 sqlite3 give the same map (rosbags' AnyReader)."""
    _, _, path = recorded
    out = tmp_path / 'sq'
    with AnyReader([path], default_typestore=typestore()) as reader, \
            Writer(out, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=typestore(),
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        for c, t, raw in reader.messages():
            writer.write(conns[c.id], t, raw)
    assert list(out.glob('*.db3'))
    assert np.array_equal(replay(out).occupancy(), replay(path).occupancy())
