"""``sonar_fusion_demo``: the live Table 1 -- the whole suite as separate processes over DDS.

Starts the simulator, four mappers (one per rule, namespaces /fuzzy_max, /fuzzy_dombi, /bayes,
/dempster_shafer) and a planner per mapper, confined to this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) on a domain of its own; waits until every mapper has
fused all the simulator's readings (counted, none may be lost), calls each planner's
``evaluate``, prints the live Table 1 beside the offline one for the same seed, and stops every
process it started.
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

from fusion_mapper.rules import RULES

from .echo_models import AXIS_FOV_SCALE


def _install_dir() -> Path:
    """The colcon install space this package runs from (or ros2_ws/install of the checkout)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / 'install' / 'setup.bash').exists():
            return parent / 'install'
        if (parent / 'ros2_ws' / 'install' / 'setup.bash').exists():
            return parent / 'ros2_ws' / 'install'
    raise SystemExit('sonar_fusion_demo: no colcon install space found (run scripts/setup_env.sh)')


def _exe(install: Path, package: str, name: str) -> str:
    path = install / package / 'lib' / package / name
    if not path.exists():
        raise SystemExit(f'sonar_fusion_demo: {path} is missing: build the workspace first')
    return str(path)


def _params(d: dict) -> list[str]:
    out = []
    for k, v in d.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, list):
            v = '[' + ','.join(f"'{x}'" for x in v) + ']'
        out += ['-p', f'{k}:={v}']
    return out


class Suite:
    """The processes of one demo run."""

    def __init__(self, env: dict, logdir: Path):
        self.env = env
        self.logdir = logdir
        self.procs: list[subprocess.Popen] = []
        self.names: list[str] = []

    def start(self, name: str, cmd: list[str]) -> None:
        log = (self.logdir / f'{name}.log').open('w')
        self.names.append(name)
        self.procs.append(subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True, cwd=self.logdir))

    def check(self) -> None:
        """Stop the demo if a process failed (its log says why)."""
        for p, name in zip(self.procs, self.names, strict=True):
            if p.poll() not in (None, 0):
                tail = (self.logdir / f'{name}.log').read_text()[-800:]
                raise SystemExit(f'sonar_fusion_demo: {name} exited with status {p.returncode}:\n{tail}')

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 15
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0].strip('`'))
    parser.add_argument('--world', default='lab')
    parser.add_argument('--points', type=int, default=4500)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--rate', type=float, default=80.0, help='sensing instants per second')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: from the pid)')
    parser.add_argument('--timeout', type=float, default=600.0, help='give up after this many seconds')
    parser.add_argument('--bag', type=Path, default=None,
                        help='replay this bag (bag_player, /clock) instead of running the simulator')
    parser.add_argument('--no-offline', action='store_true', help='skip the offline comparison')
    parser.add_argument('--view', action='store_true',
                        help='serve the four maps, the true map, the newest cones, the robot, the counters and the '
                        'planned paths to Foxglove on ws://127.0.0.1:PORT; at the end, wait while a client is '
                        'connected, until Ctrl-C')
    parser.add_argument('--view-port', type=int, default=8765, help='the view\'s port (default 8765; 0: a free one)')
    args = parser.parse_args(argv)
    install = _install_dir()
    domain = args.domain if args.domain is not None else 20 + os.getpid() % 80
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    logdir = Path(tempfile.mkdtemp(prefix='sonar_fusion_demo_'))
    env['ROS_HOME'] = str(logdir)
    suite = Suite(env, logdir)
    expected = args.points * 8
    print(f'sonar_fusion_demo: domain {domain}, logs in {logdir}', flush=True)
    views: list = []         # the live view, once the client node has made it
    try:
        if args.bag is None:
            suite.start('sonar_sim_node', [_exe(install, 'sonar_sim', 'sonar_sim_node'), '--ros-args', *_params(
                {'world': args.world, 'num_points': args.points, 'seed': args.seed, 'rate': args.rate,
                 'echo_model': 'axis', 'wait_for_subscribers': len(RULES), 'reliable': True})])
        topics = [f'/sonar/range_{i}' for i in range(8)]
        for rule in RULES:
            suite.start(f'mapper_{rule}', [_exe(install, 'fusion_mapper', 'fusion_mapper_node'), '--ros-args',
                                           '-r', f'__ns:=/{rule}', *_params(
                {'fusion_rule': rule, 'range_topics': topics, 'odom_topic': '/odom', 'sensor_qos': 'reliable',
                 'clear_on_max_reading': False, 'fov_scale': AXIS_FOV_SCALE, 'clear_footprint': False,
                 'publish_rate': 2.0})])
            suite.start(f'planner_{rule}', [_exe(install, 'astar_planner', 'astar_planner_node'), '--ros-args',
                                            '-r', f'__ns:=/{rule}', '-r', 'ground_truth_map:=/ground_truth_map',
                                            *_params({'world': args.world, 'unknown_fitness_value':
                                                      1.0 if rule.startswith('fuzzy') else 0.5})])
        if args.bag is not None:
            from fusion_mapper.bag_to_map import bag_readings
            expected = len(bag_readings(args.bag))
            _wait_for_mappers(install, suite, args)
            player = _exe(install, 'sonar_sim', 'bag_player')
            suite.start('bag_player', [player, '--bag', str(args.bag.resolve()), '--rate', str(args.rate / 100.0)])
        live = _run_client(args, expected, suite, views)
    except KeyboardInterrupt:
        print('\nsonar_fusion_demo: interrupted; stopping every process it started', file=sys.stderr)
        for view in views:
            view.close()
        return 130
    finally:
        suite.stop()
    for view in views:
        view.plans(live)             # the paths each planner found on its rule's final map
    _print_table(args, live)
    for view in views:
        try:
            view.linger()
        except KeyboardInterrupt:
            pass
        finally:
            view.close()
    return 0 if all(v['handled'] == expected and v['dropped'] == 0 for v in live.values()) else 1


