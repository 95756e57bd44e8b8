"""The fleet demo: three simulated robots in one world, each starting at its own point with its
own mapper, one evidence_merger and one planner, all separate processes over DDS on this machine.

Each robot wanders from its start (odometry in its own odom frame; its mapper is told where that
frame lies, ``map_from_odom``) and its mapper publishes its evidence; the merger merges it into
``/map``, on which the planner plans. Once every mapper has handled every reading the demo checks
that the merger's evidence equals ``merge_evidence`` of the mappers' checkpoints (bitwise), asks
the planner to evaluate the merged map, and prints the merged map's fitness against each robot's,
and the bytes each robot's evidence took a second against its raw readings. It ends by itself.

    python -m sonar_fusion_experiments.fleet_demo [--points 600] [--rule bayes]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .demo import Suite, _exe, _install_dir, _params
from .echo_models import AXIS_FOV_SCALE

#: start poses (x, y, yaw) in the hospital: three free points far apart (start points of its pairs)
STARTS = ([5.85, 12.75, 0.0], [16.15, 1.25, 3.14], [14.55, 9.75, 1.57])


def _laser_params(args) -> dict:
    """The simulated laser's beams: the URG's 751 (5.6 m) unless ``args.laser_beams`` is 1081 (a
    UTM-30LX: 0.25 degree steps, 30 m)."""
    if getattr(args, 'laser_beams', 751) == 1081:
        return {'laser_angle_increment_deg': 0.25, 'laser_range_max': 30.0}
    return {}


def start_fleet(suite: Suite, install: Path, args, logdir: Path, starts=STARTS, planner: bool = True) -> list[str]:
    """Start a simulator and a mapper per start pose (namespaces /robot1, ...), the merger (with
    the per-robot maps when ``planner``) and (``planner``) a planner on /map; the robots' namespaces."""
    robots = [f'/robot{i + 1}' for i in range(len(starts))]
    g = _world(args).geometry
    for ns, start, seed in zip(robots, starts, range(1, len(starts) + 1), strict=True):
        suite.start(f'sim{ns[1:]}', [_exe(install, 'sonar_sim', 'sonar_sim_node'), '--ros-args', '-r', f'__ns:={ns}',
                                     *_params({'world': args.world, 'num_points': args.points, 'seed': seed,
                                               'rate': args.rate, 'mode': 'wander', 'echo_model': 'axis',
                                               'use_start_pose': True, 'wait_for_subscribers': 1,
                                               'laser': getattr(args, 'laser', False), **_laser_params(args)})
                                     + ['-p', f'start_pose:={start}']])
        suite.start(f'mapper{ns[1:]}', [_exe(install, 'fusion_mapper', 'fusion_mapper_node'), '--ros-args', '-r',
                                        f'__ns:={ns}', *_params(
            {'fusion_rule': args.rule, 'sensor_qos': 'reliable', 'fov_scale': AXIS_FOV_SCALE,
             'clear_on_max_reading': False, 'publish_evidence': True, 'publish_cones': False,
             'map_extent': 'fixed', 'width': g.width, 'height': g.height, 'resolution': g.resolution,
             'origin_x': g.origin_x, 'origin_y': g.origin_y, 'save_dir': str(logdir), 'map_name': ns[1:],
             'checkpoint_period': 1.0, 'evidence_tile_size': args.tile, 'evidence_rate': args.evidence_rate,
             'scan_topics': ['scan' if getattr(args, 'laser', False) else '']})
                                        + ['-p', f'map_from_odom:={start}']])
    suite.start('evidence_merger', [_exe(install, 'fusion_mapper', 'evidence_merger'), '--ros-args', *_params(
        {'robots': robots, 'publish_robot_maps': planner, 'save_dir': str(logdir), 'map_name': 'fleet'})])
    if planner:
        suite.start('planner', [_exe(install, 'astar_planner', 'astar_planner_node'), '--ros-args', *_params(
            {'world': args.world, 'unknown_fitness_value': 1.0 if args.rule.startswith('fuzzy') else 0.5})])
    return robots


