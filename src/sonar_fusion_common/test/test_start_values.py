"""Start-up values no node can use, refused in one line naming them: the parameter spec's arrays
and topic names, grids that overflow or cannot tell their cells apart, impossible ring YAMLs."""
from __future__ import annotations

import math
import os

import pytest
import rclpy
from rclpy.node import Node

from sonar_fusion_common.geometry import MAX_CELL_REACH, grid_problem
from sonar_fusion_common.params import Param
from sonar_fusion_common.ring import parse_ring


@pytest.fixture(scope='module')
def node():
    """An rclpy node of a context of its own (names are resolved locally: no traffic)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=1 + os.getpid() % 100)
    n = Node('start_values', context=context)
    yield n
    n.destroy_node()
    rclpy.shutdown(context=context)


def test_topic_names_are_checked_for_single_topics_and_lists(node):
    one = Param('odom_topic', 'odom', 'a topic', topic=True)
    many = Param('range_topics', ['a'], 'topics', topic=True)
    for value in ('odom', '/odom', '~/cones', 'sonar/range_0'):
        assert one.topic_refusal(node, value) is None
    assert many.topic_refusal(node, ['', '/sonar/range_0', 'scan']) is None     # '' is none
    for value in ('bad topic!', 'a//b', '1odom', '/x/'):
        reason = one.topic_refusal(node, value)
        assert reason is not None and reason.startswith(f'parameter odom_topic: "{value}" is not a valid topic name (')
        assert '\n' not in reason and ', at ' not in reason
    reason = many.topic_refusal(node, ['/scan', 'bad topic!'])
    assert reason is not None and 'range_topics' in reason and 'bad topic!' in reason
    assert Param('map_frame', '', 'not a topic').topic_refusal(node, 'a b') is None


def test_arrays_must_hold_finite_numbers_of_their_size():
    mount = Param('laser_mount', [0.1, 0.0, 0.0], 'x, y, yaw', size=3)
    assert mount.refusal([0.1, 0.0, 0.0]) is None
    assert 'must hold 3 values' in mount.refusal([0.1, 0.0])
    for bad in ([math.nan, 0.0, 0.0], [0.0, math.inf, 0.0], [0.0, 0.0, -math.inf]):
        assert mount.refusal(bad) == f'parameter laser_mount must hold finite numbers, got {bad}'
    assert Param('topics', ['a'], 'any length').refusal(['a', 'b', 'c', 'd']) is None


def test_grids_whose_coordinates_overflow_or_blur_their_cells_are_refused():
    assert grid_problem(200, 150, 0.1, 0.0, 0.0) is None
    assert grid_problem(200, 150, 0.1, 512_000.0, 5_123_000.0) is None       # UTM
    assert grid_problem(100000, 100000, 100.0, -1e9, -1e9) is None
    edge = MAX_CELL_REACH * 0.1
    assert grid_problem(10, 10, 0.1, edge * 0.99 - 1.0, 0.0) is None
    cases = [((200, 150, 0.1, 1e308, 0.0), 'extent'),                       # the far corner overflows
             ((100000, 150, 100.0, 1.7976e308, 0.0), 'extent'),
             ((200, 150, 0.1, 0.0, -1e308), 'extent'),
             ((200, 150, 0.1, edge, 0.0), 'extent'),                        # 2**40 cells from the origin
             ((200, 150, 1e-4, 1e12, 0.0), 'extent'),
             ((200, 150, 0.1, math.nan, 0.0), 'origin'),
             ((200, 150, 0.1, 0.0, math.inf), 'origin'),
             ((200, 150, 1e-30, 0.0, 0.0), 'resolution'),
             ((200, 150, math.nan, 0.0, 0.0), 'resolution'),
             ((200, 150, 0.0, 0.0, 0.0), 'resolution'),
             ((0, 150, 0.1, 0.0, 0.0), 'size')]
    for args, kind in cases:
        problem = grid_problem(*args)
        assert problem is not None and problem[0] == kind and '\n' not in problem[1], (args, problem)


SENSOR = {'frame_id': 'front', 'x': 0.2, 'y': 0.0, 'yaw': 0.0}


@pytest.mark.parametrize('fields,words', [
    ({'fov': -1}, ('"front"', 'fov', '-1')),
    ({'fov': 0.0}, ('fov',)),
    ({'fov': 4.0}, ('fov', '4')),
    ({'fov': math.nan}, ('fov', 'nan')),
    ({'max_range': math.inf}, ('max_range', 'inf')),
    ({'max_range': 0.0}, ('max_range',)),
    ({'min_range': -0.5}, ('min_range', '-0.5')),
    ({'min_range': math.nan}, ('min_range',)),
    ({'min_range': 6.0, 'max_range': 5.0}, ('min_range 6 m is above max_range 5 m',)),
    ({'fov': 'wide'}, ('fov must be a number', 'wide')),
    ({'yaw': [1, 2]}, ('yaw must be a number',)),
])
def test_ring_yamls_with_impossible_beams_are_refused_naming_sensor_and_field(fields, words):
    for kind in ('sensors', 'lasers'):
        with pytest.raises(ValueError) as err:
            parse_ring({kind: [dict(SENSOR, **fields)]}, 'ring.yaml')
        text = str(err.value)
        assert text.startswith('ring.yaml: ') and '\n' not in text
        assert all(w in text for w in words), text


def test_ring_yamls_keep_taking_what_they_took():
    ring = parse_ring({'robot_radius': 0.3, 'sensors': [dict(SENSOR, fov=0.5, min_range=0.0, max_range=5.0),
                                                        {'topic': '/rear', 'x': '-0.2', 'y': 0, 'yaw': 3.14}]})
    assert ring.robot_radius == 0.3 and ring.mounts['/rear'].x == -0.2 and ring.mounts['front'].max_range == 5.0
    for radius in (-1, math.nan, 'big'):
        with pytest.raises(ValueError, match='robot_radius'):
            parse_ring({'robot_radius': radius, 'sensors': [SENSOR]}, 'ring.yaml')


def test_every_topic_parameter_of_the_nodes_is_checked(node):
    import importlib
    names = []
    for module in ('fusion_mapper.nodes.mapper_node', 'sonar_sim.nodes.sim_node', 'astar_planner.nodes.planner_node'):
        for param in importlib.import_module(module).PARAMETERS:
            assert param.topic == param.name.endswith(('_topic', '_topics')), param.name
            if param.topic:
                names.append(param.name)
                bad = ['bad topic!'] if isinstance(param.default, list) else 'bad topic!'
                assert param.topic_refusal(node, bad).startswith(f'parameter {param.name}: ')
                assert param.topic_refusal(node, param.default) is None
    assert len(names) == 6          # the mapper's five inputs and evidence_topic
