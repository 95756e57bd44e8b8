"""One intake for fusion_mapper_node and bag_to_map: messages in, readings and poses into a
:class:`~fusion_mapper.live.LiveMapper`.

It takes sensor_msgs/Range (CDR bytes, parsed without a message object, or a decoded message),
LaserScan, PointCloud and PointCloud2 (RosAria's sonar), nav_msgs/Odometry and
geometry_msgs/PoseWithCovarianceStamped (bytes or decoded), tf2_msgs/TFMessage (/tf and
/tf_static) and, through the mapper, a fixed pose. Decoded messages may be rclpy's or rosbags'
(ROS 1 or ROS 2): only field names are used. Sensor mounts come from TF first (static edges,
a bag's constant /tf edges, else the newest dynamic value), the ring YAML as fallback; live, a
reading of a frame neither knows waits up to ``mount_wait_ns`` for its TF mount.
No ROS is imported here.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sonar_fusion_common.geometry import pose_2d, quaternion_to_yaw
from sonar_fusion_common.ring import Mount
from sonar_fusion_common.stamps import stamp_to_ns

from .cdr import parse_pose, parse_range
from .live import LiveMapper
from .tf_tree import TfBuffer, TfPoses

RANGE, SCAN, CLOUD, CLOUD2 = 'sensor_msgs/msg/Range', 'sensor_msgs/msg/LaserScan', 'sensor_msgs/msg/PointCloud', \
    'sensor_msgs/msg/PointCloud2'
ODOMETRY, POSE_COV = 'nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseWithCovarianceStamped'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
TF, TF_STATIC = '/tf', '/tf_static'
NAMED = 3                # a class of warnings names its first this many keys, then counts
_FLOAT32 = 7             # sensor_msgs/PointField FLOAT32
WAITING_MOST = 100_000   # readings held for a TF mount at once, at most (the oldest then go on unmounted)


class Warnings:
    """Warnings logged once per class: the first few keys named, then one line, then counted."""

    def __init__(self, log: Callable[[str], None]):
        self.log = log
        self.keys: dict[str, set[str]] = {}
        self.counts: dict[str, int] = {}

    def warn(self, kind: str, key: str, text: str) -> None:
        """Log ``text`` the first time ``key`` of ``kind`` comes, for the first NAMED keys."""
        keys = self.keys.setdefault(kind, set())
        if key in keys:
            return
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if len(keys) < NAMED:
            keys.add(key)
            self.log(text)
        elif len(keys) == NAMED:
            keys.add('')
            self.log(f'further {kind.replace("_", " ")} warnings are not logged (the counters keep counting)')


@dataclass
class _Held:
    """Readings of a sensor frame waiting for its TF mount: the calls that hand them on."""

    since: int
    laser: bool
    calls: list[Callable[[int], None]] = field(default_factory=list)   # each takes the arrival time


def cloud_points(msg) -> np.ndarray:
    """(n, 3) x, y, z of a sensor_msgs/PointCloud (rclpy's or rosbags')."""
    return np.array([[p.x, p.y, p.z] for p in msg.points], dtype=np.float64).reshape(-1, 3)


def cloud2_points(msg) -> np.ndarray:
    """(n, 3) x, y, z of a PointCloud2 with FLOAT32 x and y (z optional); NaN rows if x or y is
    missing or not FLOAT32."""
    fields = {f.name: f for f in msg.fields}
    n = int(msg.width) * int(msg.height)
    if not ('x' in fields and 'y' in fields) or any(fields[k].datatype != _FLOAT32 for k in 'xy'):
        return np.full((n, 3), np.nan)
    names = [k for k in 'xyz' if k in fields and fields[k].datatype == _FLOAT32]
    order = '>' if msg.is_bigendian else '<'
    data = bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data.tobytes()
    if int(msg.point_step) * n > len(data) or int(msg.point_step) <= 0:
        return np.full((n, 3), np.nan)
    dtype = np.dtype({'names': names, 'formats': [order + 'f4'] * len(names),
                      'offsets': [fields[k].offset for k in names], 'itemsize': int(msg.point_step)})
    pts = np.frombuffer(data, dtype=dtype, count=n)
    z = pts['z'] if 'z' in names else np.zeros(n, dtype=np.float32)
    return np.stack([pts['x'], pts['y'], z], axis=1).astype(np.float64)


class Intake:
    """Turns messages into the mapper's readings and poses (see the module docstring).

    ``pose_source``: odometry / pose (the pose topic), tf (/tf: ``tf_map_frame`` -> ``base_frame``)
    or fixed (the mapper's own). ``mount_wait_ns``: how long (by ``now_ns``) a reading of a frame
    with no mount waits for TF (None: not at all; offline, a bag's TF is read before its readings).
    ``decode(raw, type_name)`` decodes CDR bytes the fixed-layout parsers do not take.
    """

    def __init__(self, live: LiveMapper, *, pose_source: str = 'odometry', base_frame: str = 'base_link',
                 tf_map_frame: str = 'odom', use_tf: bool = True, mount_wait_ns: int | None = None,
                 decode: Callable[[bytes, str], object] | None = None, log: Callable[[str], None] = print,
                 report_unknown: bool = True):
        self.live = live
        self.pose_source = pose_source
        self.base_frame = base_frame.lstrip('/')
        self.use_tf = use_tf or pose_source == 'tf'
        self.tf = TfBuffer()
        self.tf_poses = TfPoses(self.tf, tf_map_frame, base_frame) if pose_source == 'tf' else None
        self.mount_wait_ns = mount_wait_ns
        self.decode = decode
        self.warnings = Warnings(log)
        self.report_unknown = report_unknown      # offline, the end of the run names every unknown frame
        # the map's frame: TF's map frame, else the first pose message's
        self.pose_frame = tf_map_frame.lstrip('/') if pose_source == 'tf' else ''
        self.unstamped = 0                # readings stamped 0 whose log time stood in (offline)
        self._mounted: set[str] = set()   # frames whose TF mount the mapper has
        self._held: dict[str, _Held] = {}

    # -- mounts ------------------------------------------------------------------------------
    def mount_frame(self, frame: str, laser: bool = False) -> bool:
        """Give the mapper TF's mount of ``frame`` (the ring's beam overrides kept); True if TF
        or the ring knows the frame."""
        key = frame.lstrip('/')
        if key in self._mounted:
            return True
        live = self.live
        pose = self.tf.mount(self.base_frame, key) if self.use_tf else None
        if pose is None:
            ring = live.ring
            return frame in ring.mounts or key in ring.mounts or frame in ring.lasers or key in ring.lasers
        self._mounted.add(key)
        if laser:
            live.set_laser_mount(frame, Mount(*pose))
        else:
            old = live.ring.mounts.get(frame)
            live.set_mount(frame, Mount(*pose) if old is None else replace(old, x=pose[0], y=pose[1], yaw=pose[2]))
        return True

    def _hand_on(self, frame: str, laser: bool, now_ns: int, add: Callable[[int], None]) -> None:
        """``add`` the reading now if its frame has a mount (TF or ring) or no wait applies, else
        hold it until TF gives the mount or ``mount_wait_ns`` has passed (its wait for a pose
        starts when it is handed on)."""
        if frame in self._held:
            self._held[frame].calls.append(add)
        elif self.mount_frame(frame, laser) or self.mount_wait_ns is None or not self.use_tf or not frame:
            add(now_ns)
            return
        else:
            self._held[frame] = _Held(now_ns, laser, [add])
        if self.held > WAITING_MOST:
            self.release(now_ns, everything=True)

    def release(self, now_ns: int, everything: bool = False) -> None:
        """Hand on the held readings whose mount came, and those that waited ``mount_wait_ns``
        (the mapper then drops and counts them as unknown_frame)."""
        for frame in list(self._held):
            held = self._held[frame]
            if everything or self.mount_frame(frame, held.laser) or now_ns - held.since >= (self.mount_wait_ns or 0):
                del self._held[frame]
                for add in held.calls:
                    add(now_ns)

    @property
    def held(self) -> int:
        """Readings (messages) waiting for a TF mount."""
        return sum(len(h.calls) for h in self._held.values())

    # -- sensors ------------------------------------------------------------------------------
    def range_bytes(self, topic: str, raw: bytes, now_ns: int, log_ns: int | None = None) -> int | None:
        """A CDR sensor_msgs/Range; returns its stamp (None if it could not be decoded)."""
        fields = parse_range(raw)
        if fields is None:
            msg = self._decode(raw, RANGE)
            if msg is None:
                self.live.reject(topic, 'invalid')
                return None
            return self.range_msg(topic, msg, now_ns, log_ns)
        return self._range(topic, *fields, now_ns, log_ns)

    def range_msg(self, topic: str, msg, now_ns: int, log_ns: int | None = None) -> int:
        """A decoded sensor_msgs/Range; returns its stamp."""
        return self._range(topic, stamp_to_ns(msg.header.stamp), msg.header.frame_id, float(msg.field_of_view),
                           float(msg.min_range), float(msg.max_range), float(msg.range), now_ns, log_ns)

    def _range(self, topic: str, stamp: int, frame: str, fov: float, lo: float, hi: float, value: float, now_ns: int,
               log_ns: int | None) -> int:
        if stamp == 0 and log_ns is not None:       # a driver that never stamps: the log time stands in
            stamp = log_ns
            self.unstamped += 1

        def add(arrival: int) -> None:
            if self.live.add_range(topic, frame, stamp, value, fov, lo, hi, arrival) == 'unknown_frame':
                self._unknown(topic, frame, 'sensor ring')
        self._hand_on(frame, False, now_ns, add)
        return stamp

    def scan(self, topic: str, msg, now_ns: int, log_ns: int | None = None) -> None:
        """A decoded sensor_msgs/LaserScan."""
        stamp, frame = stamp_to_ns(msg.header.stamp), msg.header.frame_id
        if stamp == 0 and log_ns is not None:
            stamp = log_ns
        ranges = np.asarray(msg.ranges, dtype=np.float32) if not isinstance(msg.ranges, np.ndarray) else msg.ranges
        args = (topic, frame, stamp, float(msg.angle_min), float(msg.angle_increment), ranges, float(msg.range_min),
                float(msg.range_max))
        self._hand_on(frame, True, now_ns, lambda arrival: self._scan(*args, arrival, float(msg.angle_max)))

    def _scan(self, topic: str, frame: str, stamp: int, angle_min: float, increment: float, ranges: np.ndarray,
              range_min: float, range_max: float, now_ns: int, angle_max: float) -> None:
        surplus = self.live.surplus_beams
        reason = self.live.add_scan(topic, frame, stamp, angle_min, increment, ranges, range_min, range_max, now_ns,
                                    angle_max=angle_max)
        if reason == 'unknown_frame':
            self._unknown(topic, frame, 'lasers of the sensor ring')
        elif reason:
            self.warnings.warn('impossible_scan', topic, f'{topic}: a scan\'s geometry is impossible (angle_increment '
                               f'{increment}, range_min {range_min}, range_max {range_max}); its scans are dropped '
                               'and counted as dropped_invalid')
        elif self.live.surplus_beams > surplus:
            self.warnings.warn('surplus_beams', topic, f'{topic}: a scan holds {len(ranges)} ranges, more than '
                               f'angle_min..angle_max at angle_increment imply; the surplus is dropped and counted '
                               'as dropped_invalid')

    def cloud(self, topic: str, msg, now_ns: int, log_ns: int | None = None, two: bool = False) -> None:
        """A decoded sensor_msgs/PointCloud (``two``: PointCloud2) of sonar echoes (RosAria)."""
        stamp, frame = stamp_to_ns(msg.header.stamp), msg.header.frame_id.lstrip('/')
        if stamp == 0 and log_ns is not None:
            stamp = log_ns
        points = cloud2_points(msg) if two else cloud_points(msg)
        if frame and frame != self.base_frame and self.use_tf:
            mount = self.tf.mount(self.base_frame, frame)
            if mount is not None:                  # the points into the base frame (dead points stay 0)
                dead = (points == 0.0).all(axis=1)
                c, s = math.cos(mount[2]), math.sin(mount[2])
                x, y = points[:, 0].copy(), points[:, 1].copy()
                points[:, 0] = np.where(dead, 0.0, mount[0] + c * x - s * y)
                points[:, 1] = np.where(dead, 0.0, mount[1] + s * x + c * y)
            elif frame not in self._mounted:
                self._mounted.add(frame)
                self.warnings.warn('cloud_frame', frame, f'{topic}: TF has no transform {self.base_frame} -> '
                                   f'{frame}; its points are taken as in {self.base_frame}, as RosAria writes them')
        self.live.add_cloud(topic, stamp, points, now_ns)

    def _unknown(self, topic: str, frame: str, where: str) -> None:
        if not self.report_unknown:
            return
        hint = ' (an empty frame_id: give the sensor\'s topic in the ring YAML, topic: ...)' if not frame else ''
        self.warnings.warn('unknown_frame', frame, f'{topic}: frame_id "{frame}"{hint} is not in the {where} '
                           f'"{self.live.ring.source}" (nor in TF); its readings are dropped and counted')

    # -- poses --------------------------------------------------------------------------------
    def pose_bytes(self, raw: bytes, odometry: bool) -> int | None:
        """A CDR nav_msgs/Odometry (``odometry``) or PoseWithCovarianceStamped; returns its stamp
        (None if the bytes do not decode: counted as dropped_invalid_pose)."""
        fields = parse_pose(raw, odometry) if self.pose_frame else None
        if fields is not None:
            self.live.add_pose(fields[0], (fields[1], fields[2], quaternion_to_yaw(*fields[3:])))
            return fields[0]
        msg = self._decode(raw, ODOMETRY if odometry else POSE_COV)
        if msg is None:
            self.live.counters.dropped['invalid_pose'] += 1
            return None
        return self.pose_msg(msg)[0]

    def pose_msg(self, msg) -> tuple[int, tuple[float, float, float]]:
        """A decoded Odometry or PoseWithCovarianceStamped; returns its stamp and pose."""
        self.pose_frame = self.pose_frame or msg.header.frame_id
        stamp, pose = stamp_to_ns(msg.header.stamp), pose_2d(msg.pose.pose)
        self.live.add_pose(stamp, pose)
        return stamp, pose

    def tf_message(self, msg, static: bool, now_ns: int) -> list[int]:
        """A decoded tf2_msgs/TFMessage of /tf (``static`` False) or /tf_static; with pose_source
        tf, the robot poses it gives go to the mapper. Returns their stamps."""
        added = self.tf.add(msg.transforms, static=static)
        stamps = []
        if self.tf_poses is not None:      # a static transform may complete the chain: poses kept come then
            for stamp, pose in self.tf_poses.poses(added):
                self.live.add_pose(stamp, pose)
                stamps.append(stamp)
        if self._held:
            self.release(now_ns)
        return stamps

    def _decode(self, raw: bytes, type_name: str):
        if self.decode is None:
            return None
        try:
            return self.decode(raw, type_name)
        except Exception:  # noqa: BLE001 -- bytes that are not that type: counted by the caller
            return None

