"""The live view in Foxglove: bag_to_map --view served to a real WebSocket client speaking the
Foxglove protocol, and --view-mcap read back with the mcap reader; the view layout against the
channels the server advertises."""
from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from foxglove_client import TIMEOUT, FoxgloveClient, grid_cells, line, scene_lines, scene_metadata

from fusion_mapper.bag_to_map import replay, true_map
from sonar_fusion_common.geometry import GridGeometry

pytest.importorskip('foxglove')
websockets = pytest.importorskip('websockets')

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'lab'
LAYOUT = ROOT / 'src' / 'sonar_fusion_experiments' / 'config' / 'sonar_fusion_view.foxglove.json'
CHANNELS = {'/map': 'foxglove.Grid', '/ground_truth_map': 'foxglove.Grid', '/cones': 'foxglove.SceneUpdate',
            '/robot': 'foxglove.PoseInFrame', '/robot/path': 'foxglove.PosesInFrame',
            '/counters': 'sonar_fusion.Counters'}


def test_the_grid_reader_reads_what_the_sdk_writes():
    """foxglove_client's field numbers are those the SDK encodes (else the live tests prove nothing)."""
    from foxglove import messages as m
    cells = np.arange(-1, 11, dtype=np.int8).reshape(3, 4)
    msg = m.Grid(frame_id='odom', column_count=4, row_stride=4, cell_stride=1, cell_size=m.Vector2(x=0.1, y=0.1),
                 fields=[m.PackedElementField(name='occupancy', offset=0, type=m.PackedElementFieldNumericType.Int8)],
                 data=cells.tobytes())
    frame, got = grid_cells(bytes(msg.encode()))
    assert frame == 'odom' and np.array_equal(got, cells)


# -- bag_to_map --view and a Foxglove WebSocket client -----------------------------------------------
async def _session(tmp: Path) -> dict:
    """Run bag_to_map --view, connect, subscribe to every channel, collect until the final map
    equals the map file, end the tool with SIGINT; what was seen."""
    out, mcap = tmp / 'lab', tmp / 'lab_view.mcap'
    proc = await asyncio.create_subprocess_exec(
        sys.executable, '-m', 'fusion_mapper.bag_to_map', '--bag', str(BAG), '--out', str(out), '--view',
        '--view-port', '0', '--view-wait-client', str(TIMEOUT), '--view-rate', '1000', '--view-mcap', str(mcap),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, start_new_session=True)
    seen: list[str] = []
    try:
        url = (await asyncio.wait_for(line(proc, r'^view: (ws://127\.0\.0\.1:\d+) ', seen), TIMEOUT)).group(1)
        async with FoxgloveClient(url, CHANNELS) as client:
            grids: dict[str, list[np.ndarray]] = {'/map': [], '/ground_truth_map': []}
            counters: list[dict] = []
            topics_seen: set[str] = set()
            done = asyncio.ensure_future(line(proc, r'^view: mapping done', seen))
            recv = asyncio.ensure_future(client.receive())
            final = None
            while final is None or not (grids['/map'] and np.array_equal(grids['/map'][-1], final)):
                waiting = {recv} if final is not None else {recv, done}
                ready, _ = await asyncio.wait(waiting, timeout=TIMEOUT, return_when=asyncio.FIRST_COMPLETED)
                assert ready, 'no message from the view for a long time:\n' + ''.join(seen)
                if done in ready:
                    done.result()
                    final = np.load(out.with_suffix('.npz'))['occupancy']    # written before "mapping done"
                if recv not in ready:
                    continue
                topic, payload = recv.result()
                recv = asyncio.ensure_future(client.receive())
                topics_seen.add(topic)
                if topic in grids:
                    frame, cells = grid_cells(payload)
                    assert frame == 'odom'
                    grids[topic].append(cells)
                elif topic == '/counters':
                    counters.append(json.loads(payload))
            # the tool waits at the end while a client is connected: end it with Ctrl-C, as a user does
            os.killpg(proc.pid, signal.SIGINT)
            code = await asyncio.wait_for(proc.wait(), TIMEOUT)
            recv.cancel()
        stderr = (await proc.stderr.read()).decode() if proc.stderr else ''
        return {'channels': client.channels, 'grids': grids, 'counters': counters, 'topics': topics_seen,
                'final': final, 'code': code, 'stderr': stderr, 'stdout': ''.join(seen), 'mcap': mcap, 'out': out}
    finally:
        if proc.returncode is None:
            os.killpg(proc.pid, signal.SIGKILL)
            await proc.wait()


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    return asyncio.run(_session(tmp_path_factory.mktemp('view')))


