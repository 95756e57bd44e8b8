"""A fleet, live: mappers publish their evidence, evidence_merger (a process of its own) merges it
exactly over DDS. A lost message (a sequence gap) makes it ask for the robot's full state, another
rule is refused with a clear line, a robot joining late is merged in, a merger that restarts asks
every robot for its evidence, and the merged map is the offline merge of the same readings."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message, serialize_message
from ros_harness import executable
from sonar_fusion_msgs.msg import EvidenceTiles
from sonar_fusion_msgs.srv import GetEvidence
from std_srvs.srv import Trigger

from fusion_mapper.evidence_io import grid_outputs, load_evidence
from fusion_mapper.evidence_tiles import Snapshot, TileLayout, changed_tiles
from fusion_mapper.grids import make_grid
from fusion_mapper.merge import merge, to_grid
from fusion_mapper.nodes.evidence_wire import EVIDENCE_QOS, Header, to_message
from fusion_mapper.rules import RULES
from sonar_fusion_common.mapio import probability_to_occupancy
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ros_messages import MAP_QOS
from sonar_fusion_common.world import load_world
from sonar_sim.simulate import simulate

pytestmark = pytest.mark.nodes


def merger_status(client) -> dict:
    """The merger's latest /diagnostics per robot (key: the robot), always up to date."""
    latest: dict = {}

    def on_diag(msg) -> None:
        for status in msg.status:
            if status.hardware_id == 'evidence_merger':
                robot = status.name.split(': ', 1)[1]
                latest[robot] = {kv.key: kv.value for kv in status.values} | {'_message': status.message}
    client.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    return latest


class FakeRobot:
    """A robot's evidence publisher and full-state service, run by the test's own node: the
    messages are those a mapper sends (tiles.py), numbered by the test, which can skip one."""

    def __init__(self, client, name: str, rule: str, seed: int):
        self.node = client.node
        self.name, self.rule = name, rule
        self.pub = self.node.create_publisher(EvidenceTiles, f'{name}/evidence', EVIDENCE_QOS)
        self.node.create_service(GetEvidence, f'{name}/evidence_state', self._on_state)
        self.asked = 0
        g = load_world('lab').geometry
        self.grid = make_grid(rule, g)
        self.layout = TileLayout(g, (g.origin_x, g.origin_y), 32)
        self.sent = Snapshot.empty(rule, 0.0 if rule != 'fuzzy_dombi' else self.grid.lam, g)
        self.sequence = 0
        self.seed = seed

    def step(self, publish: bool = True, corrupt: bool = False) -> None:
        """Fuse a few scans and send (or, publish False, lose) the message of what changed (with
        ``corrupt``, one state value short)."""
        self.seed += 1
        self.grid.fuse(Readings.from_scans(simulate(load_world('lab'), num_points=5, seed=self.seed)))
        snap = Snapshot.of_grid(self.grid)
        self.sequence += 1
        msg = self._message(snap, self.sent, self.sequence == 1)
        if corrupt:
            msg.state = msg.state[:-1]
        if publish:
            self.pub.publish(msg)
        self.sent = snap

    def _message(self, snap, old, full):
        rows, cols = changed_tiles(self.layout, snap, old)
        msg = to_message(EvidenceTiles(), self.layout, snap, rows, cols, Header(self.name, 42, self.sequence, full))
        msg.header.frame_id = 'map'
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return deserialize_message(serialize_message(msg), EvidenceTiles)

    def _on_state(self, request, response):
        self.asked += 1
        snap = Snapshot.of_grid(self.grid)
        response.evidence = self._message(snap, Snapshot.empty(snap.rule, snap.dombi_lambda, snap.geometry), True)
        response.success = True
        return response

    def occupancy(self) -> np.ndarray:
        return probability_to_occupancy(self.grid.map(), ~self.grid.seen())


def offline_merge(tmp_path, robots) -> tuple:
    """The offline merge of the robots' grids as merge_evidence makes it (evidence files, merged):
    (OccupancyGrid values, the merged grid's evidence layers, count, visits)."""
    paths = []
    for robot in robots:
        _, npz = grid_outputs(robot.grid, tmp_path / 'offline' / robot.name.strip('/'))
        paths.append(npz)
    grid = to_grid(merge([load_evidence(p) for p in paths]))
    return probability_to_occupancy(grid.map(), ~grid.seen()), grid.evidence_layers(), grid.count, grid.visits


