"""TF without tf2: transforms (tf2_msgs/TFMessage on /tf and /tf_static, live or from a bag)
projected to the plane (x, y, yaw; roll and pitch dropped, as everywhere in the mapper).

Every frame has one parent. An edge is *static* (from /tf_static), *constant* (a /tf edge that
never changes in a whole bag: ROS 1 tools re-send their static transforms on /tf) or *dynamic*
(/tf, a short history per edge). A sensor's mount is the chain from the sensor frame up to the
base frame: static and constant edges, else a dynamic edge's newest value. A robot pose is the
chain from the base frame up to the map frame at a stamp: each dynamic edge interpolated there
(held at its newest value beyond it, e.g. a localiser's slow map -> odom).
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Iterable

from sonar_fusion_common.geometry import quaternion_to_yaw

Pose2 = tuple[float, float, float]
HISTORY_NS = 10_000_000_000      # a dynamic edge keeps this much behind its newest transform


def compose(a: Pose2, b: Pose2) -> Pose2:
    """a then b: the pose of b's frame given in a's parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], math.remainder(a[2] + b[2], 2 * math.pi)


def transform_2d(t) -> Pose2:
    """(x, y, yaw) of a geometry_msgs/Transform-like object (rclpy's or rosbags')."""
    q = t.rotation
    return float(t.translation.x), float(t.translation.y), quaternion_to_yaw(q.x, q.y, q.z, q.w)


def stamp_ns(stamp) -> int:
    """Nanoseconds of a builtin_interfaces/Time-like object."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _frame(name: str) -> str:
    return name.lstrip('/')


class _Edge:
    """A dynamic edge's recent transforms, in stamp order."""

    def __init__(self, parent: str):
        self.parent = parent
        self.stamps: list[int] = []
        self.poses: list[Pose2] = []

    def add(self, stamp: int, pose: Pose2) -> None:
        if self.stamps and stamp <= self.stamps[-1]:
            i = bisect.bisect_left(self.stamps, stamp)
            if i < len(self.stamps) and self.stamps[i] == stamp:
                self.poses[i] = pose
                return
            if self.stamps[-1] - stamp > HISTORY_NS:      # time went back: a new timeline
                self.stamps.clear()
                self.poses.clear()
            else:
                self.stamps.insert(i, stamp)
                self.poses.insert(i, pose)
                return
        self.stamps.append(stamp)
        self.poses.append(pose)
        cut = bisect.bisect_left(self.stamps, self.stamps[-1] - HISTORY_NS) - 1
        if cut > 0:
            del self.stamps[:cut]
            del self.poses[:cut]

    def at(self, stamp: int) -> Pose2:
        """Interpolated at ``stamp`` (yaw the short way); the first or newest value outside."""
        i = bisect.bisect_left(self.stamps, stamp)
        if i < len(self.stamps) and self.stamps[i] == stamp:
            return self.poses[i]
        if i == 0:
            return self.poses[0]
        if i == len(self.stamps):
            return self.poses[-1]
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        p0, p1 = self.poses[i - 1], self.poses[i]
        w = (stamp - t0) / (t1 - t0)
        return (p0[0] + w * (p1[0] - p0[0]), p0[1] + w * (p1[1] - p0[1]),
                math.remainder(p0[2] + w * math.remainder(p1[2] - p0[2], 2 * math.pi), 2 * math.pi))


