"""bag_player on bags as real robots record them: ROS 1 messages converted to their ROS 2 types,
topics of types this installation lacks skipped with one line each."""
from __future__ import annotations

import math

import numpy as np
from rcl_interfaces.msg import Log
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import Range

from sonar_sim.nodes.player_node import JAZZY, channels


def ros1_bag(path):
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg('std_msgs/Header header\nbool[] front_bumpers\n', 'rosaria/msg/BumperState'))
    t = ts.types

    def header(frame):
        return t['std_msgs/msg/Header'](seq=7, stamp=t['builtin_interfaces/msg/Time'](sec=12, nanosec=34),
                                        frame_id=frame)
    msgs = [('/rosout', 'rosgraph_msgs/msg/Log', t['rosgraph_msgs/msg/Log'](
                header=header(''), level=4, name='/RosAria', msg='sonar ok', file='RosAria.cpp', function='f',
                line=9, topics=['/a'])),
            ('/sonar', 'sensor_msgs/msg/Range', t['sensor_msgs/msg/Range'](
                header=header('sonar_0'), radiation_type=0, field_of_view=0.5, min_range=0.1, max_range=5.0,
                range=2.5)),
            ('/RosAria/bumper_state', 'rosaria/msg/BumperState', t['rosaria/msg/BumperState'](
                header=header('base_link'), front_bumpers=np.zeros(5, dtype=bool)))]
    with Writer(path) as writer:
        for k, (topic, msgtype, msg) in enumerate(msgs):
            conn = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conn, 10**9 + k, ts.serialize_ros1(msg, msgtype))
    return path


def test_ros1_messages_become_their_ros2_types_and_unknown_types_are_skipped(tmp_path):
    said: list[str] = []
    with AnyReader([ros1_bag(tmp_path / 'r.bag')], default_typestore=JAZZY) as reader:
        plan = channels(reader, None, said.append)
        by_topic = {c.topic: c for c in plan.values()}
        assert set(by_topic) == {'/rosout', '/sonar'}
        assert said == ['bag_player: skipping /RosAria/bumper_state (rosaria/msg/BumperState): no such message '
                        'type in this installation']
        raw = {conn.topic: bytes(data) for conn, _, data in reader.messages()}
        log = deserialize_message(by_topic['/rosout'].convert(raw['/rosout']), Log)
        rng = deserialize_message(by_topic['/sonar'].convert(raw['/sonar']), Range)
    assert by_topic['/rosout'].msgtype == 'rcl_interfaces/msg/Log'
    assert (log.level, log.name, log.msg, log.line, log.stamp.sec, log.stamp.nanosec) == \
        (Log.WARN, '/RosAria', 'sonar ok', 9, 12, 34)               # ROS 1's WARN (4) is ROS 2's 30
    assert (rng.header.frame_id, rng.range, rng.max_range, rng.variance) == ('sonar_0', 2.5, 5.0, 0.0)
    assert math.isclose(rng.field_of_view, 0.5, rel_tol=1e-7)
