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
