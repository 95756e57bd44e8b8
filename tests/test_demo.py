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


def _table(stdout: str) -> dict[str, list[str]]:
    """The demo's table: rule -> its row's columns (rule, handled, lost, fitness, ..., found, collisions,
    unsafe, fused)."""
    rules = ('fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer')
    return {line.split()[0]: line.split() for line in stdout.splitlines() if line.split() and line.split()[0] in rules}


async def _demo_view_session(tmp_path, wanted: set[str], rules: tuple[str, ...]) -> tuple[int, dict, str]:
    """sonar_fusion_demo --view and a Foxglove client until every map, the plans of every rule and
    the cones arrived and the demo waits at the end; then SIGINT. (exit code, what came, stdout)."""
    import asyncio
    import json
    import os
    import signal

    from foxglove_client import TIMEOUT, FoxgloveClient, grid_cells, line, scene_lines, scene_metadata
    from test_view_node import free_port
    exe = executable('sonar_fusion_experiments', 'sonar_fusion_demo')
    proc = await asyncio.create_subprocess_exec(
        # 150 points in 7.5 s: time for the planners to plan on the maps as they grow (every 3 s)
        str(exe), '--points', '150', '--rate', '20', '--domain', str(next_domain()), '--no-offline', '--view',
        '--view-port', str(free_port()), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
        cwd=tmp_path, start_new_session=True)
    out: list[str] = []
    got: dict = {'grids': {}, 'counters': {}, 'plans': {}, 'rounds': {}, 'cones': []}
    try:
        url = (await asyncio.wait_for(line(proc, r'^view: (ws://127\.0\.0\.1:\d+) ', out), TIMEOUT)).group(1)
        async with FoxgloveClient(url, wanted) as client:
            done = asyncio.ensure_future(line(proc, r'^view: done; serving the final maps', out))

            def complete() -> bool:
                return set(got['grids']) == {t for t in wanted if t.endswith('map')} and bool(got['cones']) and \
                    set(got['plans']) == set(rules) and all(got['counters'].get(f'{r}/handled') == 1200 for r in rules)
            recv = asyncio.ensure_future(client.receive())
            while not (done.done() and complete()):
                ready, _ = await asyncio.wait({recv, done} - ({done} if done.done() else set()), timeout=TIMEOUT,
                                              return_when=asyncio.FIRST_COMPLETED)
                assert ready, f'waited long: {sorted(got["grids"])} {sorted(got["plans"])}\n' + ''.join(out)
                if recv not in ready:
                    continue
                topic, payload = recv.result()
                recv = asyncio.ensure_future(client.receive())
                if topic.endswith('map'):
                    got['grids'][topic] = grid_cells(payload)[1]
                elif topic == '/counters':
                    got['counters'] = json.loads(payload)
                elif topic.endswith('/plans'):               # the paths planned on the maps so far, then the final
                    rule, meta = topic.split('/')[1], scene_metadata(payload)
                    got['rounds'].setdefault(rule, []).append(meta['map'])
                    if meta['map'] == 'final':
                        got['plans'][rule] = scene_lines(payload)
                elif topic == '/cones':
                    got['cones'].append(scene_lines(payload))
            recv.cancel()
            got['schemas'] = client.schemas()
            os.killpg(proc.pid, signal.SIGINT)
            code = await asyncio.wait_for(proc.wait(), TIMEOUT)
        assert proc.stdout is not None
        out.append((await proc.stdout.read()).decode())
        return code, got, ''.join(out)
    finally:
        if proc.returncode is None:
            os.killpg(proc.pid, signal.SIGKILL)
            await proc.wait()


def test_the_demo_view_serves_the_maps_cones_and_planned_paths(workspace, tmp_path):
    """sonar_fusion_demo --view: a Foxglove client gets /<rule>/map of every rule, the true map, the
    newest cones, the counters and each rule's planned paths, while the maps grow and on the final
    maps (as many as the table says were found, red points exactly on the paths the table counts
    unsafe); the demo waits at the end while the client is connected, and Ctrl-C ends it."""
    import asyncio
    pytest.importorskip('websockets')
    rules = ('fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer')
    wanted = {f'/{r}/map' for r in rules} | {f'/{r}/plans' for r in rules} | {
        '/ground_truth_map', '/cones', '/robot', '/robot/path', '/counters'}
    code, got, out = asyncio.run(_demo_view_session(tmp_path, wanted, rules))
    assert code == 0, out
    assert {t: s for t, s in got['schemas'].items() if t in ('/cones', '/bayes/plans')} == {
        '/cones': 'foxglove.SceneUpdate', '/bayes/plans': 'foxglove.SceneUpdate'}
    table = _table(out)
    for rule in rules:
        assert (got['grids'][f'/{rule}/map'] >= 0).sum() > 1000, rule        # each rule's map, with cells known
        assert got['counters'][f'{rule}/dropped_no_pose'] == 0
        found, unsafe = int(table[rule][6].split('/')[0]), int(table[rule][8])
        paths = got['plans'][rule]
        assert len(paths) == found, rule                                 # every path found, drawn
        assert all(len(p['colors']) == len(p['points']) >= 2 for p in paths)
        red = [any(c[0] > 0.5 and c[2] < 0.5 for c in p['colors']) for p in paths]
        assert sum(red) == unsafe, rule                                  # red only on the unsafe paths
    assert sum(int(table[r][8]) for r in rules) > 0          # this run has unsafe paths (Bayes, D-S: 4 each)
    # paths planned on the maps as they grew (every 3 s while a client watches), then on the final maps
    assert all(got['rounds'][r][0] == 'so far' and got['rounds'][r][-1] == 'final' for r in rules), got['rounds']
    # the newest cones: the ring's 8 sonars' outlines (apex, arc, apex)
    assert any(len(lines) == 8 and all(len(ln['points']) == 11 for ln in lines) for lines in got['cones'])
    assert (got['grids']['/ground_truth_map'] == 100).sum() > 100           # the true map's walls
