"""``bag_player``: publish a bag's messages with their original timing, and /clock.

    bag_player --bag bags/lab [--rate 2.0] [--start-offset 10] [--loop]

Nodes that should follow the bag's time run with ``use_sim_time:=true``. Topics recorded with
transient_local offered QoS (the map) are re-published transient_local, so late subscribers
still get them. Reads what bag_to_map reads (rosbag2 MCAP / sqlite3, ROS 1 .bag).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock

from sonar_fusion_common.bagfiles import bag_path_problem
from sonar_fusion_common.ros_messages import ns_to_stamp, publish_lossless
from sonar_fusion_common.runner import ignore_signals, python_signals
from sonar_sim.bag_qos import from_bag_qos, message_class

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
CLOCK_PERIOD_NS = 10_000_000   # /clock at up to 100 Hz of bag time, as ros2 bag play --clock


def _wait_for_subscribers(node: Node, pubs: dict, wait_for: list[str], seconds: float) -> None:
    """Give subscribers time to be discovered before the first message (what a publisher sends
    before it has matched a reader is lost). Topics named in ``wait_for`` are waited for without
    a deadline; otherwise until every topic is matched or ``seconds`` have passed."""
    missing = [t for t in wait_for if t not in pubs]
    if missing:
        raise ValueError(f'--wait-for: the bag has no topic {", ".join(missing)}')
    deadline = time.monotonic() + seconds
    while True:
        if wait_for:
            if all(pubs[t].get_subscription_count() for t in wait_for):
                return
        elif time.monotonic() >= deadline or all(p.get_subscription_count() for p in pubs.values()):
            return
        rclpy.spin_once(node, timeout_sec=0.05)


def play(node: Node, bag: Path, rate: float, start_offset: float, loop: bool, wait_for: list[str] | None = None,
         discovery_wait: float = 2.0) -> int:
    """Publish the bag (forever with ``loop``); returns the number of messages published.

    Reliable topics are published KEEP_ALL: a reader that falls behind slows the player (the
    timing then lags the bag's) and loses nothing; before returning, the player waits until its
    readers have acknowledged every message."""
    clock_pub = node.create_publisher(Clock, '/clock', 10)
    published = 0
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        pubs = {}
        for c in reader.connections:
            if c.topic not in pubs:
                qos = from_bag_qos(getattr(c.ext, 'offered_qos_profiles', ()))
                pubs[c.topic] = node.create_publisher(message_class(c.msgtype), c.topic, qos)
        _wait_for_subscribers(node, pubs, wait_for or [], discovery_wait)
        start = reader.start_time + int(start_offset * 1e9)
        while True:
            wall0 = time.monotonic()
            last_clock = -CLOCK_PERIOD_NS
            for conn, t, raw in reader.messages(start=start):
                wait = wall0 + (t - start) / 1e9 / rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                if t - last_clock >= CLOCK_PERIOD_NS:
                    clock_pub.publish(Clock(clock=ns_to_stamp(t)))
                    last_clock = t
                publish_lossless(pubs[conn.topic], bytes(raw))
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
                 [t for t in args.wait_for.split(',') if t], args.discovery_wait)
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