@pytest.mark.parametrize('rule', RULES)
def test_a_lost_message_a_robot_that_leaves_and_another_rule(ros, tmp_path, rule):
    """Robots 1 and 3 of ``rule`` and robot 2 of another publish from the test's node; the merger
    asks each for its evidence, refuses robot 2's with one line, repairs robot 1's lost message
    with its full state, keeps robot 1's evidence when it leaves, and its map and saved evidence
    are the offline merge of robots 1 and 3, bitwise."""
    procs, client = ros
    (tmp_path / 'offline').mkdir()
    status = merger_status(client)
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    save = client.node.create_client(Trigger, '/evidence_merger/save_map')
    robot = FakeRobot(client, '/robot1', rule, 100)
    other_rule = RULES[(RULES.index(rule) + 1) % len(RULES)]
    other = FakeRobot(client, '/robot2', other_rule, 200)
    third = FakeRobot(client, '/robot3', rule, 300)
    procs.start('fusion_mapper', 'evidence_merger', params={
        'robots': ['/robot1', '/robot2', '/robot3'], 'fusion_rule': rule, 'publish_rate': 20.0,
        'save_dir': str(tmp_path / 'merged')})
    client.spin_until(lambda: all(r.pub.get_subscription_count() for r in (robot, other, third)), 60,
                      lambda: 'the merger to subscribe\n' + procs.logs())
    # the merger heard nothing yet and asks every robot for its evidence; robot2's is refused
    client.spin_until(lambda: robot.asked and other.asked and third.asked, 30,
                      lambda: 'the merger to ask\n' + procs.logs())
    client.spin_until(lambda: status.get('/robot2', {}).get('refused', '0') != '0', 30,
                      lambda: f'robot2 refused ({status})\n' + procs.logs())
    asked = robot.asked
    robot.step()                       # message 1
    robot.step(publish=False)          # message 2 is lost
    robot.step()                       # message 3: a gap
    client.spin_until(lambda: robot.asked > asked, 30, lambda: f'the full state asked for ({status})\n' + procs.logs())
    robot.step()                       # message 4
    client.spin_until(lambda: status.get('/robot1', {}).get('sequence') == '4', 30, lambda: str(status))
    asked = robot.asked
    robot.step(corrupt=True)           # message 5 does not fit: refused, and the full state asked for
    client.spin_until(lambda: robot.asked > asked, 30, lambda: f'the full state asked for ({status})\n' + procs.logs())
    # robot1 leaves; robot3 and robot2 go on
    client.node.destroy_publisher(robot.pub)
    third.step()
    other.step()
    third.step()
    want, state, count, visits = offline_merge(tmp_path, [robot, third])
    client.spin_until(lambda: maps and np.array_equal(np.asarray(maps[-1].data, dtype=np.int8).reshape(want.shape),
                                                      want), 30,
                      lambda: f'the merged map to be the offline merge ({status})\n' + procs.logs())
    res = client.call(save, Trigger.Request())
    assert res.success, res.message
    with np.load(res.message.split()[1]) as live:
        assert live['state'].tobytes() == state.tobytes()
        assert np.array_equal(live['count'], count) and np.array_equal(live['visits'], visits)
    # asked when it joined, after the gap and after the message that did not fit
    client.spin_until(lambda: status['/robot1']['gaps_asked'] == '3' and status['/robot1']['refused'] == '1', 30,
                      lambda: str(status))
    assert 'the fleet map is ' + rule in status['/robot2']['_message']
    client.spin_until(lambda: int(status['/robot2']['refused']) >= 2, 30, lambda: str(status))
    log = procs.procs[0][1].read_text()
    assert 'message 3 came after 1 (a gap); asking for its full state' in log
    assert 'message 5 did not fit; asking for its full state' in log
    assert log.count(f'/robot2: its evidence is {other_rule}, the fleet map is {rule}: evidence of different rules '
                     'does not merge') == 1, log


FLEET = [([17.5, 12.5, 2.0], 5), ([4.0, 11.0, 0.0], 6)]      # each robot's odom frame in the map, and its seed
POINTS = 150


def start_robot(procs, tmp_path, i: int, rule: str, sim: bool = True, **extra) -> None:
    start, seed = FLEET[i - 1]
    ns = ('-r', f'__ns:=/robot{i}')
    procs.start('fusion_mapper', 'fusion_mapper_node', ros_args=ns, params={
        'sensor_qos': 'reliable', 'map_from_odom': start, 'save_dir': str(tmp_path), 'map_name': f'robot{i}',
        'checkpoint_period': 0.5, 'fusion_rule': rule, 'publish_evidence': True, 'evidence_rate': 5.0, **extra})
    if sim:
        procs.start('sonar_sim', 'sonar_sim_node', ros_args=ns, params={
            'num_points': POINTS, 'seed': seed, 'rate': 150.0, 'echo_model': 'axis', 'use_start_pose': True,
            'start_pose': start})


def checkpoint_complete(path) -> bool:
    try:
        with np.load(path) as data:
            meta = json.loads(bytes(data['meta']).decode())
    except (OSError, ValueError, KeyError):
        return False
    return sum(meta['counters']['received'].values()) == POINTS * 8


def offline(tmp_path, n: int):
    """merge_evidence's merge of the robots' checkpoints."""
    return merge([load_evidence(tmp_path / f'robot{i}.checkpoint.npz') for i in range(1, n + 1)])


def saved_by_merger(client, save) -> dict | None:
    res = client.call(save, Trigger.Request())
    if not res.success:
        return None
    with np.load(res.message.split()[1]) as data:
        return {k: data[k] for k in ('state', 'count', 'visits', 'geometry')}


