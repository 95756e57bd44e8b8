"""The nodes against bad parameters and malformed messages: one line naming the problem, or a
logged rejection; never a traceback, never a dead node."""
from __future__ import annotations

import json
import math
import subprocess
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from nav_msgs.msg import OccupancyGrid
from nav_msgs.srv import GetPlan
from ros_harness import executable, pose_stamped
from std_srvs.srv import Trigger

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ros_messages import MAP_QOS, occupancy_grid
from sonar_fusion_common.world import load_world

pytestmark = pytest.mark.nodes


def _p(*params: str) -> tuple[str, ...]:
    return tuple(a for p in params for a in ('-p', p))


M, P, S = ('fusion_mapper', 'fusion_mapper_node'), ('astar_planner', 'astar_planner_node'), \
    ('sonar_sim', 'sonar_sim_node')
# (package, executable, ROS arguments, a word the one line must hold); every other topic parameter, grid
# and ring YAML refusal: tests/test_params.py and the packages' unit tests
BAD_STARTS = [
    (*M, _p('width:=0'), 'width'),
    (*M, _p('width:=abc'), 'width'),
    (*M, _p('dombi_lambda:=100.0'), 'dombi_lambda'),
    (*M, _p('pose_source:=odom'), 'pose_source'),
    (*M, _p('sensor_qos:=Reliable'), 'sensor_qos'),
    (*M, _p('map_extent:=huge'), 'map_extent'),
    (*M, _p('fixed_pose:=[1.0]', 'pose_source:=fixed'), 'fixed_pose'),
    (*M, _p('sensor_ring:=/nonexistent/ring.yaml'), 'ring'),
    (*M, _p('sensor_ring:=bad_ring.yaml'), 'fov'),                    # fov -1 (parse_ring's other refusals: unit tests)
    (*M, _p('map_name:=-'), 'map_name'),
    (*M, _p('width:=100000', 'height:=100000'), 'max_extent_cells'),
    (*M, _p('origin_x:=1e308'), 'origin_x'),                           # origin + size overflows
    (*M, _p("range_topics:=['bad topic!']"), 'range_topics'),
    (*M, _p("scan_topics:=['/scan', 'a//b']"), 'scan_topics'),
    (*M, ('-p', 'odom_topic:=bad', 'topic!'), 'topic!'),                # an unquoted space: not a ROS argument
    (*P, _p('lethal_threshold:=0.0'), 'lethal_threshold'),
    (*P, _p('world:=nowhere'), 'nowhere'),
    (*P, _p('world:=huge.yaml'), 'huge.pgm'),                         # a 100000 x 100000 PGM header
    (*P, _p('world:=broken.yaml'), 'broken.yaml'),                    # not YAML
    (*S, _p('laser_mount:=[.nan, 0.0, 0.0]'), 'laser_mount'),          # also without laser:=true
    (*S, _p('use_start_pose:=true', 'mode:=wander', 'start_pose:=[0.0, 0.0, 0.0]'), 'start_pose'),   # in a wall
]


def test_bad_start_up_values_give_one_line_naming_the_parameter(ros):
    procs, _ = ros
    (procs.home / 'huge.pgm').write_bytes(b'P5\n100000 100000\n255\n')
    (procs.home / 'huge.yaml').write_text('image: huge.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n'
                                          'occupied_thresh: 0.65\nfree_thresh: 0.25\n')
    (procs.home / 'broken.yaml').write_text('image: [')
    (procs.home / 'bad_ring.yaml').write_text('sensors:\n  - {frame_id: front, x: 0.2, y: 0.0, yaw: 0.0, fov: -1}\n')
    running = []
    for package, name, args, word in BAD_STARTS:
        running.append((subprocess.Popen([str(executable(package, name)), '--ros-args', *args],
                                         env=procs.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                         cwd=procs.home, start_new_session=True), args, word))
    for proc, args, word in running:
        out, err = proc.communicate(timeout=120)
        text = (out + err).strip()
        assert proc.returncode == 2, (args, proc.returncode, text)
        assert 'Traceback' not in text, (args, text)
        last = text.splitlines()[-1]
        assert word in last and ('\n' not in err.strip() or err.strip().endswith(last)), (args, text)


def spec_bad_values() -> list[tuple[str, str, str]]:
    """(package, node, -p value) for every parameter of the nodes' specs that has choices or a
    range: a value outside them."""
    import importlib
    cases = []
    for package, name, module in (('sonar_sim', 'sonar_sim_node', 'sonar_sim.nodes.sim_node'),
                                  ('fusion_mapper', 'fusion_mapper_node', 'fusion_mapper.nodes.mapper_node'),
                                  ('astar_planner', 'astar_planner_node', 'astar_planner.nodes.planner_node')):
        for param in importlib.import_module(module).PARAMETERS:
            if param.choices:
                cases.append((package, name, f'{param.name}:=not_a_choice'))
            elif param.lo is not None or param.hi is not None:
                bad = param.lo - 1 if param.lo is not None else param.hi + 1
                cases.append((package, name, f'{param.name}:={type(param.default)(bad)!r}'))
    return cases


