"""What the bag recorder and player share: message classes by type name and QoS conversions."""
from __future__ import annotations

import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2.metadata import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime


def message_class(type_name: str):
    """The rclpy message class of 'pkg/msg/Name' (no rosidl_runtime_py needed)."""
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """rclpy QoS -> rosbags metadata QoS (for offered_qos_profiles)."""
    zero = QosTime(0, 0)
    durability = QosDurability.TRANSIENT_LOCAL if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL \
        else QosDurability.VOLATILE
    reliability = QosReliability.RELIABLE if profile.reliability == ReliabilityPolicy.RELIABLE \
        else QosReliability.BEST_EFFORT
    return Qos(QosHistory.KEEP_LAST, max(1, profile.depth or 1), reliability, durability, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def from_bag_qos(profiles) -> QoSProfile:
    """The QoS to replay a topic with: transient_local (depth 1) if it was offered so, else reliable."""
    latched = any(getattr(p, 'durability', None) == QosDurability.TRANSIENT_LOCAL for p in profiles or ())
    if latched:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)     # lossless: a slow reader slows the player
