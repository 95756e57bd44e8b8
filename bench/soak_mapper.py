"""Soak: 8 sonars and odometry at 50 Hz into a running fusion_mapper_node for a long time.

Starts the installed mapper (reliable input, ``max_kept_readings`` bounded) on a private domain,
publishes like a robot driving around a 20 x 15 m room, and every ``--every`` seconds prints the
mapper's resident memory (from /proc) and its counters; at the end, readings sent vs fused
(lost = sent - fused once the mapper has caught up).

    source scripts/ros_env.sh && python bench/soak_mapper.py --minutes 30
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / 'ros2_ws' / 'install' / 'fusion_mapper' / 'lib' / 'fusion_mapper' / 'fusion_mapper_node'


def rss_mb(pid: int) -> float:
    """Resident memory of the process (or of its re-exec'd child) in MB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    return float('nan')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=30.0)
    parser.add_argument('--rate', type=float, default=50.0, help='scans (8 Range + 1 Odometry) per second')
    parser.add_argument('--every', type=float, default=60.0, help='seconds between reports')
    parser.add_argument('--max-kept', type=int, default=100_000, help="the mapper's max_kept_readings")
    args = parser.parse_args()
    domain = 30 + os.getpid() % 60
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    home = tempfile.mkdtemp(prefix='soak_mapper_')
    log = open(Path(home) / 'mapper.log', 'w')
    proc = subprocess.Popen([str(EXE), '--ros-args', '-p', 'sensor_qos:=reliable', '-p', 'publish_rate:=2.0',
                             '-p', f'max_kept_readings:={args.max_kept}'],
                            env=dict(os.environ, ROS_HOME=home), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        return run(args, proc.pid)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=30)


def run(args, pid: int) -> int:
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Range

    from sonar_fusion_common.ring import make_ring
    from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, publish_lossless, range_message, sensor_qos

    rclpy.init()
    node = rclpy.create_node('soak_mapper')
    qos = sensor_qos(True)
    pubs = [node.create_publisher(Range, f'sonar/range_{i}', qos) for i in range(8)]
    odom = node.create_publisher(Odometry, 'odom', qos)
    counters: dict = {}
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: counters.update(
        {kv.key: kv.value for s in m.status if s.hardware_id == 'fusion_mapper' for kv in s.values}), 10)
    while not all(p.get_subscription_count() for p in [*pubs, odom]):
        rclpy.spin_once(node, timeout_sec=0.1)
    ring = make_ring()
    rng = np.random.default_rng(0)
    period = 1.0 / args.rate
    t0 = time.perf_counter()
    stamp0 = time.time_ns()
    sent = 0
    next_report = 0.0
    print(f'{"min":>5} {"mapper RSS MB":>13} {"sent":>9} {"fused":>9} {"behind":>7} {"kept":>7} {"dropped":>7}',
          flush=True)
    i = 0
    while True:
        now = time.perf_counter() - t0
        if now >= next_report:
            dropped = sum(int(v) for k, v in counters.items() if k.startswith('dropped_'))
            print(f'{now / 60:5.1f} {rss_mb(pid):13.1f} {sent:9d} {int(counters.get("fused", 0)):9d} '
                  f'{sent - int(counters.get("fused", 0)):7d} {counters.get("kept_readings", "-"):>7} {dropped:7d}',
                  flush=True)
            next_report += args.every
        if now >= args.minutes * 60:
            break
        target = i * period
        while time.perf_counter() - t0 < target:
            rclpy.spin_once(node, timeout_sec=max(0.0, min(0.005, target - (time.perf_counter() - t0))))
        t = i * period
        pose = np.array([10 + 7 * math.cos(t / 20), 7.5 + 5 * math.sin(t / 20), t / 20 + math.pi / 2])
        stamp = ns_to_stamp(stamp0 + round(t * 1e9))
        publish_lossless(odom, odometry(pose, stamp))
        for k, pub in enumerate(pubs):
            publish_lossless(pub, range_message(float(rng.uniform(0.3, 6.0)), stamp, ring.frame_ids[k],
                                                ring.fov[k], ring.min_range[k], ring.max_range[k]))
        sent += 8
        i += 1
    settle = time.monotonic() + 30
    while int(counters.get('handled', 0)) < sent and time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.1)
    fused = int(counters.get('handled', 0))
    print(f'end: sent {sent}, fused {fused}, lost {sent - fused}, mapper RSS {rss_mb(pid):.1f} MB', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