def test_every_choice_and_range_of_the_specs_is_enforced_at_start(ros):
    """One line naming the parameter and exit status 2, for a value outside each spec's choices or
    range (the spec makes the check: a parameter added to a spec is covered here)."""
    procs, _ = ros
    cases = spec_bad_values()
    assert len(cases) > 30
    for start in range(0, len(cases), 8):          # eight processes at a time
        running = [(subprocess.Popen([str(executable(package, name)), '--ros-args', '-p', value], env=procs.env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=procs.home,
                                     start_new_session=True), value) for package, name, value in cases[start:start + 8]]
        for proc, value in running:
            out, err = proc.communicate(timeout=120)
            text = (out + err).strip()
            assert proc.returncode == 2 and 'Traceback' not in text, (value, proc.returncode, text)
            assert len(err.strip().splitlines()) == 1 and value.split(':=')[0] in err, (value, text)


pose = pose_stamped


def test_the_planner_ignores_malformed_maps_and_plans_beyond_its_true_map(ros):
    """Malformed maps (data length, zero resolution) and maps no grid can be (NaN or inf origin,
    resolution 1e-30, an origin whose cells cannot be told apart) are refused when they arrive:
    one line per kind of problem, counted; plan_path answers UNKNOWN while there is no usable map
    and plans on the previous map after one; the node lives on."""
    from diagnostic_msgs.msg import DiagnosticArray
    procs, client = ros
    world = load_world('lab')
    pub = client.node.create_publisher(OccupancyGrid, 'map', MAP_QOS)
    metrics: list[DiagnosticArray] = []
    client.node.create_subscription(DiagnosticArray, 'plan_metrics', metrics.append, 10)
    procs.start('astar_planner', 'astar_planner_node', params={'world': 'lab'})
    evaluate = client.node.create_client(Trigger, 'evaluate')
    srv = client.node.create_client(GetPlan, 'plan_path')
    assert client.call(evaluate, Trigger.Request()).success is False          # no map yet

    def lab_map(**info) -> OccupancyGrid:
        msg = occupancy_grid(world.occupancy_values(), world.geometry, 'odom', Time())
        for key, value in info.items():
            if key == 'resolution':
                msg.info.resolution = value
            else:
                setattr(msg.info.origin.position, key, value)
        return msg

    def refused(n: int) -> None:          # the map QoS keeps one message: await each refusal
        client.spin_until(lambda: json.loads(client.call(evaluate, Trigger.Request()).message)['rejected_maps'] == n,
                          30, lambda: f'{n} maps refused\n' + procs.logs())

    def plan(start, goal) -> tuple[list, dict]:
        """plan_path's poses and plan_metrics values (asked again until the metrics come: the
        planner's writer may not have matched our reader yet)."""
        for _ in range(10):
            metrics.clear()
            res = client.call(srv, GetPlan.Request(start=start, goal=goal))
            try:
                client.spin_until(lambda: metrics, 3, 'plan_metrics')
            except AssertionError:
                continue
            return res.plan.poses, {kv.key: kv.value for kv in metrics[-1].status[0].values}
        raise AssertionError('no plan_metrics\n' + procs.logs())

    client.spin_until(lambda: pub.get_subscription_count() > 0, 30, 'the planner to subscribe')
    short = lab_map()
    short.data = short.data[:100]                                             # data shorter than width x height
    bad = [short, lab_map(resolution=0.0), lab_map(x=math.nan), lab_map(resolution=1e-30), lab_map(x=1e308),
           lab_map(y=math.inf), lab_map(x=math.nan)]
    for n, msg in enumerate(bad, 1):
        pub.publish(msg)
        refused(n)
    poses, values = plan(pose(1.05, 1.05), pose(5.05, 5.05))                 # no usable map: UNKNOWN
    assert poses == [] and values['error_code'] == '200' and values['rejected_maps'] == str(len(bad))
    # then a map larger than the true map (as a grown map is), free beyond the lab
    big = GridGeometry(width=400, height=300, resolution=0.1, origin_x=-10.0, origin_y=-10.0)
    values = np.zeros(big.shape, dtype=np.int8)
    values[100:250, 100:300] = world.occupancy_values()
    pub.publish(occupancy_grid(values, big, 'odom', Time()))
    client.spin_until(lambda: client.call(evaluate, Trigger.Request()).success, 60, 'the planner to take the map')
    for n, msg in enumerate((lab_map(resolution=1e-30), lab_map(y=math.inf)), len(bad) + 1):
        pub.publish(msg)                                                      # refused: the big map stays
        refused(n)
    doc = json.loads(client.call(evaluate, Trigger.Request()).message)
    assert doc['found'] == 30 and doc['fitness'] == 1.0                        # judged on the lab's window
    res = client.call(srv, GetPlan.Request(start=pose(-5.05, -5.05), goal=pose(25.05, -5.05)))  # off the lab
    assert len(res.plan.poses) > 10 and res.plan.header.frame_id == 'odom'
    res = client.call(srv, GetPlan.Request(start=pose(1.05, 1.05, 'map'), goal=pose(5.05, 5.05, 'map')))
    assert res.plan.poses == []                                                # another frame: refused (TF_ERROR)
    assert procs.procs[0][0].poll() is None                                    # still running
    log = procs.logs()
    lines = [line for line in log.splitlines() if 'malformed' in line]
    assert len(lines) == 4 and 'Traceback' not in log, log                     # data, resolution, origin, extent
    assert all(word in log for word in ('100 values for 200 x 150', 'resolution 0 m', 'origin (nan, 0)', '2**40'))