def _world(args):
    from sonar_fusion_common.world import load_world
    return load_world(args.world)


class Watch:
    """The client's view of the run: mapper and merger diagnostics, the per-robot maps."""

    def __init__(self, node, robots: list[str]):
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid

        from sonar_fusion_common.ros_messages import MAP_QOS
        self.mappers: dict[str, dict] = {}
        self.merger: dict[str, dict] = {}
        self.maps: dict[str, OccupancyGrid] = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        for r in robots:
            node.create_subscription(OccupancyGrid, f'/evidence_merger{r}/map',
                                     lambda m, r=r: self.maps.__setitem__(r, m), MAP_QOS)
        node.create_subscription(OccupancyGrid, '/map', lambda m: self.maps.__setitem__('merged', m), MAP_QOS)

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            kv = {k.key: k.value for k in s.values}
            if s.hardware_id == 'fusion_mapper':
                self.mappers['/' + s.name.split('/')[1]] = kv
            elif s.hardware_id == 'evidence_merger':
                self.merger[s.name.split(': ', 1)[1]] = kv


def spin_until(node, suite: Suite, predicate, timeout: float, what: str) -> None:
    import rclpy
    deadline = time.monotonic() + timeout
    while not predicate():
        rclpy.spin_once(node, timeout_sec=0.1)
        suite.check()
        if time.monotonic() > deadline:
            raise SystemExit(f'fleet_demo: gave up after {timeout:.0f} s waiting for {what}; logs in {suite.logdir}')


def offline_equal(logdir: Path, robots: list[str], saved: str) -> bool:
    from fusion_mapper.evidence_io import load_evidence
    from fusion_mapper.merge import merge, to_grid
    try:
        want = to_grid(merge([load_evidence(logdir / f'{r[1:]}.checkpoint.npz') for r in robots]))
        with np.load(saved) as live:
            return live['state'].tobytes() == want.evidence_layers().tobytes() and \
                np.array_equal(live['count'], want.count) and np.array_equal(live['visits'], want.visits)
    except (OSError, ValueError):
        return False


def _call(node, client, request, timeout: float = 120.0):
    import rclpy
    if not client.wait_for_service(timeout_sec=60):
        raise SystemExit(f'fleet_demo: {client.srv_name} did not appear')
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if future.result() is None:
        raise SystemExit(f'fleet_demo: no answer from {client.srv_name}')
    return future.result()


def _run(args, suite: Suite, robots: list[str], logdir: Path) -> dict:
    import rclpy
    from std_srvs.srv import Trigger
    rclpy.init()
    node = rclpy.create_node('fleet_demo')
    try:
        watch = Watch(node, robots)
        expected = args.points * 8
        t0 = time.monotonic()
        spin_until(node, suite, lambda: len(watch.mappers) == len(robots) and all(
            int(m.get('handled', 0)) >= expected for m in watch.mappers.values()), args.timeout,
            'every mapper to handle every reading')
        seconds = time.monotonic() - t0
        save = node.create_client(Trigger, '/evidence_merger/save_map')
        deadline = time.monotonic() + 60
        equal = False
        while not equal and time.monotonic() < deadline:
            res = _call(node, save, Trigger.Request())
            equal = res.success and offline_equal(logdir, robots, res.message.split()[1])
            for _ in range(10):
                rclpy.spin_once(node, timeout_sec=0.1)
        evaluate = _call(node, node.create_client(Trigger, '/evaluate'), Trigger.Request())
        return {'equal': equal, 'seconds': seconds, 'planner': json.loads(evaluate.message),
                'mappers': dict(watch.mappers), 'merger': dict(watch.merger), 'maps': dict(watch.maps)}
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _fitness(msg, world, unknown_value: float) -> float:
    from astar_planner.nodes.planner_node import map_to_probability
    from sonar_fusion_common.extent import window
    from sonar_fusion_common.fitness import fitness
    from sonar_fusion_common.ros_messages import grid_values
    values, g = grid_values(msg)
    if g != world.geometry:
        values = window(values, g, world.geometry, fill=-1)
    prob = map_to_probability(values)
    return fitness(np.where(np.isnan(prob), unknown_value, prob), world).total


