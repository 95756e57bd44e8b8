"""Benchmark: push Range messages at increasing rates into a running fusion_mapper_node.

Starts the installed mapper (reliable input QoS) on a private domain, publishes odometry + 8
Range messages per sensing instant for a few seconds at each rate, waits for the mapper's
/diagnostics counters and reports, per rate, how many readings were fused and lost and the
latency from the last message to the next map. Prints the highest rate with zero drops.

    source scripts/ros_env.sh && python bench/bench_mapper_rate.py [--seconds 3]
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0, help='publishing time per rate')
    parser.add_argument('--rates', default='500,1000,2000,3000,4000,6000,8000', help='Range msgs/s')
    parser.add_argument('--rule', default='bayes')
    parser.add_argument('--verbose', action='store_true')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: from the pid)')
    args = parser.parse_args()
    domain = args.domain if args.domain is not None else 30 + os.getpid() % 60
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    home = tempfile.mkdtemp(prefix='bench_mapper_')
    log = open(Path(home) / 'mapper.log', 'w')
    proc = subprocess.Popen([str(EXE), '--ros-args', '-p', 'sensor_qos:=reliable', '-p', 'publish_rate:=20.0',
                             '-p', f'fusion_rule:={args.rule}'],
                            env=dict(os.environ, ROS_HOME=home), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        return run(args)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=20)


def run(args) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import OccupancyGrid, Odometry
    from sensor_msgs.msg import Range

    from sonar_sim.ring import make_ring
    from sonar_sim.ros_messages import MAP_QOS, ns_to_stamp, odometry, range_message, sensor_qos

    rclpy.init()
    node = rclpy.create_node('bench_mapper_rate')
    qos = sensor_qos(True)
    range_pubs = [node.create_publisher(Range, f'sonar/range_{i}', qos) for i in range(8)]
    odom_pub = node.create_publisher(Odometry, 'odom', qos)
    counters: dict = {}
    maps: list[float] = []
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: counters.update(
        {kv.key: kv.value for s in m.status if s.hardware_id == 'fusion_mapper' for kv in s.values}), 10)
    node.create_subscription(OccupancyGrid, 'map', lambda m: maps.append(time.perf_counter()), MAP_QOS)
    deadline = time.monotonic() + 60
    while not all(p.get_subscription_count() for p in [*range_pubs, odom_pub]):
        rclpy.spin_once(node, timeout_sec=0.1)
        if time.monotonic() > deadline:
            print('the mapper did not subscribe', file=sys.stderr)
            return 1
    ring = make_ring()
    rng = np.random.default_rng(0)
    sent = 0
    stamp_ns = 1_000_000_000
    best = 0
    print(f'{"Range msgs/s":>12} {"achieved":>9} {"sent":>7} {"fused":>7} {"lost":>6} {"latency ms":>11}')
    for rate in (int(r) for r in args.rates.split(',')):
        instants = int(rate / 8 * args.seconds)
        period = 8.0 / rate
        t0 = time.perf_counter()
        for i in range(instants):
            target = t0 + i * period
            while time.perf_counter() < target:
                rclpy.spin_once(node, timeout_sec=0)
            stamp_ns += 10_000_000
            stamp = ns_to_stamp(stamp_ns)
            pose = (rng.uniform(2, 18), rng.uniform(2, 13), rng.uniform(-3.14, 3.14))
            odom_pub.publish(odometry(np.array(pose), stamp))
            for k, pub in enumerate(range_pubs):
                pub.publish(range_message(float(rng.uniform(0.5, 5.0)), stamp, ring.frame_ids[k], ring.fov[k],
                                          ring.min_range[k], ring.max_range[k]))
        t_last = time.perf_counter()
        achieved = instants * 8 / (t_last - t0)
        sent += instants * 8
        n_maps = len(maps)
        settle = time.monotonic() + 15
        while int(counters.get('handled', 0)) < sent and time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
            if args.verbose:
                c = counters
                print(f'    {time.monotonic() - settle + 15:5.1f} s after: received {c.get("received")} '
                      f'handled {c.get("handled")} poses {c.get("poses")}', end='\r')
        while len(maps) == n_maps and time.monotonic() < settle + 2:
            rclpy.spin_once(node, timeout_sec=0.01)
        fused = int(counters.get('handled', 0))
        latency = (maps[-1] - t_last) * 1e3 if len(maps) > n_maps else float('nan')
        lost = sent - fused
        print(f'{rate:12d} {achieved:9.0f} {sent:7d} {fused:7d} {lost:6d} {latency:11.0f}', flush=True)
        if lost:
            break
        best = rate
    print(f'highest sustained rate with zero drops: {best} Range msgs/s')
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