def test_a_simulator_with_nothing_to_publish_says_done_at_once(ros):
    from std_msgs.msg import UInt64
    procs, client = ros
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 0})
    done: list[UInt64] = []
    client.node.create_subscription(UInt64, '/sonar_sim_node/done', done.append, MAP_QOS)
    client.spin_until(lambda: done, 60, lambda: 'done from an empty simulation\n' + procs.logs())
    assert done[0].data == 0


def test_best_effort_losses_are_estimated_from_the_stamp_cadence(ros):
    from nav_msgs.msg import Odometry
    from ros_harness import mapper_counters
    from sensor_msgs.msg import Range

    from sonar_fusion_common.ring import make_ring
    from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, range_message, sensor_qos
    procs, client = ros
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'sensor_qos': 'best_effort', 'publish_rate': 5.0})
    qos = sensor_qos(False)
    pubs = [client.node.create_publisher(Range, f'sonar/range_{i}', qos) for i in range(8)]
    odom = client.node.create_publisher(Odometry, 'odom', qos)
    counters = mapper_counters(client)
    procs.wait_ready(client)
    client.spin_until(lambda: all(p.get_subscription_count() for p in [*pubs, odom]), 60, 'the mapper')
    ring = make_ring()

    def scan(k: int) -> None:
        stamp = ns_to_stamp(1_000_000_000 + k * 50_000_000)
        odom.publish(odometry(np.array([10.0, 7.0, 0.0]), stamp))
        for i, pub in enumerate(pubs):
            pub.publish(range_message(2.0, stamp, ring.frame_ids[i], ring.fov[i], ring.min_range[i],
                                      ring.max_range[i]))

    def arrived(i: int) -> int:
        return int(counters.get(f'/sonar/range_{i}/received', 0))

    def next_report() -> None:
        seen = counters.get('_reports', 0)
        client.spin_until(lambda: counters.get('_reports', 0) > seen, 30, 'a diagnostics report')

    # Best effort drops what is sent before the mapper's readers have matched our writers, and a
    # loss before the first arrival is unknowable: repeat scan 0 (a duplicate stamp is no gap),
    # one per diagnostics report, until every topic has delivered once; then wait for two reports
    # that agree (nothing in flight) and count from there.
    deadline = time.monotonic() + 60
    while not all(arrived(i) for i in range(8)):
        assert time.monotonic() < deadline, f'no first reading on every topic (counters {counters})\n' + procs.logs()
        scan(0)
        next_report()
    first: list[int] = []
    while first != [arrived(i) for i in range(8)]:
        first = [arrived(i) for i in range(8)]
        next_report()
    skipped = {30, 31, 32}                              # three scans the "driver" never delivers
    for k in range(1, 60):
        if k not in skipped:
            scan(k)
        client.executor.spin_once(timeout_sec=0.01)      # pace the stream (a driver, not a burst)

    def accounted(i: int) -> int:
        return arrived(i) - first[i] + int(counters.get(f'/sonar/range_{i}/dropped_transport', 0))
    # 59 scans follow the first; only losses at the very end of the stream cannot be seen.
    client.spin_until(lambda: all(accounted(i) >= 57 for i in range(8)), 60,
                      lambda: f'the stream accounted for (counters {counters})\n' + procs.logs())
    for i in range(8):
        assert int(counters[f'/sonar/range_{i}/dropped_transport']) >= 3
        assert 57 <= accounted(i) <= 59
    procs.stop()
    # the shutdown summary counts what /diagnostics counts, the transport's losses too
    assert int(procs.logs().split('counters:')[-1].split('dropped_transport=')[1].split(',')[0]) >= 3 * 8


def test_a_publisher_the_input_qos_cannot_match_is_named_in_a_warning(ros):
    """A best-effort driver and a reliable mapper never match, and DDS says nothing of it by
    itself: the mapper names the topic once in a warning, and says how to fix it."""
    from sensor_msgs.msg import Range

    from sonar_fusion_common.ros_messages import sensor_qos
    procs, client = ros
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'sensor_qos': 'reliable'})
    procs.wait_ready(client)
    client.node.create_publisher(Range, 'sonar/range_3', sensor_qos(False))
    client.spin_until(lambda: 'does not match' in procs.logs(), 30,
                      lambda: 'the incompatible-QoS warning\n' + procs.logs())
    line = next(line for line in procs.logs().splitlines() if 'does not match' in line)
    assert 'sonar/range_3' in line and 'sensor_qos' in line and '[WARN]' in line
