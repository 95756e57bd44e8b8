"""Time stamps as integer nanoseconds (no ROS import: any message's ``sec``/``nanosec`` pair)."""
from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Any) -> int:
    """A builtin_interfaces/Time (rclpy's, rosbags', or anything with sec and nanosec) -> ns."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def split_ns(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec) with 0 <= nanosec < 1e9, as builtin_interfaces/Time."""
    ns = int(ns)
    return ns // NS_PER_S, ns % NS_PER_S
