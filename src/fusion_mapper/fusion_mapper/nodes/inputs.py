"""The mapper node's subscriptions: QoS as chosen (``auto`` waits for each topic's publishers and
takes what they offer), raw Range and pose bytes drained straight from their subscriptions, and
every message handed to the :class:`~fusion_mapper.intake.Intake`."""
from __future__ import annotations

from collections.abc import Callable

from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from sensor_msgs.msg import LaserScan, PointCloud, PointCloud2, Range

from sonar_fusion_common.ros_messages import sensor_qos

from ..gaps import GapCounter
from ..intake import ODOMETRY, POSE_COV, RANGE, TF, TF_STATIC, Intake

DRAIN = 64           # rounds over the input subscriptions a callback takes while their queues hold more
TF_STATIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)     # as tf2's static listener
_CLASSES = {RANGE: Range, ODOMETRY: Odometry, POSE_COV: PoseWithCovarianceStamped}


def tf_message_class():
    """tf2_msgs/msg/TFMessage's rclpy class, None where tf2_msgs is not installed."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


def rclpy_decode(raw: bytes, type_name: str):
    """CDR bytes as an rclpy message (an Intake's ``decode``)."""
    return deserialize_message(raw, _CLASSES[type_name])


class Inputs:
    """Subscribes the node's input topics and feeds the intake (arrival times from ``now_ns``)."""

    def __init__(self, node: Node, intake: Intake, qos_mode: str, now_ns: Callable[[], int]):
        self.node, self.intake, self.qos_mode, self.now_ns = node, intake, qos_mode, now_ns
        self.gaps = GapCounter()                 # best effort: estimate what never arrived
        self.best_effort: set[str] = set()       # topics subscribed best effort
        self.waiting: dict[str, Callable[[bool], None]] = {}   # auto: topics waiting for their first publisher
        self._ranges: dict[str, Subscription] = {}
        self._pose_sub: Subscription | None = None
        self._pose_kind: type = Odometry
        self._tf_sub: Subscription | None = None      # /tf, drained like the poses (it may carry them)
        self._tf_kind: type | None = None

    # -- what to subscribe ------------------------------------------------------------------------
    def ranges(self, topics: list[str]) -> None:
        """sensor_msgs/Range as raw bytes (a fixed-layout parser: about 15 times cheaper than a message)."""
        for topic in topics:
            name = self.node.resolve_topic_name(topic)      # counters by the topic's name, remaps applied
            self._subscribe(Range, topic, lambda raw, t=name: self._on_range(t, raw), raw=True,
                            keep=lambda sub, t=name: self._ranges.__setitem__(t, sub))

    def scans(self, topics: list[str]) -> None:
        """sensor_msgs/LaserScan."""
        for topic in topics:
            name = self.node.resolve_topic_name(topic)
            self._subscribe(LaserScan, topic, lambda msg, t=name: self._then_drain(self.intake.scan, t, msg,
                                                                                    self.now_ns()))

    def clouds(self, topics: list[str], two: bool) -> None:
        """sensor_msgs/PointCloud (``two``: PointCloud2) sonar echoes."""
        for topic in topics:
            name = self.node.resolve_topic_name(topic)
            self._subscribe(PointCloud2 if two else PointCloud, topic, lambda msg, t=name: self._then_drain(
                self.intake.cloud, t, msg, self.now_ns(), two=two))

    def poses(self, topic: str, odometry: bool) -> None:
        """nav_msgs/Odometry (``odometry``) or PoseWithCovarianceStamped, as raw bytes."""
        self._pose_kind = Odometry if odometry else PoseWithCovarianceStamped
        self._subscribe(self._pose_kind, topic, lambda raw: self.intake.pose_bytes(raw, odometry), raw=True,
                        keep=lambda sub: setattr(self, '_pose_sub', sub))

    def tf(self, kind) -> None:
        """/tf (QoS as for sensors) and /tf_static (reliable, transient_local, as tf2 listens)."""
        def on_tf(msg, static: bool = False) -> None:
            self.intake.tf_message(msg, static, self.now_ns())
        self._tf_kind = kind
        self._subscribe(kind, TF, on_tf, keep=lambda sub: setattr(self, '_tf_sub', sub))
        self.node.create_subscription(kind, TF_STATIC, lambda msg: on_tf(msg, True), TF_STATIC_QOS)

    # -- QoS ------------------------------------------------------------------------------------
    def _subscribe(self, kind, topic: str, callback, *, raw: bool = False, keep=None) -> None:
        """Subscribe now (best_effort, reliable), or once the topic's first publisher is seen (auto)."""
        def make(reliable: bool) -> None:
            warned: list[bool] = []

            def incompatible(status, topic=topic) -> None:   # a publisher this QoS cannot match
                if not warned:
                    warned.append(True)
                    self.node.get_logger().warning(
                        f'{topic}: a publisher offers a QoS this {"reliable" if reliable else "best effort"} '
                        f'subscription does not match ({status.total_count} so far): its messages are not '
                        f'received; set sensor_qos to match it (best_effort matches every publisher)')
            sub = self.node.create_subscription(kind, topic, callback, sensor_qos(reliable), raw=raw,
                                                event_callbacks=SubscriptionEventCallbacks(
                                                    incompatible_qos=incompatible))
            if not reliable:
                self.best_effort.add(self.node.resolve_topic_name(topic))
            if keep is not None:
                keep(sub)
        if self.qos_mode == 'auto':
            self.waiting[topic] = make
        else:
            make(self.qos_mode == 'reliable')

    def adopt(self) -> bool:
        """auto: subscribe to each topic whose publishers have appeared, with the QoS they offer;
        True once no topic waits any more."""
        node = self.node
        for topic, make in list(self.waiting.items()):
            offered = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
            if not offered:
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in offered)
            make(reliable)
            del self.waiting[topic]
            node.get_logger().info(f'{topic}: {len(offered)} publisher(s), subscribed '
                                   f'{"reliable (KEEP_ALL)" if reliable else "best effort"}')
        return not self.waiting

    # -- callbacks -----------------------------------------------------------------------------
    def _on_range(self, topic: str, raw: bytes) -> None:
        """One Range message from the executor, then what else is queued, taken straight from the
        subscriptions: the executor's cost per message (a task per callback) dominates otherwise."""
        self._range(topic, raw)
        self._drain()

    def _range(self, topic: str, raw: bytes) -> None:
        stamp = self.intake.range_bytes(topic, raw, self.now_ns())
        if stamp is not None and topic in self.best_effort:
            self.gaps.note(topic, stamp)

    def _then_drain(self, handle, *args, **kwargs) -> None:
        handle(*args, **kwargs)
        self._drain()

    def _drain(self) -> None:
        """Up to DRAIN rounds of one message from the pose subscription, /tf and every Range
        subscription, in turn, as the executor takes them: a scan's readings stay together and
        no reading is taken far ahead of its pose."""
        odometry = self._pose_kind is Odometry
        for _ in range(DRAIN):
            took = False
            if self._pose_sub is not None:
                with self._pose_sub.handle:
                    taken = self._pose_sub.handle.take_message(self._pose_kind, True)
                if taken is not None:
                    self.intake.pose_bytes(taken[0], odometry)
                    took = True
            if self._tf_sub is not None:
                with self._tf_sub.handle:
                    taken = self._tf_sub.handle.take_message(self._tf_kind, False)
                if taken is not None:
                    self.intake.tf_message(taken[0], False, self.now_ns())
                    took = True
            for topic, sub in self._ranges.items():
                with sub.handle:
                    taken = sub.handle.take_message(Range, True)
                if taken is not None:
                    self._range(topic, taken[0])
                    took = True
            if not took:
                return
