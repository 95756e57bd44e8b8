"""Benchmark: time to ready of each node and time of bag_to_map, with an empty numba cache (cold)
and with the cache the cold run left (warm).

Each node is started as installed (ros2_ws/install/<pkg>/lib/<pkg>/<exe>, as ``ros2 run`` does and
tests/ros_harness.py does) with NUMBA_CACHE_DIR pointing at a folder of the run's own, on a
domain of its own; another rclpy process (this one) times it until its ready log line and until
the ROS graph shows it: the mapper's subscriptions (this process offers the Range topics and odom,
as a simulator would, since its input QoS ``auto`` subscribes once a publisher is seen), the
planner's subscriptions (map and ground_truth_map), the simulator's publishers. Then
``bag_to_map --bag bags/lab --rule bayes``. One table: wall seconds and the process's CPU seconds
at that moment (best of ``--repeat``, each cold run with a new empty cache).

    python bench/bench_cold_start.py [--repeat 1]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from ros_harness import Client, executable, next_domain  # noqa: E402


@dataclass
class Node:
    """A node to time: its executable, its ready log line, what the graph shows once it is up."""

    package: str
    name: str
    ready: str                      # text of its ready log line
    subscribes: tuple[str, ...] = ()     # topics it subscribes (this process offers them)
    publishes: tuple[str, ...] = ()      # topics it publishes


NODES = (
    Node('fusion_mapper', 'fusion_mapper_node', 'ready (kernel loaded',
         subscribes=tuple(f'sonar/range_{i}' for i in range(8)) + ('odom',)),
    Node('sonar_sim', 'sonar_sim_node', 'waiting for 1 subscriber', publishes=('sonar/range_0', 'odom')),
    Node('astar_planner', 'astar_planner_node', 'pairs), lethal', subscribes=('map', 'ground_truth_map')),
)


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process (all its threads) from /proc."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def offer(client: Client, topic: str):
    """A reliable publisher of the topic's type (what the node subscribes to)."""
    from nav_msgs.msg import OccupancyGrid, Odometry
    from sensor_msgs.msg import Range

    from sonar_fusion_common.ros_messages import MAP_QOS, sensor_qos
    if '/sonar/' in topic:
        return client.node.create_publisher(Range, topic, sensor_qos(True))
    if topic.endswith('/odom'):
        return client.node.create_publisher(Odometry, topic, sensor_qos(True))
    return client.node.create_publisher(OccupancyGrid, topic, MAP_QOS)


def time_node(node: Node, cache: Path, timeout: float) -> tuple[float, float, float, float]:
    """(log s, log cpu s, graph s, graph cpu s) from the start of the node's process."""
    domain = next_domain()
    home = Path(tempfile.mkdtemp(prefix='cold_start_'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_HOME=str(home),
               NUMBA_CACHE_DIR=str(cache), RCUTILS_LOGGING_BUFFERED_STREAM='0', PYTHONUNBUFFERED='1')
    client = Client(domain, 'cold_start_bench')
    ns = f'/cold_start_{os.getpid()}_{domain}'      # a namespace of its own: no other process's node counts
    pubs = [offer(client, f'{ns}/{topic}') for topic in node.subscribes]
    log = home / 'node.log'
    t0 = time.perf_counter()
    proc = subprocess.Popen([str(executable(node.package, node.name)), '--ros-args', '-r', f'__ns:={ns}'], env=env,
                            stdout=log.open('w'), stderr=subprocess.STDOUT, start_new_session=True, cwd=home)
    marks: dict[str, tuple[float, float]] = {}

    def graph_up() -> bool:
        if node.subscribes:
            return all(p.get_subscription_count() > 0 for p in pubs)
        return all(client.node.count_publishers(f'{ns}/{t}') > 0 for t in node.publishes)
    try:
        deadline = t0 + timeout
        while len(marks) < 2:
            if time.perf_counter() > deadline or proc.poll() is not None:
                raise RuntimeError(f'{node.name} not ready after {time.perf_counter() - t0:.0f} s:\n'
                                   + log.read_text()[-2000:])
            client.executor.spin_once(timeout_sec=0.02)
            now = time.perf_counter()
            if 'log' not in marks and node.ready in log.read_text():
                marks['log'] = (now - t0, cpu_seconds(proc.pid))
            if 'graph' not in marks and graph_up():
                marks['graph'] = (now - t0, cpu_seconds(proc.pid))
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()
        client.close()
        shutil.rmtree(home, ignore_errors=True)
    return (*marks['log'], *marks['graph'])


def time_bag_to_map(cache: Path) -> tuple[float, float]:
    """(wall s, CPU s) of bag_to_map on the bundled lab bag with the bayes rule."""
    out = Path(tempfile.mkdtemp(prefix='cold_start_map_'))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    proc = subprocess.Popen([str(executable('fusion_mapper', 'bag_to_map')), '--bag', str(ROOT / 'bags' / 'lab'),
                             '--rule', 'bayes', '--out', str(out / 'lab')], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    shutil.rmtree(out, ignore_errors=True)
    if proc.returncode:
        raise RuntimeError(f'bag_to_map failed: {proc.stderr.read() if proc.stderr else ""}')
    return wall, usage.ru_utime + usage.ru_stime


def best(runs: list[tuple[float, ...]]) -> tuple[float, ...]:
    """Each column's minimum over the runs."""
    return tuple(min(r[i] for r in runs) for i in range(len(runs[0])))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=1, help='runs of each (cold ones with a new empty cache)')
    parser.add_argument('--timeout', type=float, default=300.0, help='seconds a node may take to be ready')
    parser.add_argument('--only', default='', help='comma-separated executables to time (default: all and bag_to_map)')
    args = parser.parse_args()
    load = os.getloadavg()
    print(f'{os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the start')
    only = set(filter(None, args.only.split(',')))
    rows = []
    for node in NODES:
        if only and node.name not in only:
            continue
        cold, warm = [], []
        for _ in range(args.repeat):
            cache = Path(tempfile.mkdtemp(prefix='cold_start_numba_'))
            cold.append(time_node(node, cache, args.timeout))
            warm.append(time_node(node, cache, args.timeout))
            shutil.rmtree(cache, ignore_errors=True)
        c, w = best(cold), best(warm)
        what = 'subscribed' if node.subscribes else 'publishing'
        rows.append((f'{node.name}: ready line', c[0], c[1], w[0], w[1]))
        rows.append((f'{node.name}: {what}', c[2], c[3], w[2], w[3]))
    cold, warm = [], []
    for _ in range(args.repeat if not only or 'bag_to_map' in only else 0):
        cache = Path(tempfile.mkdtemp(prefix='cold_start_numba_'))
        cold.append(time_bag_to_map(cache))
        warm.append(time_bag_to_map(cache))
        shutil.rmtree(cache, ignore_errors=True)
    if cold:
        c, w = best(cold), best(warm)
        rows.append(('bag_to_map --bag bags/lab --rule bayes', c[0], c[1], w[0], w[1]))
    print(f'\n| {"from the start of the process":<40} | cold s | (CPU s) | warm s | (CPU s) |')
    print(f'|{"-" * 42}|--------|---------|--------|---------|')
    for name, *v in rows:
        print(f'| {name:<40} | {v[0]:6.1f} | {v[1]:7.1f} | {v[2]:6.1f} | {v[3]:7.1f} |')
    load = os.getloadavg()
    print(f'\nload average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end; best of {args.repeat}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
