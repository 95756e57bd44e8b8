"""TF as recorded in bags (tf2_msgs/TFMessage on /tf and /tf_static), projected to the plane.

Without tf2: static transforms form a tree (child -> parent); a sensor's mount is the chain from
the base frame down to the sensor frame. Robot poses come from one dynamic transform
``map_frame -> X`` per message (odometry's odom -> base_footprint, say), composed with the
static chain ``X -> base frame`` when X is an ancestor of the base frame. Roll and pitch are
dropped (x, y, yaw only), as everywhere in the mapper.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

from sonar_fusion_common.geometry import quaternion_to_yaw

Pose2 = tuple[float, float, float]


def compose(a: Pose2, b: Pose2) -> Pose2:
    """a then b: the pose of b's frame given in a's parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], math.remainder(a[2] + b[2], 2 * math.pi)


def transform_2d(t) -> Pose2:
    """(x, y, yaw) of a geometry_msgs/Transform-like object."""
    q = t.rotation
    return float(t.translation.x), float(t.translation.y), quaternion_to_yaw(q.x, q.y, q.z, q.w)


class StaticTree:
    """Static transforms: each child frame has one parent."""

    def __init__(self) -> None:
        self.parent: dict[str, tuple[str, Pose2]] = {}

    def add(self, transforms: Iterable) -> None:
        """Add geometry_msgs/TransformStamped-like objects (a later one for a child replaces it)."""
        for t in transforms:
            self.parent[t.child_frame_id.lstrip('/')] = (t.header.frame_id.lstrip('/'), transform_2d(t.transform))

    def chain(self, ancestor: str, frame: str) -> Pose2 | None:
        """Pose of ``frame`` in ``ancestor`` (None if ``ancestor`` is not above it)."""
        pose: Pose2 = (0.0, 0.0, 0.0)
        seen = set()
        while frame != ancestor:
            if frame not in self.parent or frame in seen:
                return None
            seen.add(frame)
            parent, edge = self.parent[frame]
            pose = compose(edge, pose)
            frame = parent
        return pose

    def frames(self) -> set[str]:
        """Every frame named."""
        return set(self.parent) | {p for p, _ in self.parent.values()}


class DynamicPoses:
    """Robot poses ``map_frame -> base_frame`` from /tf messages (see the module docstring)."""

    def __init__(self, static: StaticTree, map_frame: str, base_frame: str):
        self.static = static
        self.map_frame = map_frame.lstrip('/')
        self.base_frame = base_frame.lstrip('/')
        self._tail: dict[str, Pose2] = {}

    def poses(self, transforms: Iterable) -> list[tuple[int, Pose2]]:
        """(stamp ns, base pose in map_frame) of every transform in the message that gives one."""
        out = []
        for t in transforms:
            if t.header.frame_id.lstrip('/') != self.map_frame:
                continue
            child = t.child_frame_id.lstrip('/')
            tail = self._tail.get(child) or self.static.chain(child, self.base_frame)
            if tail is None:
                continue
            self._tail[child] = tail
            stamp = int(t.header.stamp.sec) * 1_000_000_000 + int(t.header.stamp.nanosec)
            out.append((stamp, compose(transform_2d(t.transform), tail)))
        return out
