"""Every way a user or a script stops a node ends it cleanly: exit 0, no traceback, no rosout
error. Each pattern (SIGINT; SIGTERM; SIGINT then a second SIGINT during the clean-up; SIGTERM
then SIGINT), sent to the process group as a launch file or a script's group kill does, 20 times
over the three installed nodes, the bag recorder (whose bag must be finalised) and the bag player,
at varying moments after they are up."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from ros_harness import ROOT, executable, next_domain

pytestmark = pytest.mark.nodes            # starts the installed executables

NODES = (('sonar_sim', 'sonar_sim_node', ()), ('fusion_mapper', 'fusion_mapper_node', ()),
         ('astar_planner', 'astar_planner_node', ()), ('sonar_sim', 'bag_recorder', ('--out', 'rec')),
         ('sonar_sim', 'bag_player', ('--bag', str(ROOT / 'bags' / 'lab'), '--loop')))
PATTERNS = {'SIGINT': (signal.SIGINT,), 'SIGTERM': (signal.SIGTERM,),
            'SIGINT twice': (signal.SIGINT, signal.SIGINT), 'SIGTERM then SIGINT': (signal.SIGTERM, signal.SIGINT)}
RUNS = 20
BAD = ('Traceback', 'rosout', 'RCLError', 'KeyboardInterrupt', 'Exception')


def stop_once(package: str, name: str, args: tuple[str, ...], signals: tuple[int, ...], delays: tuple[float, float],
              home: Path) -> str:
    """Start a node, wait for its first log line, signal its group; what went wrong ('' if nothing)."""
    log = home / f'{name}.log'
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_HOME=str(home), RCUTILS_LOGGING_BUFFERED_STREAM='0', PYTHONUNBUFFERED='1')
    with log.open('w') as out:
        proc = subprocess.Popen([str(executable(package, name)), *args], env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True, cwd=home)
    try:
        deadline = time.monotonic() + 60
        while '[INFO]' not in log.read_text():          # up: the node has logged its start
            if proc.poll() is not None or time.monotonic() > deadline:
                return f'did not start (rc {proc.poll()}): {log.read_text()[-500:]}'
            time.sleep(0.02)
        time.sleep(delays[0])                           # a varying moment of its life
        for k, sig in enumerate(signals):
            os.killpg(proc.pid, sig)
            if k == 0 and len(signals) > 1:
                time.sleep(delays[1])                   # the second one lands in the clean-up
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            return f'still running 60 s after {[signal.Signals(s).name for s in signals]}: {log.read_text()[-800:]}'
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = log.read_text()
    bad = [line for line in text.splitlines() if any(word in line for word in BAD)]
    if name == 'bag_recorder' and not (home / 'rec' / 'metadata.yaml').exists():
        bad.append('the bag was not finalised (no metadata.yaml)')
    return '' if rc == 0 and not bad else f'rc {rc}: {bad[:3] or text[-300:]}'


@pytest.mark.parametrize('pattern', PATTERNS)
def test_every_stop_is_clean(pattern, tmp_path):
    rng = np.random.default_rng(sorted(PATTERNS).index(pattern))
    jobs = []
    for run in range(RUNS):
        package, name, args = NODES[run % len(NODES)]
        home = tmp_path / f'run{run}'
        home.mkdir()
        jobs.append((package, name, args, PATTERNS[pattern], (float(rng.uniform(0, 0.5)), float(rng.uniform(0, 0.2))),
                     home))
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(lambda job: stop_once(*job), jobs))
    failures = [f'{job[1]} run {k}: {res}' for k, (job, res) in enumerate(zip(jobs, results, strict=True)) if res]
    assert not failures, '\n'.join(failures)