def test_a_foxglove_client_sees_the_map_grow_into_the_map_bag_to_map_writes(session):
    s = session
    assert s['code'] == 0, s['stderr']
    types = {c['topic']: (c['schemaName'], c['encoding']) for c in s['channels'].values()}
    assert {t: name for t, (name, _) in types.items()} == CHANNELS
    assert types['/map'][1] == 'protobuf' and types['/counters'][1] == 'json'
    assert s['topics'] == set(CHANNELS)                            # every channel sent something
    maps = s['grids']['/map']
    assert np.array_equal(maps[-1], s['final'])                    # the last grid is the map file's
    assert len(maps) >= 3 and len({m.tobytes() for m in maps}) >= 3    # and it grew in steps
    known = [int((m >= 0).sum()) for m in maps if m.shape == maps[-1].shape]
    assert known == sorted(known) and known[0] < known[-1]
    truth, _, _, _ = true_map(BAG)
    assert np.array_equal(s['grids']['/ground_truth_map'][-1], truth)
    assert s['counters'][-1]['fused'] == 35597 and s['counters'][-1]['received'] == 36000
    assert 'mapping done; serving the final map while a client is connected' in s['stdout']


def test_the_view_does_not_change_the_map(session, tmp_path):
    """The same bag without a view, in the same process as a test: the same map, bit for bit."""
    final = np.load(session['out'].with_suffix('.npz'))
    plain = replay(BAG)
    assert np.array_equal(final['occupancy'], plain.occupancy())
    assert np.array_equal(final['state'], plain.grid.evidence_layers())


def test_the_mcap_file_holds_the_same_channels_and_the_map_as_it_grew(session):
    from mcap.reader import make_reader
    with open(session['mcap'], 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == CHANNELS
        encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
        assert encodings['/map'] == 'protobuf' and encodings['/counters'] == 'json'
        maps = [grid_cells(m.data)[1] for _, c, m in reader.iter_messages(topics=['/map'])]
    assert len(maps) == 19                                         # 36,000 readings, 2,000 a batch, and the end
    assert np.array_equal(maps[-1], session['final'])
    assert len({m.tobytes() for m in maps}) >= 10


def test_the_view_layout_names_only_channels_the_server_advertises(session):
    layout = json.loads(LAYOUT.read_text())
    advertised = {c['topic'] for c in session['channels'].values()}
    named = set(layout['configById']['3D!sonarfusionview']['topics'])
    named |= {p['topicPath'].split('.')[0] for k, p in layout['configById'].items() if 'topicPath' in p}
    assert named and named <= advertised
    assert named == advertised                                     # and shows every one of them


def test_without_foxglove_sdk_the_view_is_refused_in_one_line(tmp_path):
    """foxglove-sdk is optional: without it bag_to_map maps as before, and --view says what is missing."""
    import subprocess
    block = ('import sys, importlib.abc\n'
             'class B(importlib.abc.MetaPathFinder):\n'
             '    def find_spec(self, name, path=None, target=None):\n'
             '        if name.split(".")[0] == "foxglove":\n'
             '            raise ModuleNotFoundError("no foxglove", name=name)\n'
             'sys.meta_path.insert(0, B())\n'
             'from fusion_mapper.bag_to_map import main\n'
             'sys.exit(main(sys.argv[1:]))\n')
    args = [sys.executable, '-c', block, '--bag', str(BAG), '--out', str(tmp_path / 'lab')]
    plain = subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT)
    assert plain.returncode == 0, plain.stderr
    res = subprocess.run([*args, '--view'], capture_output=True, text=True, timeout=TIMEOUT)
    assert res.returncode == 2 and 'Traceback' not in res.stderr
    assert res.stderr.strip().startswith('bag_to_map: the live view needs foxglove-sdk (pip install foxglove-sdk==')


def test_batches_may_change_size_between_batches_and_the_map_stays_the_same():
    """bag_to_map --view fuses small batches only while someone watches (asked after every batch)."""
    sizes = iter([65536, 1000, 3000, 1000] + [5000] * 100)
    calls: list[int] = []
    live = replay(BAG, batch=lambda: next(sizes), on_batch=lambda intake, t: calls.append(t))
    plain = replay(BAG)
    assert np.array_equal(live.grid.evidence_layers(), plain.grid.evidence_layers())
    assert len(calls) == 1      # the first batch (65,536 readings) would hold the whole bag: only the end
    calls.clear()
    sizes = iter([1000, 3000] + [5000] * 100)
    live = replay(BAG, batch=lambda: next(sizes), on_batch=lambda intake, t: calls.append(t))
    assert np.array_equal(live.grid.evidence_layers(), plain.grid.evidence_layers())
    # 1000, 3000, then 6 x 5000 (34,000 of the 36,000 readings), and the end
    assert len(calls) == 1 + 1 + 6 + 1 and calls == sorted(calls)


