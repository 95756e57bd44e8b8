#!/usr/bin/env python3
"""Benchmark a fleet into one merger: N simulated robots x 8 sonars at R Hz, each with its own
mapper publishing its evidence, one evidence_merger; all separate processes over DDS here.

Run: ``python bench/bench_fleet.py`` after ``source scripts/ros_env.sh`` (``--robots 10 --rate 10
--seconds 60``; ``--laser``: the simulator's 751-beam laser too, ``--laser-beams 1081`` a
UTM-30LX's). The robots wander the hospital
from ten start points. Measured while the readings flow (from the first reading every mapper
handled until every simulator is done and every mapper has handled it all): the merger's CPU (user + system
time of its process over wall time), the lag of its evidence (now - the message's stamp, the
largest per robot), messages and bytes each robot sent and the merger got, full states asked for;
then whether the merger's evidence equals merge_evidence of the mappers' final checkpoints
(lossless and exact) and how long after the last reading it did.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (s)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Settled:
    """True once every simulator has published its ~/done and every mapper has handled every
    reading it received, and nothing more came for 1.5 s (a report and a half)."""

    def __init__(self, node, robots: list[str], watch, points: int):
        from std_msgs.msg import UInt64

        from sonar_fusion_common.ros_messages import MAP_QOS
        self.watch, self.points, self.robots = watch, points, robots
        self.done: set[str] = set()
        self.since = 0.0
        self.last: dict = {}
        for r in robots:
            node.create_subscription(UInt64, f'{r}/sonar_sim_node/done', lambda m, r=r: self.done.add(r), MAP_QOS)

    def __call__(self) -> bool:
        now = {r: (m.get('received', ''), m.get('handled', '')) for r, m in self.watch.mappers.items()}
        ready = len(self.done) == len(self.robots) and all(
            r in now and now[r][0] == now[r][1] and int(now[r][1] or 0) >= self.points * 8 for r in self.robots)
        if not ready or now != self.last:
            self.last, self.since = now, time.monotonic()
            return False
        return time.monotonic() - self.since > 1.5


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robots', type=int, default=10)
    parser.add_argument('--rate', type=float, default=10.0, help='sensing instants per second per robot')
    parser.add_argument('--seconds', type=float, default=60.0, help='how long each robot senses')
    parser.add_argument('--rule', default='bayes')
    parser.add_argument('--tile', type=int, default=16)
    parser.add_argument('--evidence-rate', type=float, default=2.0)
    parser.add_argument('--laser', action='store_true',
                        help="each robot has the simulator's laser too (751 beams), its mapper fuses it")
    parser.add_argument('--laser-beams', type=int, choices=(751, 1081), default=751,
                        help='with --laser: 751 (a URG, 5.6 m) or 1081 beams (a UTM-30LX, 30 m)')
    args = parser.parse_args()
    import rclpy
    from std_srvs.srv import Trigger

    from sonar_fusion_common.world import load_world
    from sonar_fusion_experiments.demo import Suite, _install_dir
    from sonar_fusion_experiments.fleet_demo import Watch, offline_equal, spin_until, start_fleet
    args.world, args.points, args.timeout = 'hospital', int(args.rate * args.seconds), args.seconds * 5 + 300
    world = load_world('hospital')
    starts = [[float(x), float(y), 0.0] for x, y in world.pairs[::3][:args.robots, 0]]
    if len(starts) < args.robots:
        raise SystemExit(f'bench_fleet: the hospital has {len(starts)} start points')
    domain = 20 + os.getpid() % 80
    logdir = Path(tempfile.mkdtemp(prefix='bench_fleet_'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', ROS_HOME=str(logdir))
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    sensors = f'8 sonars and a {args.laser_beams}-beam laser' if args.laser else '8 sonars'
    print(f'bench_fleet: {args.robots} robots x {sensors} at {args.rate:g} Hz for {args.seconds:g} s, '
          f'rule {args.rule}, domain {domain}, logs in {logdir}', flush=True)
    suite = Suite(env, logdir)
    try:
        robots = start_fleet(suite, _install_dir(), args, logdir, starts, planner=False)
        merger = suite.procs[suite.names.index('evidence_merger')].pid
        rclpy.init()
        node = rclpy.create_node('bench_fleet')
        watch = Watch(node, robots)
        spin_until(node, suite, lambda: len(watch.mappers) == len(robots) and all(
            int(m.get('handled', 0)) > 0 for m in watch.mappers.values()), 600, 'every mapper to fuse')
        t0, c0 = time.monotonic(), cpu_seconds(merger)
        spin_until(node, suite, Settled(node, robots, watch, args.points), args.timeout,
                   'every simulator to end and every mapper to handle what it received')
        t1, c1 = time.monotonic(), cpu_seconds(merger)
        save = node.create_client(Trigger, '/evidence_merger/save_map')
        equal, t2 = False, t1
        while not equal and time.monotonic() - t1 < 120:
            future = save.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, future, timeout_sec=60)
            res = future.result()
            equal = res is not None and res.success and offline_equal(logdir, robots, res.message.split()[1])
            t2 = time.monotonic()
        for _ in range(15):                 # the diagnostics of the end
            rclpy.spin_once(node, timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown()
    finally:
        suite.stop()
    report(args, robots, watch, t1 - t0, c1 - c0, equal, t2 - t1)
    return 0 if equal else 1


def report(args, robots, watch, seconds: float, cpu: float, equal: bool, settle: float) -> None:
    print(f'\nreadings flowed {seconds:.1f} s; merger CPU {cpu:.1f} s = {100 * cpu / seconds:.0f} % of a core; '
          f'merges {watch.merger.get("map", {}).get("merges", "?")} taking '
          f'{watch.merger.get("map", {}).get("merge_seconds", "?")} s')
    print(f'{"robot":<9} {"sent msgs":>9} {"got msgs":>9} {"sent kB/s":>10} {"max lag s":>10} {"full states":>12} '
          f'{"sender CPU s":>13}')
    for r in robots:
        m, g = watch.mappers.get(r, {}), watch.merger.get(r, {})
        print(f'{r:<9} {m.get("evidence/messages", "?"):>9} {g.get("messages", "?"):>9} '
              f'{int(m.get("evidence/bytes_sent", 0)) / seconds / 1000:>10.1f} {g.get("max_lag_s", "?"):>10} '
              f'{g.get("gaps_asked", "?"):>12} {m.get("evidence/seconds", "?"):>13}')
    print(f'merged evidence equal to merge_evidence of the checkpoints (bitwise): {"yes" if equal else "NO"}, '
          f'{settle:.1f} s after the last reading')


if __name__ == '__main__':
    raise SystemExit(main())
