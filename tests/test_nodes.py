"""The simulator and the mapper as separate processes over real DDS, checked as a user would."""
from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_harness import START_TIMEOUT, mapper_counters
from sensor_msgs.msg import Range
from std_msgs.msg import UInt64
from std_srvs.srv import Trigger
from wire import wire_occupancy

from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.extent import window
from sonar_fusion_common.mapio import load_map
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values, sensor_qos
from sonar_fusion_common.world import load_world
from sonar_sim.simulate import Noise, simulate

pytestmark = pytest.mark.nodes

POINTS, SEED = 300, 5


def offline_map(rule: str, points: int = POINTS, seed: int = SEED) -> np.ndarray:
    """The core's map for the simulator's readings (as they cross the wire)."""
    world = load_world('lab')
    return wire_occupancy(world, simulate(world, num_points=points, seed=seed, noise=Noise()), rule, SonarModel())


def start_pair(procs, client, rule='bayes', points=POINTS, **mapper_params):
    """The simulator and a mapper, the mapper ready (a cold numba cache compiles for a while)."""
    procs.start('sonar_sim', 'sonar_sim_node',
                params={'num_points': points, 'seed': SEED, 'rate': 200.0, 'echo_model': 'axis'})
    procs.start('fusion_mapper', 'fusion_mapper_node',
                params={'fusion_rule': rule, 'sensor_qos': 'reliable', 'publish_rate': 5.0, **mapper_params})
    procs.wait_ready(client)


def lab_window(msg: OccupancyGrid) -> np.ndarray:
    """The lab's part of a published map (the mapper's auto extent grows past the walls)."""
    values, geometry = grid_values(msg)
    return window(values, geometry, load_world('lab').geometry)


fused_count = mapper_counters


def test_simulator_topics_types_and_frames(ros):
    procs, client = ros
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 50, 'rate': 100.0, 'wait_for_subscribers': 1})
    frames: dict[int, set[str]] = {i: set() for i in range(8)}
    stamps = []
    for i in range(8):
        client.node.create_subscription(Range, f'sonar/range_{i}', lambda m, i=i: (
            frames[i].add(m.header.frame_id), stamps.append(m)), sensor_qos(True))
    odom: list[Odometry] = []
    client.node.create_subscription(Odometry, 'odom', odom.append, sensor_qos(True))
    truth: list[OccupancyGrid] = []
    done: list[UInt64] = []
    client.node.create_subscription(UInt64, '/sonar_sim_node/done', done.append, MAP_QOS)
    client.spin_until(lambda: len(done) == 1, 60, lambda: 'the simulator to finish:\n' + procs.logs())
    client.node.create_subscription(OccupancyGrid, 'ground_truth_map', truth.append, MAP_QOS)  # late: latched
    client.spin_until(lambda: truth, 20, 'ground_truth_map')
    names = dict(client.node.get_topic_names_and_types())
    for i in range(8):
        assert names[f'/sonar/range_{i}'] == ['sensor_msgs/msg/Range']
    assert names['/odom'] == ['nav_msgs/msg/Odometry']
    assert names['/ground_truth_map'] == ['nav_msgs/msg/OccupancyGrid']
    all_frames = set().union(*frames.values())
    assert all_frames == {f'sonar_{i}_link' for i in range(8)} and all(len(f) == 1 for f in frames.values())
    r = stamps[0]
    assert r.radiation_type == Range.ULTRASOUND and r.min_range == pytest.approx(0.15)
    assert r.max_range == pytest.approx(10.0) and r.field_of_view == pytest.approx(np.pi / 6)
    assert odom[0].header.frame_id == 'odom' and odom[0].child_frame_id == 'base_link'
    values, geometry = grid_values(truth[0])
    assert geometry.shape == (150, 200) and np.array_equal(values, load_world('lab').occupancy_values())
    assert done[0].data == 50


