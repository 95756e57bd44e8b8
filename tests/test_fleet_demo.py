"""scripts/fleet_demo.sh's demo on a small workload: three robots, their mappers, one merger and one
planner over DDS; it ends by itself, the merged evidence is the offline merge, no process is left."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import next_domain, processes_in

pytestmark = pytest.mark.nodes


def test_the_fleet_demo_merges_exactly_and_beats_every_single_robot(workspace, tmp_path):
    res = subprocess.run([sys.executable, '-m', 'sonar_fusion_experiments.fleet_demo', '--points', '150', '--rate',
                          '40', '--domain', str(next_domain())], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    assert 'the merged evidence equals merge_evidence of the three checkpoints (bitwise): yes' in out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if re.match(r'/robot\d ', line)}
    assert set(rows) == {'/robot1', '/robot2', '/robot3'}
    merged = float(re.search(r'^merged\s+(\S+)', out, re.M).group(1))
    assert merged >= max(float(r[1]) for r in rows.values())
    for row in rows.values():
        assert int(row[2]) > 0 and int(row[3]) > 0            # evidence and raw bytes a second
    logdir = Path(re.search(r'logs in (\S+)', out).group(1))
    assert logdir.is_dir() and processes_in(logdir) == []
