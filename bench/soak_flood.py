"""Flood soak: reliable Range floods from one or eight publisher processes into fusion_mapper_node.

Eight Range topics and odometry at 50 Hz, stamped with the wall clock when published, as fast as
``--rate`` readings/s allows (reliable KEEP_ALL: a mapper that falls behind slows the publishers,
which then publish less than asked; the table says what was sent). At the end every reading sent
must be handled, and every one not fused must be in a counter that says why.

    source scripts/ros_env.sh && python bench/soak_flood.py --seconds 120 --rate 20000 --publishers 8
    (add --busy 2 for two busy processes on the cores)
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / 'ros2_ws' / 'install' / 'fusion_mapper' / 'lib' / 'fusion_mapper' / 'fusion_mapper_node'

PUBLISHER = r'''
import json, math, sys, time
import rclpy
from sensor_msgs.msg import Range
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sonar_fusion_common.ring import make_ring
from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, publish_lossless, range_message, sensor_qos
import numpy as np
topics, with_odom, rate, seconds = json.loads(sys.argv[1])
rclpy.init()
node = rclpy.create_node('flood_%d' % topics[0])
qos = sensor_qos(True)
ring = make_ring()
pubs = {k: node.create_publisher(Range, f'/sonar/range_{k}', qos) for k in topics}
odom = node.create_publisher(Odometry, '/odom', qos) if with_odom else None
while not all(p.get_subscription_count() for p in [*pubs.values(), *([odom] if odom else [])]):
    rclpy.spin_once(node, timeout_sec=0.05)
print('ready', flush=True)
sys.stdin.readline()                     # go
period = 8.0 / rate                      # one reading per topic each period (rate over all 8 topics)
t0 = time.perf_counter()
sent = 0
next_odom = 0.0
k = 0
while True:
    now = time.perf_counter() - t0
    if now >= seconds:
        break
    if odom is not None and now >= next_odom:
        t = time.time_ns()
        x = now / 10.0
        publish_lossless(odom, odometry(np.array([5 + 3 * math.cos(x), 5 + 3 * math.sin(x), x + math.pi / 2]),
                                        ns_to_stamp(t)))
        next_odom += 0.02
    target = k * period
    if now < target:
        time.sleep(min(target - now, 0.002))
        continue
    stamp = ns_to_stamp(time.time_ns() - 50_000_000)     # 50 ms old: its pose (50 Hz) has come by then
    for i, pub in pubs.items():
        publish_lossless(pub, range_message(1.0 + (k % 40) / 10.0, stamp, ring.frame_ids[i], ring.fov[i],
                                            ring.min_range[i], ring.max_range[i]))
        sent += 1
    k += 1
if odom is not None:                     # a last pose after every reading
    end = time.time_ns() + 100_000_000
    while time.time_ns() < end:
        publish_lossless(odom, odometry(np.array([5.0, 5.0, 0.0]), ns_to_stamp(time.time_ns())))
        time.sleep(0.02)
for p in pubs.values():
    p.wait_for_all_acked()
print(json.dumps({'sent': sent}), flush=True)
'''


def busy(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=120.0)
    parser.add_argument('--rate', type=float, default=20000.0, help='readings/s asked of all publishers together')
    parser.add_argument('--publishers', type=int, choices=(1, 8), default=8)
    parser.add_argument('--busy', type=int, default=0, help='busy processes on the cores meanwhile')
    args = parser.parse_args()
    os.environ.update(ROS_DOMAIN_ID=str(30 + os.getpid() % 60), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    home = tempfile.mkdtemp(prefix='soak_flood_')
    log = open(Path(home) / 'mapper.log', 'w')
    mapper = subprocess.Popen([str(EXE), '--ros-args', '-p', 'sensor_qos:=reliable', '-p', 'publish_rate:=1.0',
                               '-p', 'max_kept_readings:=100000', '-p', 'odom_topic:=/odom', '-p',
                               "range_topics:=[" + ','.join(f"'/sonar/range_{i}'" for i in range(8)) + ']'],
                              env=dict(os.environ, ROS_HOME=home), stdout=log, stderr=subprocess.STDOUT,
                              start_new_session=True)
    groups = [list(range(8))] if args.publishers == 1 else [[i] for i in range(8)]
    pubs = [subprocess.Popen([sys.executable, '-c', PUBLISHER, json.dumps([g, n == 0, args.rate, args.seconds])],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for n, g in enumerate(groups)]
    hogs: list[subprocess.Popen] = []
    try:
        for p in pubs:
            assert p.stdout is not None and p.stdout.readline().strip() == 'ready'
        hogs = busy(args.busy)
        t0 = time.monotonic()
        for p in pubs:
            assert p.stdin is not None
            p.stdin.write('go\n')
            p.stdin.flush()
        sent = sum(json.loads(p.stdout.readline())['sent'] for p in pubs if p.stdout is not None)
        wall = time.monotonic() - t0
        for h in hogs:
            h.kill()
        time.sleep(3)                     # the mapper's last reports (it has caught up: every publisher acked)
    finally:
        for h in hogs:
            h.kill()
        for p in pubs:
            p.kill()
        os.killpg(mapper.pid, signal.SIGINT)
        mapper.wait(timeout=30)
    log.close()
    text = (Path(home) / 'mapper.log').read_text()
    summary = text.split('counters: ')[-1].splitlines()[0]
    c = {k: int(v) for k, v in (kv.split('=') for kv in summary.split(', '))}
    lost = sent - c['received']
    not_fused = {k: v for k, v in c.items() if k.startswith('dropped_') and v}
    print(f'publishers {args.publishers}, asked {args.rate:.0f}/s for {args.seconds:.0f} s, busy {args.busy}: '
          f'sent {sent} in {wall:.0f} s ({sent / wall:.0f}/s), received {c["received"]}, fused {c["fused"]}, '
          f'handled {c["handled"]}, pending {c["pending"]}, not received {lost}, dropped {not_fused or "none"}')
    return 0 if lost == 0 and c['handled'] == c['received'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