class TfBuffer:
    """Static, constant and dynamic edges (see the module docstring)."""

    def __init__(self) -> None:
        self.static: dict[str, tuple[str, Pose2]] = {}
        self.constant: dict[str, tuple[str, Pose2]] = {}
        self.dynamic: dict[str, _Edge] = {}

    def add(self, transforms: Iterable, static: bool = False) -> list[tuple[str, int]]:
        """Add geometry_msgs/TransformStamped-like objects; returns (child frame, stamp) of each
        dynamic one (a later static transform of a child replaces the earlier one)."""
        added = []
        for t in transforms:
            child, parent = _frame(t.child_frame_id), _frame(t.header.frame_id)
            pose = transform_2d(t.transform)
            if not all(math.isfinite(v) for v in pose) or not child or child == parent:
                continue
            if static:
                self.static[child] = (parent, pose)
                continue
            edge = self.dynamic.get(child)
            if edge is None or edge.parent != parent:
                edge = self.dynamic[child] = _Edge(parent)
            stamp = stamp_ns(t.header.stamp)
            edge.add(stamp, pose)
            added.append((child, stamp))
        return added

    def set_constant(self, edges: dict[str, tuple[str, Pose2]]) -> None:
        """Edges that are constant through a whole bag (child -> (parent, pose)): mounts, like static ones."""
        self.constant.update(edges)

    def _parent(self, frame: str, stamp: int | None) -> tuple[str, Pose2] | None:
        """The edge above ``frame``: static; then for a mount (``stamp`` None) constant, else a
        dynamic edge's newest value; for a pose, dynamic at ``stamp``, else constant."""
        edge = self.static.get(frame)
        if edge is not None:
            return edge
        if stamp is None and frame in self.constant:
            return self.constant[frame]
        dyn = self.dynamic.get(frame)
        if dyn is None or not dyn.stamps:
            return self.constant.get(frame)
        return dyn.parent, (dyn.poses[-1] if stamp is None else dyn.at(stamp))

    def chain(self, ancestor: str, frame: str, stamp: int | None = None) -> Pose2 | None:
        """Pose of ``frame`` in ``ancestor`` (None if ``ancestor`` is not above it); dynamic edges
        at ``stamp``, or at their newest value when ``stamp`` is None."""
        ancestor, frame = _frame(ancestor), _frame(frame)
        pose: Pose2 = (0.0, 0.0, 0.0)
        seen = set()
        while frame != ancestor:
            edge = self._parent(frame, stamp)
            if edge is None or frame in seen:
                return None
            seen.add(frame)
            parent, step = edge
            pose = compose(step, pose)
            frame = parent
        return pose

    def mount(self, base_frame: str, frame: str) -> Pose2 | None:
        """A sensor frame's mount in the base frame (dynamic edges at their newest value)."""
        return self.chain(base_frame, frame)

    def frames(self) -> set[str]:
        """Every frame named."""
        out = set(self.static) | set(self.constant) | set(self.dynamic)
        out |= {p for p, _ in self.static.values()} | {p for p, _ in self.constant.values()}
        return out | {e.parent for e in self.dynamic.values()}


class TfPoses:
    """Robot poses ``map_frame -> base_frame`` from a TfBuffer: one pose at each stamp of the
    dynamic edge nearest the base frame on the chain (odometry's odom -> base_footprint, say),
    the chain's other dynamic edges interpolated there. Transforms that came while the chain was
    still incomplete (a static transform not yet received) give their poses once it is complete."""

    def __init__(self, buffer: TfBuffer, map_frame: str, base_frame: str):
        self.buffer = buffer
        self.map_frame = _frame(map_frame)
        self.base_frame = _frame(base_frame)
        self._done: int | None = None      # the newest stamp a pose was given for

    def lowest_dynamic(self) -> str | None:
        """The child frame of the dynamic edge nearest the base frame on its chain to the map
        frame (None while the chain is incomplete or has no dynamic edge)."""
        b = self.buffer
        frame, seen, lowest = self.base_frame, set(), None
        while frame != self.map_frame:
            if frame in seen:
                return None
            seen.add(frame)
            edge = b.static.get(frame)
            dyn = b.dynamic.get(frame)
            if edge is None and dyn is not None:
                lowest = lowest or frame
                frame = dyn.parent
                continue
            edge = edge or b.constant.get(frame)
            if edge is None:
                return None
            frame = edge[0]
        return lowest

    def poses(self, added: list[tuple[str, int]]) -> list[tuple[int, Pose2]]:
        """(stamp, base pose in the map frame) for each transform of the lowest dynamic edge not
        given yet: those just added (see :meth:`TfBuffer.add`) and, once the chain is complete,
        those kept from before."""
        lowest = self.lowest_dynamic()
        if lowest is None:
            return []
        edge = self.buffer.dynamic[lowest]
        fresh = {stamp for child, stamp in added if child == lowest}
        if self._done is not None and fresh and min(fresh) < self._done - HISTORY_NS:
            self._done = None                # time went back: a new timeline
        stamps = sorted(fresh | {t for t in edge.stamps if self._done is None or t > self._done})
        out = []
        for stamp in stamps:
            pose = self.buffer.chain(self.map_frame, self.base_frame, stamp)
            if pose is not None:
                out.append((stamp, pose))
        if stamps:
            self._done = max(stamps[-1], self._done if self._done is not None else stamps[-1])
        return out


def constant_edges(messages: Iterable) -> dict[str, tuple[str, Pose2]]:
    """Of /tf messages (TFMessage-like, in order), the edges whose every transform is the same
    (child -> (parent, pose)): a ROS 1 bag's static transforms re-sent on /tf."""
    first: dict[str, tuple[str, Pose2]] = {}
    changing: set[str] = set()
    for msg in messages:
        for t in msg.transforms:
            child, parent = _frame(t.child_frame_id), _frame(t.header.frame_id)
            pose = transform_2d(t.transform)
            old = first.setdefault(child, (parent, pose))
            if old[0] != parent or any(abs(a - b) > 1e-9 for a, b in zip(old[1], pose, strict=True)):
                changing.add(child)
    return {c: e for c, e in first.items() if c not in changing}
