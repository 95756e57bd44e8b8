"""``bag_recorder``: record live topics into a rosbag2 MCAP bag (where ``ros2 bag`` is missing).

    bag_recorder --out bags/run1 [--topics /sonar/range_0 /odom ...] [--compress]

Subscribes to the named topics (default: the suite's eight Range topics, /odom and
/ground_truth_map) as serialized messages, as soon as each is discovered, with the QoS its
publisher offers (latched topics stay latched in the bag). SIGINT or SIGTERM finalises the file,
so nothing already received is lost (``~/recorded``, std_msgs/UInt64, counts the messages
written, twice a second); chunks go to disk as they fill (1 MiB), so a file cut short
by a crash stays readable up to its last complete chunk (bag_to_map reads such files).
"""
from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import UInt64

from sonar_fusion_common.runner import ignore_signals, python_signals, spin
from sonar_sim.bag_qos import message_class, to_bag_qos

DEFAULT_TOPICS = [*(f'/sonar/range_{i}' for i in range(8)), '/odom', '/ground_truth_map']
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class Recorder(Node):
    """Subscribes to topics as they appear and writes every message it gets."""

    def __init__(self, writer: Writer, topics: list[str]):
        super().__init__('bag_recorder')
        self.writer = writer
        self.wanted = topics
        self.connections: dict[str, object] = {}
        self.count = 0
        self.status = self.create_publisher(UInt64, '~/recorded', 10)
        self.create_timer(0.2, self._discover)
        self.create_timer(0.5, lambda: self.status.publish(UInt64(data=self.count)))
        self.get_logger().info(f'recording {len(topics)} topics as they appear: {", ".join(topics)}')
        self._discover()

    def _discover(self) -> None:
        types = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.connections or topic not in types:
                continue
            type_name = types[topic][0]
            if type_name not in TYPESTORE.types:
                self.get_logger().warning(f'{topic}: type {type_name} unknown to the bag type store; not recorded')
                self.connections[topic] = None
                continue
            infos = self.get_publishers_info_by_topic(topic)
            latched = any(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos) and infos
            qos = QoSProfile(depth=1 if latched else 1000,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            if reliable and not latched:
                qos.history = HistoryPolicy.KEEP_ALL        # a reliable stream is recorded whole
            conn = self.writer.add_connection(topic, type_name, typestore=TYPESTORE,
                                              offered_qos_profiles=[to_bag_qos(qos)])
            self.connections[topic] = conn
            self.create_subscription(message_class(type_name), topic, functools.partial(self._write, conn), qos,
                                     raw=True)
            self.get_logger().info(f'recording {topic} ({type_name}{", latched" if latched else ""})')

    def _write(self, connection, raw: bytes) -> None:
        self.writer.write(connection, self.get_clock().now().nanoseconds, raw)
        self.count += 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sonar_sim bag_recorder``."""
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('--out', type=Path, required=True, help='bag directory to create')
    parser.add_argument('--topics', nargs='+', default=DEFAULT_TOPICS)
    parser.add_argument('--compress', action='store_true', help='zstd chunks')
    args, ros_args = parser.parse_known_args(argv)
    if args.out.exists():
        parser.exit(2, f'bag_recorder: {args.out} exists; choose a new folder\n')
    writer = Writer(args.out, version=9, storage_plugin=StoragePlugin.MCAP)
    if args.compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    python_signals()        # SIGINT/SIGTERM: KeyboardInterrupt between callbacks (see runner)
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = Recorder(writer, args.topics)
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ignore_signals()    # the file is finalised whatever arrives now
        writer.close()
        if node is not None:
            print(f'bag_recorder: wrote {node.count} messages to {args.out}', flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_signals()
    return 0
