"""tf2_msgs, built from its definitions by scripts/build_interfaces.sh (PyPI has no wheel of it):
the same type as ROS 2 Jazzy's, serialized as Jazzy does, and carried between processes over DDS."""
from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from tf2_msgs.msg import TF2Error, TFMessage

#: what tf2_ros's static broadcaster and listener use on /tf_static: latched for late joiners
STATIC_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                        reliability=ReliabilityPolicy.RELIABLE)

#: two transforms with every field set (and not to its default)
TRANSFORMS = [
    {'sec': 1_700_000_000, 'nanosec': 123_456_789, 'frame_id': 'map', 'child_frame_id': 'robot_1/odom',
     'translation': (12.5, -3.25, 0.125), 'rotation': (0.0, 0.0, 0.3826834323650898, 0.9238795325112867)},
    {'sec': 1_700_000_001, 'nanosec': 1, 'frame_id': 'robot_1/base_link', 'child_frame_id': 'robot_1/sonar_3',
     'translation': (0.2, 0.1, 0.05), 'rotation': (0.5, -0.5, 0.5, 0.5)},
]


def tf_message(spec: list[dict] = TRANSFORMS) -> TFMessage:
    """The TFMessage that ``spec`` describes."""
    msg = TFMessage()
    for s in spec:
        t = TransformStamped()
        t.header.stamp.sec, t.header.stamp.nanosec = s['sec'], s['nanosec']
        t.header.frame_id, t.child_frame_id = s['frame_id'], s['child_frame_id']
        tr, rot = t.transform.translation, t.transform.rotation
        tr.x, tr.y, tr.z = s['translation']
        rot.x, rot.y, rot.z, rot.w = s['rotation']
        msg.transforms.append(t)
    return msg


def test_tf_message_round_trips_and_is_jazzy_s_type_on_the_wire():
    msg = tf_message()
    data = serialize_message(msg)
    assert deserialize_message(data, TFMessage) == msg
    assert deserialize_message(serialize_message(TFMessage()), TFMessage).transforms == []
    # rosbags' type store of ROS 2 Jazzy (from Jazzy's own definitions) reads our bytes, and we read its
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    theirs = store.deserialize_cdr(data, 'tf2_msgs/msg/TFMessage')
    assert [(t.header.frame_id, t.child_frame_id, t.header.stamp.sec, t.header.stamp.nanosec,
             t.transform.translation.x, t.transform.rotation.w) for t in theirs.transforms] == \
        [(s['frame_id'], s['child_frame_id'], s['sec'], s['nanosec'], s['translation'][0], s['rotation'][3])
         for s in TRANSFORMS]
    assert deserialize_message(bytes(store.serialize_cdr(theirs, 'tf2_msgs/msg/TFMessage')), TFMessage) == msg
    # and the type hashes that Jazzy's discovery compares are Jazzy's
    from ament_index_python.packages import get_package_share_directory
    share = Path(get_package_share_directory('tf2_msgs'))
    for name in ('TFMessage', 'TF2Error'):
        hashes = json.loads((share / 'msg' / f'{name}.json').read_text())['type_hashes']
        ours = {h['type_name']: h['hash_string'] for h in hashes}[f'tf2_msgs/msg/{name}']
        assert ours == store.hash_rihs01(f'tf2_msgs/msg/{name}'), name


def test_the_other_definitions_are_jazzy_s():
    assert TF2Error.get_fields_and_field_types() == {'error': 'uint8', 'error_string': 'string'}
    assert [TF2Error.NO_ERROR, TF2Error.LOOKUP_ERROR, TF2Error.CONNECTIVITY_ERROR, TF2Error.EXTRAPOLATION_ERROR,
            TF2Error.INVALID_ARGUMENT_ERROR, TF2Error.TIMEOUT_ERROR, TF2Error.TRANSFORM_ERROR] == list(range(7))
    from tf2_msgs.srv import FrameGraph
    assert FrameGraph.Request.get_fields_and_field_types() == {}
    assert FrameGraph.Response.get_fields_and_field_types() == {'frame_yaml': 'string'}
    from tf2_msgs.action import LookupTransform
    assert LookupTransform.Goal.get_fields_and_field_types() == {
        'target_frame': 'string', 'source_frame': 'string', 'source_time': 'builtin_interfaces/Time',
        'timeout': 'builtin_interfaces/Duration', 'target_time': 'builtin_interfaces/Time', 'fixed_frame': 'string',
        'advanced': 'boolean'}
    assert LookupTransform.Result.get_fields_and_field_types() == {
        'transform': 'geometry_msgs/TransformStamped', 'error': 'tf2_msgs/TF2Error'}
    assert LookupTransform.Feedback.get_fields_and_field_types() == {}