def test_a_view_without_a_server_writes_plans_and_poses_to_mcap(tmp_path):
    """The View's channels a planning tool uses, in an MCAP file alone (no port opened)."""
    from mcap.reader import make_reader

    from fusion_mapper.view import View
    view = View(port=None, mcap=tmp_path / 'v.mcap', maps=('/bayes/map', '/fuzzy_max/map'), plans=True)
    assert view.url is None and view.watched() and view.due()
    pts = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.0]])
    view.planned([(pts, np.array([False, True, False]))], 5, 'odom', metadata={'map': 'final', 'found': 1})
    view.pose((1.0, 2.0, 0.5), 6, 'odom')
    view.grid('/bayes/map', np.zeros((2, 3), dtype=np.int8), GridGeometry(width=3, height=2, resolution=0.1), 7,
              'odom')
    with pytest.raises(ValueError, match='no /ground_truth_map'):
        view.grid('/ground_truth_map', np.zeros((2, 3), dtype=np.int8),
                  GridGeometry(width=3, height=2, resolution=0.1), 8, 'odom')
    view.close()
    with open(tmp_path / 'v.mcap', 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()}
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        plans = [scene_lines(m.data) for _, _, m in reader.iter_messages(topics=['/plans'])]
        meta, = [scene_metadata(m.data) for _, _, m in reader.iter_messages(topics=['/plans'])]
    assert schemas['/plans'] == 'foxglove.SceneUpdate' and '/ground_truth_map' not in schemas
    # the path, blue, red at its unsafe point (foxglove_client reads the lines as the SDK wrote them)
    (path,), = plans
    assert np.allclose(path['points'], pts) and path['color'] is None
    assert [c[0] > 0.5 for c in path['colors']] == [False, True, False]
    assert meta == {'map': 'final', 'found': '1'}
    # an MCAP file holds the channels that carried something
    assert counts == {'/bayes/map': 1, '/robot': 1, '/robot/path': 1, '/plans': 1}


def test_a_port_in_use_is_refused_in_one_line(tmp_path):
    import socket
    import subprocess
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', '--bag', str(BAG), '--out',
                              str(tmp_path / 'lab'), '--view', '--view-port', str(port)], capture_output=True,
                             text=True, timeout=TIMEOUT)
    assert res.returncode == 2 and 'Traceback' not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert res.stderr.startswith(f'bag_to_map: cannot serve the live view on 127.0.0.1:{port}: ')
    assert not (tmp_path / 'lab.yaml').exists()                      # refused before mapping


@pytest.mark.nodes          # starts a process (bag_to_map, not a node)
def test_ctrl_c_ends_the_wait_even_when_started_with_sigint_ignored(tmp_path):
    """A script's background job starts its children with SIGINT ignored, and Python keeps that:
    the view puts Ctrl-C (and SIGTERM) back before it shows its address, so the wait for a client
    ends, in one line (sent as soon as the address is shown: no race with the handler)."""
    import signal
    import subprocess
    proc = subprocess.Popen([sys.executable, '-m', 'fusion_mapper.bag_to_map', '--bag', str(BAG), '--out',
                             str(tmp_path / 'lab'), '--view', '--view-port', '0', '--view-wait-client', '600'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()                    # the view is up: the wait for a client has begun
        assert line.startswith('view: ws://127.0.0.1:'), line
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=TIMEOUT)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert err.strip() == 'bag_to_map: interrupted; nothing written' and not (tmp_path / 'lab.yaml').exists()


def test_a_bag_without_a_true_map_is_viewed_without_one(tmp_path):
    """A robot's log has no OccupancyGrid: --view-mcap writes the map as it grew, and no true map."""
    from mcap.reader import make_reader
    from robot_logs import write_pioneer_bag

    from fusion_mapper.bag_to_map import main
    bag = write_pioneer_bag(tmp_path / 'pioneer').path
    mcap = tmp_path / 'pioneer.mcap'
    assert main(['--bag', str(bag), '--out', str(tmp_path / 'map'), '--sensor-ring', 'pioneer_p3dx', '--odom-topic',
                 '/RosAria/pose', '--pointcloud-topics', '/RosAria/sonar', '--range-topics', '', '--view-mcap',
                 str(mcap), '--view-batch', '1000']) == 0
    with open(mcap, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()}
    assert '/ground_truth_map' not in counts and counts['/map'] >= 5 and counts['/cones'] == counts['/map']


def test_the_readme_says_how_to_see_the_map_live_in_three_lines():
    """The README's three lines: a bag_to_map command line that parses, the default port's address and
    the layout this file checks against the server."""
    import shlex

    from fusion_mapper.bag_to_map import build_parser
    text = (ROOT / 'README.md').read_text().splitlines()
    command = 'bag_to_map --bag bags/lab --out maps/lab --view'
    start = next(i for i, t in enumerate(text) if t.strip().startswith(command))
    first, second, third = (t.strip() for t in text[start:start + 3])
    args = build_parser().parse_args(shlex.split(first, comments=True)[1:])
    assert args.view and args.view_port == 8765 and args.bag == ['bags/lab']
    assert second.endswith(f'ws://127.0.0.1:{args.view_port}')
    assert (ROOT / third.split()[-1]) == LAYOUT and LAYOUT.exists()
    assert 'three lines' in text[start - 2]
