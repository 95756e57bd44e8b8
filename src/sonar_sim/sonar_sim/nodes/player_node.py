"""``bag_player``: publish a bag's messages with their original timing, and /clock.

    bag_player --bag bags/lab [--rate 2.0] [--start-offset 10] [--loop] [--topics /a,/b]

Nodes that should follow the bag's time run with ``use_sim_time:=true``. Topics recorded with
transient_local offered QoS (the map; a ROS 1 bag's latched topics) are re-published
transient_local, so late subscribers still get them. Reads what bag_to_map reads (rosbag2 MCAP /
sqlite3, ROS 1 .bag), bags as real robots record them: ROS 1 messages are converted to their
ROS 2 types, and a topic of a type this installation lacks is skipped with one line.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosbags.convert.converter import generate_message_converter
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock

from sonar_fusion_common.bagfiles import bag_path_problem
from sonar_fusion_common.ros_messages import ns_to_stamp, publish_lossless
from sonar_fusion_common.runner import ignore_signals, python_signals
from sonar_sim.bag_qos import from_bag_qos, message_class, offered_qos

JAZZY = get_typestore(Stores.ROS2_JAZZY)
CLOCK_PERIOD_NS = 10_000_000   # /clock at up to 100 Hz of bag time, as ros2 bag play --clock
#: ROS 1 types with another name in ROS 2
ROS2_TYPES = {'rosgraph_msgs/msg/Log': 'rcl_interfaces/msg/Log', 'tf/msg/tfMessage': 'tf2_msgs/msg/TFMessage'}
_LOG_LEVELS = {1: 10, 2: 20, 4: 30, 8: 40, 16: 50}     # rosgraph_msgs/Log -> rcl_interfaces/msg/Log


@dataclass
class Channel:
    """How one connection of the bag is played: its topic, ROS 2 type, publisher class and the
    conversion of its bytes to CDR (None: they are CDR already)."""

    topic: str
    msgtype: str
    kind: Any
    convert: Callable[[bytes], bytes] | None = None


def _ros1_converter(reader: AnyReader, src: str, dst: str) -> Callable[[bytes], bytes]:
    """ROS 1 bytes of ``src`` -> CDR bytes of the Jazzy type ``dst`` (fields by name; a Log's level
    and stamp mapped to rcl_interfaces')."""
    if src == 'rosgraph_msgs/msg/Log':
        log_type, time_type = JAZZY.types['rcl_interfaces/msg/Log'], JAZZY.types['builtin_interfaces/msg/Time']

        def log(raw: bytes) -> bytes:
            m: Any = reader.typestore.deserialize_ros1(raw, src)
            out = log_type(stamp=time_type(sec=m.header.stamp.sec, nanosec=m.header.stamp.nanosec),
                           level=_LOG_LEVELS.get(int(m.level), 20), name=m.name, msg=m.msg, file=m.file,
                           function=m.function, line=int(m.line))
            return bytes(JAZZY.serialize_cdr(out, dst))
        return log
    cache: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):     # rosbags says "Msgtype will be migrated" per type
        convert = generate_message_converter(reader.typestore, JAZZY, src, dst, cache, src_is2=False, dst_is2=True)
    return lambda raw: bytes(convert(raw))


def channels(reader: AnyReader, topics: list[str] | None, say: Callable[[str], None]) -> dict[int, Channel]:
    """Connection id -> Channel for every topic that can be played; one line per topic skipped
    (a type this installation lacks, or not in ``topics``)."""
    out: dict[int, Channel] = {}
    skipped: dict[str, str] = {}
    for c in reader.connections:
        if (topics is not None and c.topic not in topics) or c.topic == '/clock':
            continue
        msgtype = ROS2_TYPES.get(c.msgtype, c.msgtype) if not reader.is2 else c.msgtype
        try:
            kind = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            skipped[c.topic] = c.msgtype
            continue
        convert = None
        if not reader.is2:
            if msgtype not in JAZZY.fielddefs:
                skipped[c.topic] = c.msgtype
                continue
            convert = _ros1_converter(reader, c.msgtype, msgtype)
        out[c.id] = Channel(c.topic, msgtype, kind, convert)
    for topic, msgtype in sorted(skipped.items()):
        say(f'bag_player: skipping {topic} ({msgtype}): no such message type in this installation')
    if topics is not None:
        missing = sorted(set(topics) - {c.topic for c in reader.connections})
        if missing:
            raise ValueError(f'--topics: the bag has no topic {", ".join(missing)}')
    return out


def _qos(reader: AnyReader, conn):
    """The QoS to replay a connection with: as recorded; a ROS 1 latched topic, and /tf_static
    whatever the bag says (tf2's static broadcasters latch it), transient_local."""
    latched = conn.topic == '/tf_static' or bool(getattr(conn.ext, 'latching', 0))
    if reader.is2 and not latched:
        return from_bag_qos(getattr(conn.ext, 'offered_qos_profiles', ()))
    return from_bag_qos([offered_qos(reliable=True, transient_local=latched, depth=1)] if latched else ())


