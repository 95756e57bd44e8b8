"""Benchmark: laser scans into the live mapper and through bag_to_map.

Live: starts the installed ``fusion_mapper_node`` (reliable input, ``scan_topics: [scan]``) on a
private domain and publishes 1,081-beam LaserScans (a Hokuyo UTM-30LX: 270 degrees at 0.25
degrees) with odometry at ``--hz`` for ``--seconds``, stamped at that cadence, the beams random
ranges up to ``--max-range`` (30 m), ``--no-returns`` of them (20 %) +inf. Reports scans and
beams sent, beams handled by the mapper, lost, and how long
after the last scan the mapper had handled everything.

Offline: records a laser bag (``record_bag --laser --points N``: the sonar ring plus a 751-beam
scanner at each of N sensing points) and times ``bag_to_map --scan-topics /scan`` as a process,
start-up included, in beams (laser beams + sonar readings) per second.

    source scripts/ros_env.sh && python bench/bench_laser.py [--load 1] [--points 4500]
"""
from __future__ import annotations

import argparse
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / 'ros2_ws' / 'install' / 'fusion_mapper' / 'lib' / 'fusion_mapper' / 'fusion_mapper_node'
BEAMS = 1081


def live(args, home: str) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import LaserScan

    from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, publish_lossless, sensor_qos

    proc = subprocess.Popen([str(EXE), '--ros-args', '-p', 'sensor_qos:=reliable', '-p', 'range_topics:=[""]',
                             '-p', 'scan_topics:=[scan]', '-p', 'max_kept_readings:=0', '-p', 'publish_rate:=2.0'],
                            env=dict(os.environ, ROS_HOME=home), stdout=open(Path(home) / 'mapper.txt', 'w'),
                            stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node('bench_laser')
    try:
        qos = sensor_qos(True)
        scan_pub = node.create_publisher(LaserScan, 'scan', qos)
        odom_pub = node.create_publisher(Odometry, 'odom', qos)
        handled = [0]

        def on_diag(msg) -> None:
            for s in msg.status:
                if s.hardware_id == 'fusion_mapper':
                    handled[0] = int({kv.key: kv.value for kv in s.values}.get('handled', 0))
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
        deadline = time.monotonic() + 60
        while not (scan_pub.get_subscription_count() and odom_pub.get_subscription_count()):
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline:
                raise SystemExit('the mapper did not subscribe')
        rng = np.random.default_rng(0)
        n = int(args.hz * args.seconds)
        period_ns = int(1e9 / args.hz)
        msgs = []
        for i in range(n):
            stamp = ns_to_stamp(1_000_000_000 + i * period_ns)
            scan = LaserScan()
            scan.header.frame_id = 'laser_link'
            scan.header.stamp = stamp
            scan.angle_min, scan.angle_increment = -math.radians(135), math.radians(0.25)
            scan.angle_max = scan.angle_min + (BEAMS - 1) * scan.angle_increment
            scan.range_min, scan.range_max = 0.02, 30.0
            ranges = rng.uniform(0.5, args.max_range, BEAMS).astype(np.float32)
            ranges[rng.random(BEAMS) < args.no_returns] = np.inf
            scan.ranges = ranges.tolist()
            pose = np.array([10.0 + 2 * math.cos(i / 50), 7.0 + 2 * math.sin(i / 50), i / 50])
            msgs.append((serialize_message(odometry(pose, stamp)), serialize_message(scan)))
        t0 = time.perf_counter()
        for i, (odom, scan) in enumerate(msgs):
            wait = t0 + i / args.hz - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            publish_lossless(odom_pub, odom)
            publish_lossless(scan_pub, scan)
        t_last = time.perf_counter()
        sent = n * BEAMS
        settle = time.monotonic() + 60
        while handled[0] < sent and time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
        backlog = time.perf_counter() - t_last
        achieved = n / (t_last - t0)
        print(f'live: {n} scans of {BEAMS} beams at {achieved:.1f} Hz ({achieved * BEAMS:,.0f} beams/s) for '
              f'{t_last - t0:.1f} s: {handled[0]:,} of {sent:,} beams handled, {sent - handled[0]} lost, all handled '
              f'{backlog:.2f} s after the last scan (counters come once a second)')
    finally:
        node.destroy_node()
        rclpy.shutdown()
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=20)


def offline(args, home: str) -> None:
    bag = Path(home) / 'laser_bag'
    subprocess.run([sys.executable, '-m', 'sonar_sim.bag_record', '--laser', '--points', str(args.points),
                    '--out', str(bag)], check=True, capture_output=True)
    for run in range(args.repeats):
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', '--bag', str(bag), '--scan-topics',
                              '/scan', '--out', str(Path(home) / 'map')], check=True, capture_output=True,
                             text=True).stdout
        dt = time.perf_counter() - t0
        received = int(re.search(r'fused of (\d+)', out).group(1))
        print(f'bag_to_map run {run + 1}: {received:,} readings ({args.points} scans of 751 beams + '
              f'{args.points * 8} sonar readings) in {dt:.2f} s including start-up: {received / dt:,.0f} readings/s')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--hz', type=float, default=40.0, help='scans per second (live)')
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--points', type=int, default=4500, help='sensing points of the laser bag (offline)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--load', type=int, default=0, help='busy processes beside the run')
    parser.add_argument('--domain', type=int, default=None)
    parser.add_argument('--max-range', type=float, default=30.0, help='live: returns uniform in 0.5 m .. this')
    parser.add_argument('--no-returns', type=float, default=0.2, help='live: fraction of beams with no return (inf)')
    parser.add_argument('--live-only', action='store_true', help='skip the offline bag_to_map runs')
    args = parser.parse_args()
    domain = args.domain if args.domain is not None else 150 + os.getpid() % 80
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'], start_new_session=True)
            for _ in range(args.load)]
    home = tempfile.mkdtemp(prefix='bench_laser_')
    print(f'{args.load} busy process(es) beside the run; logs in {home}')
    try:
        live(args, home)
        if not args.live_only:
            offline(args, home)
    finally:
        for p in busy:
            p.kill()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