PUBLISHER = """
import json, sys
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage
sys.path.insert(0, sys.argv[1])
from test_interfaces import tf_message
rclpy.init()
node = rclpy.create_node('tf_static_publisher')
qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                 reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(TFMessage, '/tf_static', qos)
pub.publish(tf_message(json.loads(sys.argv[2])))
print('published', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


@pytest.mark.nodes
def test_a_static_transform_from_another_process_reaches_a_late_subscriber(ros):
    """A separate process publishes once on /tf_static (transient_local); our node subscribes only
    afterwards and still gets the message, every field intact."""
    procs, client = ros
    proc = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(Path(__file__).parent), json.dumps(TRANSFORMS)],
                            env=procs.env, cwd=procs.home, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    output: list[str] = []
    try:
        deadline = time.monotonic() + 60
        with selectors.DefaultSelector() as sel:
            sel.register(proc.stdout, selectors.EVENT_READ)
            while 'published\n' not in output:
                assert proc.poll() is None, 'the publisher ended:\n' + ''.join(output) + proc.stdout.read()
                assert time.monotonic() < deadline, 'the publisher did not publish:\n' + ''.join(output)
                if sel.select(timeout=0.5):
                    output.append(proc.stdout.readline())
        got: list[TFMessage] = []
        client.node.create_subscription(TFMessage, '/tf_static', got.append, STATIC_QOS)
        client.spin_until(lambda: got, 60, lambda: 'the latched TFMessage on /tf_static\n' + ''.join(output))
        assert got[0] == tf_message()
        assert client.node.get_publishers_info_by_topic('/tf_static')[0].topic_type == 'tf2_msgs/msg/TFMessage'
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()


@pytest.mark.nodes
def test_tf_messages_between_two_nodes_of_one_process(ros):
    _, client = ros
    from rclpy.node import Node
    other = Node('tf_broadcaster', context=client.context)
    client.executor.add_node(other)
    try:
        got: list[TFMessage] = []
        client.node.create_subscription(TFMessage, '/tf', got.append, 100)
        pub = other.create_publisher(TFMessage, '/tf', 100)
        client.spin_until(lambda: pub.get_subscription_count() > 0, 30, 'the /tf subscription')
        pub.publish(tf_message())
        client.spin_until(lambda: got, 30, 'a TFMessage on /tf')
        assert got == [tf_message()]
    finally:
        client.executor.remove_node(other)
        other.destroy_node()


def test_the_suite_s_own_interfaces_are_built_and_named_by_the_packages_that_use_them():
    """sonar_fusion_msgs (ros2_ws/interfaces, built by scripts/build_interfaces.sh): the evidence
    tiles a mapper sends a fleet's merger, and the service that asks for all of them."""
    from ament_index_python.packages import get_package_share_directory
    from sonar_fusion_msgs.msg import EvidenceTiles
    from sonar_fusion_msgs.srv import GetEvidence
    fields = EvidenceTiles.get_fields_and_field_types()
    assert {'robot': 'string', 'rule': 'string', 'dombi_lambda': 'double', 'session': 'uint64',
            'sequence': 'uint64', 'full_state': 'boolean', 'tile_size': 'uint32', 'tile_rows': 'sequence<int32>',
            'state': 'sequence<double>', 'count': 'sequence<int32>', 'visits': 'sequence<int32>'}.items() \
        <= fields.items()
    assert GetEvidence.Response.get_fields_and_field_types()['evidence'] == 'sonar_fusion_msgs/EvidenceTiles'
    msg = EvidenceTiles(robot='/robot1', sequence=3, full_state=True)
    msg.state = [0.5, -1.25]
    assert deserialize_message(serialize_message(msg), EvidenceTiles) == msg
    share = Path(get_package_share_directory('sonar_fusion_msgs'))
    assert (share / 'msg' / 'EvidenceTiles.json').exists()
    import xml.etree.ElementTree as ET
    root = Path(__file__).resolve().parents[1]
    xml = ET.parse(root / 'src' / 'fusion_mapper' / 'package.xml').getroot()
    assert 'sonar_fusion_msgs' in {e.text for e in xml.findall('exec_depend')}
    own = ET.parse(root / 'ros2_ws' / 'interfaces' / 'sonar_fusion_msgs' / 'package.xml').getroot()
    assert own.find('export/build_type').text == 'ament_cmake'
    assert own.findtext('member_of_group') == 'rosidl_interface_packages'