def _wait_for_subscribers(node: Node, pubs: dict, wait_for: list[str], seconds: float) -> None:
    """Give subscribers time to be discovered before the first message (what a publisher sends
    before it has matched a reader is lost). Topics named in ``wait_for`` are waited for without
    a deadline; otherwise until every topic is matched or ``seconds`` have passed."""
    missing = [t for t in wait_for if t not in pubs]
    if missing:
        raise ValueError(f'--wait-for: the bag has no topic {", ".join(missing)} (or it is skipped)')
    deadline = time.monotonic() + seconds
    while True:
        if wait_for:
            if all(pubs[t].get_subscription_count() for t in wait_for):
                return
        elif time.monotonic() >= deadline or all(p.get_subscription_count() for p in pubs.values()):
            return
        rclpy.spin_once(node, timeout_sec=0.05)


def play(node: Node, bag: Path, rate: float, start_offset: float, loop: bool, wait_for: list[str] | None = None,
         discovery_wait: float = 2.0, topics: list[str] | None = None) -> int:
    """Publish the bag (forever with ``loop``); returns the number of messages published.

    A ROS 1 bag's messages are converted to their ROS 2 types (rosgraph_msgs/Log ->
    rcl_interfaces/msg/Log, tf/tfMessage -> tf2_msgs/msg/TFMessage, the rest by name); a topic
    whose type this installation lacks is skipped with one line. Reliable topics are published
    KEEP_ALL: a reader that falls behind slows the player (the timing then lags the bag's) and
    loses nothing; before returning, the player waits until its readers have acknowledged every
    message."""
    clock_pub = node.create_publisher(Clock, '/clock', 10)
    published = 0
    with AnyReader([bag], default_typestore=JAZZY) as reader:
        plan = channels(reader, topics, lambda text: print(text, flush=True))
        pubs = {}
        for c in reader.connections:
            if c.id in plan and c.topic not in pubs:
                pubs[c.topic] = node.create_publisher(plan[c.id].kind, c.topic, _qos(reader, c))
        _wait_for_subscribers(node, pubs, wait_for or [], discovery_wait)
        start = reader.start_time + int(start_offset * 1e9)
        conns = [c for c in reader.connections if c.id in plan]
        while True:
            wall0 = time.monotonic()
            last_clock = -CLOCK_PERIOD_NS
            for conn, t, raw in reader.messages(connections=conns, start=start):
                wait = wall0 + (t - start) / 1e9 / rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                if t - last_clock >= CLOCK_PERIOD_NS:
                    clock_pub.publish(Clock(clock=ns_to_stamp(t)))
                    last_clock = t
                channel = plan[conn.id]
                publish_lossless(pubs[channel.topic], bytes(raw) if channel.convert is None else channel.convert(raw))
                published += 1
            if not loop:
                for pub in pubs.values():     # a message still queued when the process ends is lost
                    pub.wait_for_all_acked()
                return published


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sonar_sim bag_player``."""
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('--bag', type=Path, required=True)
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--start-offset', type=float, default=0.0, help='skip this many seconds of the bag')
    parser.add_argument('--loop', action='store_true')
    parser.add_argument('--linger', type=float, default=2.0, help='seconds to keep latched topics up at the end')
    parser.add_argument('--wait-for', default='', help='comma-separated topics to wait for a subscriber on before '
                        'playing (no deadline)')
    parser.add_argument('--topics', default='', help='comma-separated topics to play (default: every topic whose '
                        'type this installation has)')
    parser.add_argument('--discovery-wait', type=float, default=2.0,
                        help='otherwise, seconds to wait for subscribers to be discovered')
    args, ros_args = parser.parse_known_args(argv)
    if args.rate <= 0:
        parser.exit(2, 'bag_player: --rate must be > 0\n')
    if not args.bag.exists():
        parser.exit(2, f'bag_player: {args.bag}: no such bag\n')
    problem = bag_path_problem(args.bag)         # a FIFO would block the reader for good
    if problem is not None:
        parser.exit(2, f'bag_player: {problem}\n')
    python_signals()        # SIGINT/SIGTERM: KeyboardInterrupt here, between publishes (see runner)
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node('bag_player')
        node.get_logger().info(f'playing {args.bag} at rate {args.rate:g}' + (' in a loop' if args.loop else ''))
        n = play(node, args.bag, args.rate, args.start_offset, args.loop,
                 [t for t in args.wait_for.split(',') if t], args.discovery_wait,
                 [t for t in args.topics.split(',') if t] or None)
        print(f'bag_player: published {n} messages from {args.bag}', flush=True)
        deadline = time.monotonic() + args.linger
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a bag rosbags cannot read: one line, no traceback
        print(f'bag_player: {args.bag}: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2
    finally:
        ignore_signals()    # a second signal must not cut the clean-up short
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_signals()
    return 0
