"""The README's main job, end to end on a small workload: every process started and stopped."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import executable, next_domain, processes_in

pytestmark = pytest.mark.nodes


def test_live_demo_fuses_every_reading_and_prints_the_table(workspace, tmp_path):
    exe = executable('sonar_fusion_experiments', 'sonar_fusion_demo')
    res = subprocess.run([str(exe), '--points', '150', '--rate', '100', '--domain', str(next_domain())],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = {line.split()[0]: line.split() for line in res.stdout.splitlines()
            if line.split() and line.split()[0] in ('fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer')}
    assert set(rows) == {'fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer'}
    for rule, row in rows.items():
        assert row[1] == '1200' and row[2] == '0'          # handled = 150 x 8, lost = 0
        assert 0 < int(row[-1]) < 1200                   # fused: -inf and unused no-echo readings are not
        # live = offline up to the 0..100 quantisation of the published map
        assert float(row[3]) == pytest.approx(float(row[4].strip('[]')), abs=2e-3), rule
    # the demo's children run in its log folder: none may be left there
    logdir = Path(re.search(r'logs in (\S+)', res.stdout).group(1))
    assert logdir.is_dir() and processes_in(logdir) == []


def test_the_leftover_check_finds_a_process_left_behind(tmp_path):
    """The check above can fail: a process left in a folder is found there."""
    stray = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'], cwd=tmp_path)
    try:
        assert processes_in(tmp_path) == [stray.pid]
    finally:
        stray.kill()
        stray.wait()
    assert processes_in(tmp_path) == []


def test_fuse_world_command(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'sonar_fusion_experiments.fuse_world', '--points', '300', '--out',
                          str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert all((tmp_path / f'lab_{r}.png').exists() for r in ('true', 'fuzzy_max', 'bayes', 'dempster_shafer'))
    assert 'dempster_shafer' in res.stdout and 'fitness' in res.stdout


def test_the_demo_view_serves_the_four_maps_and_the_true_map(workspace, tmp_path):
    """sonar_fusion_demo --view: a Foxglove client gets /<rule>/map of every rule, the true map and
    the counters; the demo waits at the end while the client is connected, and Ctrl-C ends it."""
    import asyncio
    import json
    import os
    import signal
    import struct

    import numpy as np
    from test_view import SUBPROTOCOLS, TIMEOUT, grid_cells
    from test_view_node import free_port
    websockets = pytest.importorskip('websockets')
    rules = ('fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer')
    wanted = {f'/{r}/map' for r in rules} | {'/ground_truth_map', '/robot', '/robot/path', '/counters'}

    async def session() -> tuple[int, dict, dict, str]:
        exe = executable('sonar_fusion_experiments', 'sonar_fusion_demo')
        proc = await asyncio.create_subprocess_exec(
            str(exe), '--points', '150', '--rate', '100', '--domain', str(next_domain()), '--no-offline', '--view',
            '--view-port', str(free_port()), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
            cwd=tmp_path, start_new_session=True)
        assert proc.stdout is not None
        out: list[str] = []

        async def line(pattern: str) -> re.Match:
            while True:
                raw = await proc.stdout.readline()
                assert raw, 'the demo ended first:\n' + ''.join(out)
                out.append(raw.decode())
                if m := re.search(pattern, out[-1]):
                    return m
        try:
            url = (await asyncio.wait_for(line(r'^view: (ws://127\.0\.0\.1:\d+) '), TIMEOUT)).group(1)
            grids: dict[str, np.ndarray] = {}
            counters: dict = {}
            async with websockets.connect(url, subprotocols=list(SUBPROTOCOLS), max_size=None, proxy=None,
                                          open_timeout=TIMEOUT) as ws:
                channels: dict[int, dict] = {}
                while wanted - {c['topic'] for c in channels.values()}:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), TIMEOUT))
                    if msg['op'] == 'advertise':
                        channels.update({c['id']: c for c in msg['channels']})
                await ws.send(json.dumps({'op': 'subscribe',
                                          'subscriptions': [{'id': i, 'channelId': i} for i in channels]}))
                done = asyncio.ensure_future(line(r'^view: done; serving the final maps'))

                def complete() -> bool:
                    return set(grids) == wanted & {t for t in wanted if t.endswith('map')} and \
                        all(counters.get(f'{r}/handled') == 1200 for r in rules)
                recv = asyncio.ensure_future(ws.recv())
                while not (done.done() and complete()):
                    ready, _ = await asyncio.wait({recv, done} - ({done} if done.done() else set()), timeout=TIMEOUT,
                                                  return_when=asyncio.FIRST_COMPLETED)
                    assert ready, f'waited long: {sorted(grids)} {counters}\n' + ''.join(out)
                    if recv not in ready:
                        continue
                    data = recv.result()
                    recv = asyncio.ensure_future(ws.recv())
                    if isinstance(data, str):
                        continue
                    sub, = struct.unpack_from('<I', data, 1)
                    topic = channels[sub]['topic']
                    if topic.endswith('map'):
                        grids[topic] = grid_cells(data[13:])[1]
                    elif topic == '/counters':
                        counters = json.loads(data[13:])
                recv.cancel()
                os.killpg(proc.pid, signal.SIGINT)
                code = await asyncio.wait_for(proc.wait(), TIMEOUT)
            out.append((await proc.stdout.read()).decode())
            return code, grids, counters, ''.join(out)
        finally:
            if proc.returncode is None:
                os.killpg(proc.pid, signal.SIGKILL)
                await proc.wait()

    code, grids, counters, out = asyncio.run(session())
    assert code == 0, out
    for rule in rules:
        assert (grids[f'/{rule}/map'] >= 0).sum() > 1000, rule        # each rule's map, with cells known
        assert counters[f'{rule}/dropped_no_pose'] == 0
    assert (grids['/ground_truth_map'] == 100).sum() > 100           # the true map's walls