def _raw_bytes_per_instant() -> int:
    """What the simulator publishes per sensing instant: 8 Range messages and one Odometry (CDR)."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Range
    from std_msgs.msg import Header
    ranges = sum(len(serialize_message(Range(header=Header(frame_id=f'sonar_{i}')))) for i in range(8))
    return ranges + len(serialize_message(Odometry(header=Header(frame_id='odom'), child_frame_id='base_link')))


def _report(args, out: dict, robots: list[str]) -> bool:
    world = _world(args)
    unknown = 1.0 if args.rule.startswith('fuzzy') else 0.5
    per_robot = {r: _fitness(out['maps'][r], world, unknown) for r in robots if r in out['maps']}
    merged = _fitness(out['maps']['merged'], world, unknown) if 'merged' in out['maps'] else float('nan')
    raw = _raw_bytes_per_instant() * args.points / out['seconds']
    print(f'\nfleet demo, world {args.world}, rule {args.rule}, {len(robots)} robots x {args.points} sensing instants '
          f'at {args.rate:g} Hz ({out["seconds"]:.0f} s until every reading was handled)')
    print(f'{"map":<10} {"fitness":>8} {"evidence B/s":>13} {"raw B/s":>9} {"messages":>9} {"merger got":>11} '
          f'{"full states asked":>18}')
    for r in robots:
        m, g = out['mappers'].get(r, {}), out['merger'].get(r, {})
        sent = int(m.get('evidence/bytes_sent', 0))
        print(f'{r:<10} {per_robot.get(r, float("nan")):>8.4f} {sent / out["seconds"]:>13.0f} {raw:>9.0f} '
              f'{m.get("evidence/messages", "?"):>9} {g.get("messages", "?"):>11} {g.get("gaps_asked", "?"):>18}')
    print(f'{"merged":<10} {merged:>8.4f}   (the planner on /map: fitness {out["planner"]["fitness"]:.4f}, '
          f'{out["planner"]["found"]}/{out["planner"]["pairs"]} paths found)')
    best = max(per_robot.values()) if per_robot else float('nan')
    print(f'merged map fitness {merged:.4f} vs the best single robot {best:.4f}: '
          f'{"at least as good" if merged >= best else "WORSE"}')
    print(f'the merged evidence equals merge_evidence of the three checkpoints (bitwise): '
          f'{"yes" if out["equal"] else "NO"}')
    return out['equal'] and merged >= best


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--world', default='hospital')
    parser.add_argument('--points', type=int, default=600, help='sensing instants per robot')
    parser.add_argument('--rate', type=float, default=20.0, help='sensing instants per second')
    parser.add_argument('--rule', default='bayes')
    parser.add_argument('--tile', type=int, default=16, help="the mappers' evidence_tile_size (cells)")
    parser.add_argument('--evidence-rate', type=float, default=2.0, help="the mappers' evidence_rate (Hz)")
    parser.add_argument('--timeout', type=float, default=300.0, help='give up after this many seconds')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: from the pid)')
    args = parser.parse_args(argv)
    install = _install_dir()
    domain = args.domain if args.domain is not None else 20 + os.getpid() % 80
    logdir = Path(tempfile.mkdtemp(prefix='fleet_demo_'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', ROS_HOME=str(logdir))
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    print(f'fleet_demo: domain {domain}, logs in {logdir}', flush=True)
    suite = Suite(env, logdir)
    try:
        robots = start_fleet(suite, install, args, logdir)
        out = _run(args, suite, robots, logdir)
    except KeyboardInterrupt:
        print('\nfleet_demo: interrupted; stopping every process it started', file=sys.stderr)
        return 130
    finally:
        suite.stop()
    return 0 if _report(args, out, robots) else 1


if __name__ == '__main__':
    raise SystemExit(main())
