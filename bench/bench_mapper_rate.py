"""Benchmark: Range messages at rising rates into a running fusion_mapper_node, against the floor.

Starts the installed mapper (reliable input: KEEP_ALL, nothing may be lost) on a private domain
and publishes odometry + 8 Range messages per sensing instant (serialised once, so the publisher
is not the limit) for ``--seconds`` at each rate. Per rate it reports the rate achieved (KEEP_ALL:
a reader that cannot keep up slows the publisher), readings handled by the mapper, lost, and the
time from the last message until the mapper had handled everything (its backlog; the mapper's
counters come once a second, the floor's five times). The floor is
the same stream into a subscriber process that does nothing with its messages (rclpy's own cost
of receiving them); the mapper's sustained rate over the floor's is the ratio reported.

    source scripts/ros_env.sh && python bench/bench_mapper_rate.py [--load 1] [--seconds 3]

``--load N`` keeps N busy processes on the cores during the whole run.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / 'ros2_ws' / 'install' / 'fusion_mapper' / 'lib' / 'fusion_mapper' / 'fusion_mapper_node'
FLOOR = '''
import sys, rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
from sensor_msgs.msg import Range
from nav_msgs.msg import Odometry
from std_msgs.msg import UInt64
rclpy.init()
node = rclpy.create_node('floor_subscriber')
qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
n = [0]
def got(raw):
    n[0] += 1
for i in range(8):
    node.create_subscription(Range, f'sonar/range_{i}', got, qos, raw=True)
node.create_subscription(Odometry, 'odom', lambda raw: None, qos, raw=True)
pub = node.create_publisher(UInt64, 'floor_count', 10)
node.create_timer(0.2, lambda: pub.publish(UInt64(data=n[0])))
rclpy.spin(node)
'''


def start(cmd: list[str], home: str) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=dict(os.environ, ROS_HOME=home), stdout=open(Path(home) / 'log.txt', 'a'),
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen) -> None:
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0, help='publishing time per rate')
    parser.add_argument('--rates', default='2000,5000,10000,15000,20000,25000,30000', help='Range msgs/s')
    parser.add_argument('--rule', default='bayes')
    parser.add_argument('--load', type=int, default=0, help='busy processes beside the run')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: from the pid)')
    parser.add_argument('--max-backlog', type=float, default=2.0, help='seconds a reader may lag and still keep up')
    args = parser.parse_args()
    domain = args.domain if args.domain is not None else 30 + os.getpid() % 60
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'], start_new_session=True)
            for _ in range(args.load)]
    home = tempfile.mkdtemp(prefix='bench_mapper_')
    print(f'{args.load} busy process(es) beside the run; logs in {home}')
    try:
        import rclpy
        rclpy.init()
        results = {}
        for target in ('floor', 'mapper'):
            if target == 'floor':
                proc = start([sys.executable, '-c', FLOOR], home)
            else:
                proc = start([str(EXE), '--ros-args', '-p', 'sensor_qos:=reliable', '-p', 'publish_rate:=5.0',
                              '-p', f'fusion_rule:={args.rule}', '-p', 'max_kept_readings:=0'], home)
            try:
                results[target] = run(args, target)
            finally:
                stop(proc)
        floor, mapper = results['floor'], results['mapper']
        print(f'highest rate kept up with (achieved >= 95 % of it, backlog < {args.max_backlog:g} s, nothing lost): '
              f'floor {floor} '
              f'msgs/s, mapper {mapper} msgs/s, mapper / floor = {mapper / floor if floor else float("nan"):.2f}')
        rclpy.shutdown()
    finally:
        for p in busy:
            p.kill()
    return 0


def run(args, target: str) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Range
    from std_msgs.msg import UInt64

    from sonar_fusion_common.ring import make_ring
    from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, publish_lossless, range_message, sensor_qos

    node = rclpy.create_node(f'bench_{target}')
    qos = sensor_qos(True)
    range_pubs = [node.create_publisher(Range, f'sonar/range_{i}', qos) for i in range(8)]
    odom_pub = node.create_publisher(Odometry, 'odom', qos)
    count = [0]
    if target == 'floor':
        node.create_subscription(UInt64, 'floor_count', lambda m: count.__setitem__(0, m.data), 10)
    else:
        def on_diag(msg):
            for s in msg.status:
                if s.hardware_id == 'fusion_mapper':
                    count[0] = int({kv.key: kv.value for kv in s.values}.get('handled', 0))
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    deadline = time.monotonic() + 60
    while not all(p.get_subscription_count() for p in [*range_pubs, odom_pub]):
        rclpy.spin_once(node, timeout_sec=0.1)
        if time.monotonic() > deadline:
            raise SystemExit(f'the {target} did not subscribe')
    ring = make_ring()
    rng = np.random.default_rng(0)
    stamp_ns = 1_000_000_000
    sent = 0
    best = 0
    print(f'{target}:\n{"Range msgs/s":>12} {"achieved":>9} {"sent":>8} {"handled":>8} {"lost":>6} {"backlog s":>10}')
    for rate in (int(r) for r in args.rates.split(',')):
        instants = int(rate / 8 * args.seconds)
        batch = []                                   # serialised once: the publisher is not the limit
        for _ in range(instants):
            stamp_ns += 10_000_000
            stamp = ns_to_stamp(stamp_ns)
            pose = (rng.uniform(2, 18), rng.uniform(2, 13), rng.uniform(-3.14, 3.14))
            batch.append((serialize_message(odometry(np.array(pose), stamp)), [serialize_message(range_message(
                float(rng.uniform(0.5, 5.0)), stamp, ring.frame_ids[k], ring.fov[k], ring.min_range[k],
                ring.max_range[k])) for k in range(8)]))
        period = 8.0 / rate
        t0 = time.perf_counter()
        for i, (odom, ranges) in enumerate(batch):
            wait = t0 + i * period - time.perf_counter()
            if wait > 0.001:
                time.sleep(wait - 0.0005)           # no busy wait: the cores are the readers'
            while time.perf_counter() < t0 + i * period:
                pass
            publish_lossless(odom_pub, odom)
            for pub, raw in zip(range_pubs, ranges, strict=True):
                publish_lossless(pub, raw)
        t_last = time.perf_counter()
        achieved = instants * 8 / (t_last - t0)
        sent += instants * 8
        settle = time.monotonic() + 30
        while count[0] < sent and time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.02)
        backlog = time.perf_counter() - t_last
        lost = sent - count[0]
        print(f'{rate:12d} {achieved:9.0f} {sent:8d} {count[0]:8d} {lost:6d} {backlog:10.2f}', flush=True)
        if lost or achieved < 0.95 * rate or backlog > args.max_backlog:
            break
        best = rate
    node.destroy_node()
    return best


if __name__ == '__main__':
    raise SystemExit(main())
