"""What the bag tools share: message classes by type name and the bags' offered-QoS entries.

``offered_qos`` is the one builder of a rosbag2 offered-QoS entry (record_bag, which imports no
rclpy, and the recorder use it); the rclpy conversions import rclpy only when called."""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rosbags.rosbag2.metadata import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile


def message_class(type_name: str) -> Any:
    """The rclpy message class of 'pkg/msg/Name' (no rosidl_runtime_py needed)."""
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def offered_qos(*, reliable: bool, transient_local: bool, depth: int) -> Qos:
    """A rosbag2 offered_qos_profiles entry (KEEP_LAST ``depth``, no deadline or lifespan)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, max(1, depth), QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """rclpy QoS -> rosbags metadata QoS (for offered_qos_profiles)."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    return offered_qos(reliable=profile.reliability == ReliabilityPolicy.RELIABLE,
                       transient_local=profile.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                       depth=profile.depth or 1)


def from_bag_qos(profiles) -> QoSProfile:
    """The QoS to replay a topic with: transient_local (depth 1) if it was offered so, else reliable."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    latched = any(getattr(p, 'durability', None) == QosDurability.TRANSIENT_LOCAL for p in profiles or ())
    if latched:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)     # lossless: a slow reader slows the player