def equal_to(saved: dict | None, want) -> bool:
    if saved is None:
        return False
    g = want.geometry
    grid = to_grid(want)
    return saved['state'].tobytes() == grid.evidence_layers().tobytes() and np.array_equal(saved['count'], want.count) \
        and np.array_equal(saved['visits'], want.visits) and \
        list(saved['geometry']) == [g.width, g.height, g.resolution, g.origin_x, g.origin_y]


@pytest.mark.parametrize('rule', ['bayes'])
def test_a_late_robot_and_a_restarted_merger_give_the_offline_merge(ros, tmp_path, rule):
    procs, client = ros
    save = client.node.create_client(Trigger, '/evidence_merger/save_map')
    status = merger_status(client)
    merger_params = {'robots': ['/robot1', '/robot2'], 'publish_rate': 5.0, 'save_dir': str(tmp_path / 'merged')}
    procs.start('fusion_mapper', 'evidence_merger', params=merger_params)
    start_robot(procs, tmp_path, 1, rule)
    procs.wait_ready(client)
    client.spin_until(lambda: checkpoint_complete(tmp_path / 'robot1.checkpoint.npz'), 120,
                      lambda: 'robot1 done\n' + procs.logs())
    start_robot(procs, tmp_path, 2, rule)            # joins late
    procs.wait_ready(client)
    client.spin_until(lambda: checkpoint_complete(tmp_path / 'robot2.checkpoint.npz'), 120,
                      lambda: 'robot2 done\n' + procs.logs())
    client.spin_until(lambda: equal_to(saved_by_merger(client, save), offline(tmp_path, 2)), 60,
                      lambda: f'the merged evidence to be the offline merge ({status})\n' + procs.logs())
    # the merger restarts: it asks both (idle) robots for their evidence and has the same map again
    merger = procs.procs[0][0]
    merger.send_signal(2)
    merger.wait(timeout=20)
    status.clear()
    procs.start('fusion_mapper', 'evidence_merger', params=merger_params)
    client.spin_until(lambda: all(status.get(f'/robot{i}', {}).get('full_states', '0') != '0' for i in (1, 2)), 60,
                      lambda: f'the restarted merger to get the full states ({status})\n' + procs.logs())
    client.spin_until(lambda: equal_to(saved_by_merger(client, save), offline(tmp_path, 2)), 60,
                      lambda: f'the restarted merger\'s evidence to be the offline merge ({status})\n' + procs.logs())
    # robot1's mapper stops (the merger keeps its evidence), then restarts from its checkpoint and
    # republishes all of it: a new session's full state
    mapper = procs.procs[1][0]
    mapper.send_signal(2)
    mapper.wait(timeout=20)
    assert equal_to(saved_by_merger(client, save), offline(tmp_path, 2))
    start_robot(procs, tmp_path, 1, rule, sim=False, resume=True)
    client.spin_until(lambda: status.get('/robot1', {}).get('full_states') == '2', 120,
                      lambda: f'robot1\'s full state after its restart ({status})\n' + procs.logs())
    assert equal_to(saved_by_merger(client, save), offline(tmp_path, 2))
    res = subprocess.run([str(executable('fusion_mapper', 'merge_evidence')),
                          str(tmp_path / 'robot1.checkpoint.npz'), str(tmp_path / 'robot2.checkpoint.npz'),
                          '--out', str(tmp_path / 'offline')], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    with np.load(tmp_path / 'offline.npz') as off, np.load(tmp_path / 'merged' / 'fleet.npz') as live:
        assert np.array_equal(off['occupancy'], live['occupancy'])
        assert off['state'].tobytes() == live['state'].tobytes()


def readme_commands() -> list[list[str]]:
    """The `ros2 run` commands of the README's "Several robots", as argument lists."""
    import shlex
    text = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    section = text.split('## Several robots', 1)[1].split('\n## ', 1)[0]
    lines = [line.strip() for line in section.splitlines() if line.startswith('    ros2 run ')]
    return [shlex.split(line) for line in lines]


def test_the_readme_s_fleet_commands_run_as_written(ros):
    """The README's mapper and merger commands, started as written: the merger finds the mapper,
    asks for its evidence and gets it."""
    procs, client = ros
    commands = readme_commands()
    assert [c[2:4] for c in commands] == [['fusion_mapper', 'fusion_mapper_node'], ['fusion_mapper', 'evidence_merger']]
    status = merger_status(client)
    for cmd in commands:
        log = procs.home / f'{cmd[3]}-{len(procs.procs)}.log'
        proc = subprocess.Popen([str(executable(cmd[2], cmd[3])), *cmd[4:]], env=procs.env, stdout=log.open('w'),
                                stderr=subprocess.STDOUT, start_new_session=True, cwd=procs.home)
        procs.procs.append((proc, log))
    client.spin_until(lambda: status.get('/robot1', {}).get('full_states') == '1', 120,
                      lambda: f'the merger to hold robot1\'s evidence ({status})\n' + procs.logs())
    assert status['/robot2']['messages'] == '0' and status['/robot1']['refused'] == '0'
    assert 'in an odom frame at (17.5, 12.5, 2) of the map' in procs.procs[0][1].read_text()