def test_mapper_map_equals_offline_core_and_reaches_late_subscribers(ros, tmp_path):
    procs, client = ros
    start_pair(procs, client, 'bayes', save_dir=str(tmp_path / 'saved'))
    counters = fused_count(client)
    client.spin_until(lambda: counters.get('handled') == str(POINTS * 8), 90,
                      lambda: f'{POINTS * 8} fused readings (last counters {counters})\n' + procs.logs())
    expected = offline_map('bayes')
    maps: list[OccupancyGrid] = []
    # a subscriber that starts after the map was published still gets it (transient_local)
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.spin_until(lambda: maps and np.array_equal(lab_window(maps[-1]), expected), 30,
                      'the published map to equal the offline core map')
    assert maps[-1].header.frame_id == 'odom'
    # cones reach past the lab's walls: the map grew on the lattice, in whole 64-cell chunks
    g = grid_values(maps[-1])[1]
    assert (g.width, g.height, g.origin_x, g.origin_y) == (320, 256, -6.4, -6.4)
    assert counters['dropped_no_pose'] == '0' and counters['dropped_unknown_frame'] == '0'
    assert int(counters['grown']) >= 1 and counters['clipped'] == '0'
    saved = client.call(client.node.create_client(Trigger, '/fusion_mapper_node/save_map'), Trigger.Request())
    assert saved.success, saved.message
    back = load_map(saved.message)
    assert back.data.shape == (256, 320) and str(tmp_path / 'saved') in saved.message
    assert (back.geometry.origin_x, back.geometry.origin_y) == (-6.4, -6.4)


def set_param(client, name: str, value) -> tuple[bool, str]:
    srv = client.node.create_client(SetParameters, '/fusion_mapper_node/set_parameters')
    pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value) if isinstance(value, str) else \
        ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    res = client.call(srv, SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
    return res.results[0].successful, res.results[0].reason


def test_rule_switch_at_run_time(ros):
    procs, client = ros
    start_pair(procs, client, 'bayes')
    counters = fused_count(client)
    client.spin_until(lambda: counters.get('handled') == str(POINTS * 8), 90,
                      lambda: 'all readings fused\n' + procs.logs())
    ok, reason = set_param(client, 'fusion_rule', 'fuzzy_min')
    assert not ok and 'fuzzy_max' in reason
    ok, reason = set_param(client, 'dombi_lambda', -2.0)
    assert not ok and 'dombi_lambda' in reason
    ok, _ = set_param(client, 'fusion_rule', 'dempster_shafer')
    assert ok
    expected = offline_map('dempster_shafer')
    maps: list[OccupancyGrid] = []
    ign: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)
    client.node.create_subscription(OccupancyGrid, 'map_ignorance', ign.append, MAP_QOS)
    # the new rule's kernel may compile first (a cold cache): as long as a start may take
    client.spin_until(lambda: maps and np.array_equal(lab_window(maps[-1]), expected), START_TIMEOUT,
                      'the re-fused dempster_shafer map')
    client.spin_until(lambda: ign, 10, 'map_ignorance')
    assert counters['rule'] in ('bayes', 'dempster_shafer')
    reset = client.call(client.node.create_client(Trigger, '/fusion_mapper_node/reset'), Trigger.Request())
    assert reset.success
    client.spin_until(lambda: (grid_values(maps[-1])[0] == -1).all(), 30, 'an all-unknown map after reset')


def test_rough_edges_remapped_counters_latched_cones_no_idle_ignorance_no_needless_refuse(ros):
    """Counters under the topics' resolved names (a remap shows), ~/cones latched for a view opened
    later, /map_ignorance advertised only while the rule has one, and a lambda change under
    another rule re-fusing nothing."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from visualization_msgs.msg import MarkerArray
    procs, client = ros
    renamed = ('-r', 'sonar/range_3:=/renamed/sonar_3')
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 50, 'seed': SEED, 'rate': 200.0},
                ros_args=renamed)
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'fusion_rule': 'bayes', 'publish_rate': 5.0},
                ros_args=renamed)
    counters = fused_count(client)
    client.spin_until(lambda: counters.get('handled') == str(50 * 8), 90,
                      lambda: f'the readings (counters {counters})\n' + procs.logs())
    assert counters['/renamed/sonar_3/received'] == '50' and 'sonar/range_3/received' not in counters
    assert '/sonar/range_3/received' not in counters and counters['/sonar/range_0/received'] == '50'
    assert client.node.count_publishers('/map_ignorance') == 0
    cones: list[MarkerArray] = []
    client.node.create_subscription(MarkerArray, '/fusion_mapper_node/cones', cones.append, MAP_QOS)
    client.spin_until(lambda: cones, 20, 'the latched cones')
    setter = client.node.create_client(SetParameters, '/fusion_mapper_node/set_parameters')
    lam = Parameter(name='dombi_lambda', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.0))
    assert client.call(setter, SetParameters.Request(parameters=[lam])).results[0].successful
    rule = Parameter(name='fusion_rule', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                             string_value='dempster_shafer'))
    assert client.call(setter, SetParameters.Request(parameters=[rule])).results[0].successful
    client.spin_until(lambda: client.node.count_publishers('/map_ignorance') == 1, 30, 'the ignorance map')
    procs.stop()
    log = procs.logs()
    assert log.count('re-fusing') == 1 and 'fusion rule now dempster_shafer' in log