def _wait_for_mappers(install: Path, suite: Suite, args) -> None:
    """The player does not wait for subscribers: start it once every mapper has subscribed."""
    import rclpy
    rclpy.init()
    node = rclpy.create_node('sonar_fusion_demo_wait')
    try:
        deadline = time.monotonic() + 60
        while node.count_subscribers('/sonar/range_7') < len(RULES) or node.count_subscribers('/odom') < len(RULES):
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline:
                raise SystemExit('sonar_fusion_demo: the mappers did not subscribe')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _run_client(args, expected: int, suite: Suite, views: list) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    rclpy.init()
    node = rclpy.create_node('sonar_fusion_demo')
    if args.view:
        from .demo_view import DemoView
        views.append(DemoView(node, RULES, args.view_port))
        print(f'view: {views[0].url} (Foxglove: Open connection; the maps are /<rule>/map)', flush=True)
    fused: dict[str, int] = {}
    used: dict[str, int] = {}
    dropped: dict[str, int] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.hardware_id != 'fusion_mapper':
                continue
            rule = s.name.split('/')[1]
            kv = {k.key: k.value for k in s.values}
            fused[rule] = int(kv['handled'])        # fused, or not for a reason in the data
            used[rule] = int(kv['fused'])
            dropped[rule] = sum(int(v) for k, v in kv.items() if k.startswith('dropped_'))
            for view in views:
                view.count(rule, {k: int(v) for k, v in kv.items() if '/' not in k and v.lstrip('-').isdigit()})

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    t0 = time.monotonic()
    last = -1.0
    try:
        while not (len(fused) == len(RULES) and all(v >= expected for v in fused.values())):
            rclpy.spin_once(node, timeout_sec=0.2)
            suite.check()
            for view in views:
                view.replan()         # while a client watches: the planners' paths on the maps so far
            if time.monotonic() - t0 > args.timeout:
                state = ', '.join(f'{r} {fused.get(r, 0)}/{expected} fused ({dropped.get(r, 0)} dropped, '
                                  f'{expected - fused.get(r, 0)} not fused)' for r in RULES)
                raise SystemExit(f'sonar_fusion_demo: gave up after {args.timeout:.0f} s (--timeout): {state}; '
                                 f'logs in {suite.logdir}')
            if time.monotonic() - last > 2.0 and sys.stderr.isatty():
                last = time.monotonic()
                done = min(fused.values()) if len(fused) == len(RULES) else 0
                sys.stderr.write(f'\r  {done}/{expected} readings handled in every mapper '
                                 f'({time.monotonic() - t0:.0f} s)   ')
                sys.stderr.flush()
        sys.stderr.write(f'\r  {expected}/{expected} readings handled in every mapper '
                         f'({time.monotonic() - t0:.0f} s)   \n')
        results = {}
        for rule in RULES:
            client = node.create_client(Trigger, f'/{rule}/evaluate')
            if not client.wait_for_service(timeout_sec=60):
                raise SystemExit(f'sonar_fusion_demo: /{rule}/evaluate did not appear')
            # the mapper publishes at 2 Hz: wait for the map that holds every reading
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.1)
            future = client.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, future, timeout_sec=120)
            res = json.loads(future.result().message)
            results[rule] = res | {'fused': used[rule], 'handled': fused[rule], 'dropped': dropped.get(rule, 0)}
        return results
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _print_table(args, live: dict) -> None:
    offline = {}
    if not args.no_offline:
        from astar_planner.metrics import evaluate_map
        from sonar_fusion_common.world import load_world

        from .pipeline import simulate_and_fuse
        world = load_world(args.world)
        _, res = simulate_and_fuse(world, num_points=args.points, seed=args.seed)
        offline = {r: evaluate_map(x.map, world).as_dict() for r, x in res.items()}
    print(f'\nLive Table 1, world {args.world}, {args.points} points, seed {args.seed} '
          '(separate processes over DDS; offline core in brackets; handled = readings fused or, for a reason '
          'in the data, not: too close, no echo with clearing off)')
    print(f'{"rule":<16} {"handled":>7} {"lost":>5} {"fitness":>16} {"Sum Len m":>16} {"Sum alpha":>14} '
          f'{"found":>9} {"collisions":>11} {"unsafe":>9} {"fused":>7}')
    for rule, r in live.items():
        o = offline.get(rule)

        def br(key: str, fmt: str, o=o) -> str:
            return f' [{o[key]:{fmt}}]' if o else ''
        print(f'{rule:<16} {r["handled"]:>7} {r["dropped"]:>5} {r["fitness"]:>7.4f}{br("fitness", ".4f"):>9} '
              f'{r["sum_length_m"]:>7.1f}{br("sum_length_m", ".1f"):>9} {r["sum_alpha"]:>6.0f}'
              f'{br("sum_alpha", ".0f"):>8} {r["found"]:>3}/{r["pairs"]}{br("found", "d"):>5} '
              f'{r["collisions"]:>4}{br("collisions", "d"):>7} {r["unsafe_paths"]:>3}{br("unsafe_paths", "d"):>6} '
              f'{r["fused"]:>7}')


if __name__ == '__main__':
    raise SystemExit(main())
