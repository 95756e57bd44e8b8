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
node = rclpy.create_node('flood_%s' % (topics[0] if topics else 'odom'))
qos = sensor_qos(True)
ring = make_ring()
pubs = {k: node.create_publisher(Range, f'/sonar/range_{k}', qos) for k in topics}
odom = node.create_publisher(Odometry, '/odom', qos) if with_odom else None
while not all(p.get_subscription_count() for p in [*pubs.values(), *([odom] if odom else [])]):
    rclpy.spin_once(node, timeout_sec=0.05)
print('ready', flush=True)
sys.stdin.readline()                     # go
if not topics:                           # the pose source: 50 Hz until told to stop (after every reading)
    import select
    t0 = last = time.perf_counter()
    gap = 0.0
    while not select.select([sys.stdin], [], [], 0.02)[0]:
        x = (time.perf_counter() - t0) / 10.0
        publish_lossless(odom, odometry(np.array([5 + 3 * math.cos(x), 5 + 3 * math.sin(x), x + math.pi / 2]),
                                        ns_to_stamp(time.time_ns())))
        gap, last = max(gap, time.perf_counter() - last), time.perf_counter()
    print(json.dumps({'sent': 0, 'gap': gap}), flush=True)
    sys.exit(0)
period = 8.0 / rate                      # one reading per topic each period (rate over all 8 topics)
t0 = time.perf_counter()
sent = 0
k = 0
while True:
    now = time.perf_counter() - t0
    if now >= seconds:
        break
    target = 0.2 + k * period            # readings from 0.2 s on, stamped after the first pose (t = 0)
    if now < target:
        time.sleep(min(target - now, 0.002))
        continue
    stamp = ns_to_stamp(time.time_ns() - 50_000_000)     # 50 ms old: its pose (50 Hz) has come by then
    for i, pub in pubs.items():
        publish_lossless(pub, range_message(1.0 + (k % 40) / 10.0, stamp, ring.frame_ids[i], ring.fov[i],
                                            ring.min_range[i], ring.max_range[i]))
        sent += 1
    k += 1
for p in pubs.values():
    p.wait_for_all_acked()
print(json.dumps({'sent': sent}), flush=True)
'''


def busy(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def wait_caught_up(sent: int, timeout: float) -> float | None:
    """Seconds until the mapper's /diagnostics say every reading sent was received and none is
    pending (None if not within ``timeout``)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    rclpy.init()
    node = rclpy.create_node('soak_watch')
    latest: dict[str, str] = {}
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: latest.update(
        {kv.key: kv.value for s in m.status if s.hardware_id == 'fusion_mapper' for kv in s.values}), 10)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < timeout:
            rclpy.spin_once(node, timeout_sec=0.5)
            if latest.get('received') == str(sent) and latest.get('pending') == '0':
                return time.monotonic() - t0
        return None
    finally:
        node.destroy_node()
        rclpy.shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=120.0)
    parser.add_argument('--rate', type=float, default=20000.0, help='readings/s asked of all publishers together')
    parser.add_argument('--publishers', type=int, choices=(1, 8), default=8)
    parser.add_argument('--busy', type=int, default=0, help='busy processes on the cores meanwhile')
    parser.add_argument('--pose-timeout', type=float, default=None, help="the mapper's pose_timeout (default: its own)")
    parser.add_argument('--catch-up', type=float, default=600.0, help='seconds the mapper may take to work off its '
                        'backlog after the publishers end')
    args = parser.parse_args()
    os.environ.update(ROS_DOMAIN_ID=str(150 + os.getpid() % 80), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    home = tempfile.mkdtemp(prefix='soak_flood_')
    log = open(Path(home) / 'mapper.log', 'w')
    mapper = subprocess.Popen([str(EXE), '--ros-args', '-p', 'sensor_qos:=reliable', '-p', 'publish_rate:=1.0',
                               '-p', 'max_kept_readings:=100000', '-p', 'odom_topic:=/odom', '-p',
                               "range_topics:=[" + ','.join(f"'/sonar/range_{i}'" for i in range(8)) + ']',
                               *(['-p', f'pose_timeout:={args.pose_timeout}'] if args.pose_timeout else [])],
                              env=dict(os.environ, ROS_HOME=home), stdout=log, stderr=subprocess.STDOUT,
                              start_new_session=True)
    groups = [list(range(8))] if args.publishers == 1 else [[i] for i in range(8)]
    # the readings' publishers, then the pose source (a process of its own: odometry as a driver sends it,
    # on until the last reading is sent)
    pubs = [subprocess.Popen([sys.executable, '-c', PUBLISHER, json.dumps([g, not g, args.rate, args.seconds])],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for g in [*groups, []]]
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
        sent = sum(json.loads(p.stdout.readline())['sent'] for p in pubs[:-1] if p.stdout is not None)
        assert pubs[-1].stdin is not None and pubs[-1].stdout is not None
        pubs[-1].stdin.write('stop\n')
        pubs[-1].stdin.flush()
        pose_gap = json.loads(pubs[-1].stdout.readline())['gap']
        wall = time.monotonic() - t0
        for h in hogs:
            h.kill()
        # every publisher has its readings acknowledged: they are in the mapper's queues, which it works off
        caught_up = wait_caught_up(sent, args.catch_up)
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
          f'handled {c["handled"]}, pending {c["pending"]}, not received {lost}, dropped {not_fused or "none"}, '
          f'backlog worked off in {f"more than {args.catch_up:.0f}" if caught_up is None else f"{caught_up:.1f}"} s, '
          f'longest gap between two poses sent {pose_gap:.2f} s')
    return 0 if lost == 0 and c['handled'] == c['received'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
