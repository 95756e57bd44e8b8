"""Synthetic logs shaped like real robots' (not our simulator's): slow scans, odometry on its own
clock, gaps, late poses, TF instead of a ring file, ROS 1 bags, stationary rigs.

The world is a set of round posts; ranges are exact ray/circle intersections along each sonar's
axis (+inf when nothing is within max_range), so every reading's value is known.
"""
from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ROS2 = get_typestore(Stores.ROS2_JAZZY)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
RANGE, ODOM, TF = 'sensor_msgs/msg/Range', 'nav_msgs/msg/Odometry', 'tf2_msgs/msg/TFMessage'
START_NS = 1_650_000_000_000_000_000
FOV, MIN_RANGE, MAX_RANGE = math.radians(20.0), 0.17, 5.0


@dataclass(frozen=True)
class Sensor:
    """One range sensor: frame, mount in the base frame, beam."""

    frame_id: str
    x: float
    y: float
    yaw: float
    fov: float = FOV
    min_range: float = MIN_RANGE
    max_range: float = MAX_RANGE


#: The issue's robot: 8 sonars at its centre, 20 degree beams, 0.17-5 m.
CENTRE_RING = tuple(Sensor(f'us_{i}', 0.0, 0.0, i * math.pi / 4) for i in range(8))


def line(a: tuple[float, float], b: tuple[float, float], duration: float) -> Callable[[float], tuple]:
    """A trajectory driving from a to b in ``duration`` seconds, heading along the line."""
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])

    def pose(t: float) -> tuple[float, float, float]:
        w = min(max(t / duration, 0.0), 1.0)
        return a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), yaw
    return pose


def posts_along(traj: Callable[[float], tuple], duration: float, n: int = 40, offset: float = 1.5,
                radius: float = 0.2) -> np.ndarray:
    """(n, 3) x, y, radius of posts beside the trajectory, alternating left and right."""
    out = []
    for i in range(n):
        x, y, yaw = traj(duration * (i + 0.5) / n)
        side = offset if i % 2 == 0 else -offset
        out.append((x - side * math.sin(yaw), y + side * math.cos(yaw), radius))
    return np.array(out)


def axis_range(x: float, y: float, yaw: float, posts: np.ndarray, max_range: float) -> float:
    """Distance along the ray to the nearest post, +inf if none is within max_range."""
    if len(posts) == 0:
        return math.inf
    dx, dy = posts[:, 0] - x, posts[:, 1] - y
    along = dx * math.cos(yaw) + dy * math.sin(yaw)
    across2 = dx * dx + dy * dy - along * along
    r2 = posts[:, 2] ** 2
    hit = (along > 0) & (across2 <= r2)
    if not hit.any():
        return math.inf
    d = float((along[hit] - np.sqrt(r2[hit] - across2[hit])).min())
    return d if d < max_range else math.inf


def compose(pose, sensor: Sensor) -> tuple[float, float, float]:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[0] + c * sensor.x - s * sensor.y, pose[1] + s * sensor.x + c * sensor.y, pose[2] + sensor.yaw


@dataclass
class Log:
    """What a log holds, for the checks."""

    path: Path
    readings: int
    ring_yaml: Path
    scan_times: np.ndarray
    poses: list[tuple[int, tuple[float, float, float]]] = field(default_factory=list)


def write_ring(path: Path, sensors: Sequence[Sensor]) -> Path:
    """A ring YAML for the mapper (``sensor_ring`` / ``--ring``)."""
    path.write_text(yaml.safe_dump({'sensors': [
        {'frame_id': s.frame_id, 'x': s.x, 'y': s.y, 'yaw': s.yaw} for s in sensors]}))
    return path


def write_log(out: Path, scan_times: Sequence[float], pose_times: Sequence[float],
              traj: Callable[[float], tuple], *, sensors: Sequence[Sensor] = CENTRE_RING,
              posts: np.ndarray | None = None, pose_delay: float = 0.0, odom: bool = True, tf: bool = False,
              ros1: bool = False, values: Callable[[int, int], float] | None = None,
              topic: Callable[[int], str] = lambda i: f'/sonar/range_{i}', stamp_ranges: bool = True,
              ros1_chunk_bytes: int | None = None, ros1_compression: str | None = None) -> Log:
    """Write a bag (rosbag2 MCAP, or ROS 1 with ``ros1``) with one Range topic per sensor.

    Readings of scan k are stamped and logged at ``scan_times[k]``; poses are stamped at
    ``pose_times`` and logged ``pose_delay`` seconds later. ``tf`` writes /tf_static mounts and
    /tf odom -> base_link poses (no Odometry unless ``odom``). ``values(k, i)`` overrides the
    traced range of sensor i in scan k. ``stamp_ranges`` False leaves the Range stamps 0 (a
    driver without a clock). ``ros1_chunk_bytes`` and ``ros1_compression`` (bz2, lz4) set a ROS 1
    bag's chunks.
    """
    out = Path(out)
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    posts = np.zeros((0, 3)) if posts is None else posts
    ts = ROS1 if ros1 else ROS2
    t = ts.types
    records: list[tuple[int, str, object]] = []

    def stamp(ns):
        return t['builtin_interfaces/msg/Time'](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(ns, frame):
        if ros1:
            return t['std_msgs/msg/Header'](seq=0, stamp=stamp(ns), frame_id=frame)
        return t['std_msgs/msg/Header'](stamp=stamp(ns), frame_id=frame)

    def quat(yaw):
        return t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def transform(ns, parent, child, x, y, yaw):
        return t['geometry_msgs/msg/TransformStamped'](
            header=header(ns, parent), child_frame_id=child,
            transform=t['geometry_msgs/msg/Transform'](translation=t['geometry_msgs/msg/Vector3'](x=x, y=y, z=0.0),
                                                       rotation=quat(yaw)))

    n = 0
    for k, ts_k in enumerate(scan_times):
        ns = START_NS + round(ts_k * 1e9)
        pose = traj(ts_k)
        for i, s in enumerate(sensors):
            value = values(k, i) if values else axis_range(*compose(pose, s), posts, s.max_range)
            fields = dict(header=header(ns if stamp_ranges else 0, s.frame_id), radiation_type=0, field_of_view=s.fov,
                          min_range=s.min_range, max_range=s.max_range, range=value)
            if not ros1:
                fields['variance'] = 0.0
            records.append((ns, topic(i), t[RANGE](**fields)))
            n += 1
    poses = []
    for tp in pose_times:
        ns = START_NS + round(tp * 1e9)
        pose = traj(tp)
        poses.append((ns, pose))
        log_ns = ns + round(pose_delay * 1e9)
        if odom:
            p = t['geometry_msgs/msg/Pose'](position=t['geometry_msgs/msg/Point'](x=pose[0], y=pose[1], z=0.0),
                                            orientation=quat(pose[2]))
            zero3 = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
            records.append((log_ns, '/odom', t[ODOM](
                header=header(ns, 'odom'), child_frame_id='base_link',
                pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=p, covariance=np.zeros(36)),
                twist=t['geometry_msgs/msg/TwistWithCovariance'](
                    twist=t['geometry_msgs/msg/Twist'](linear=zero3, angular=zero3), covariance=np.zeros(36)))))
        if tf:
            records.append((log_ns, '/tf', t[TF](transforms=[
                transform(ns, 'odom', 'base_footprint', pose[0], pose[1], pose[2])])))
    if tf:
        # base_footprint -> base_link -> sonar_ring -> each sensor: a chain, as real URDFs have
        statics = [transform(START_NS, 'base_footprint', 'base_link', 0.0, 0.0, 0.0),
                   transform(START_NS, 'base_link', 'sonar_ring', 0.0, 0.0, 0.0)]
        statics += [transform(START_NS, 'sonar_ring', s.frame_id, s.x, s.y, s.yaw) for s in sensors]
        records.insert(0, (START_NS, '/tf_static', t[TF](transforms=statics)))
    records.sort(key=lambda r: r[0])
    types = {'/odom': ODOM, '/tf': TF, '/tf_static': TF}
    if ros1:
        path = out.with_suffix('.bag')
        writer1 = Writer1(path)
        if ros1_chunk_bytes is not None:
            writer1.chunk_threshold = ros1_chunk_bytes
        if ros1_compression is not None:
            writer1.set_compression(Writer1.CompressionFormat[ros1_compression.upper()])
        with writer1 as writer:
            conns = {}
            for ns, name, msg in records:
                msgtype = types.get(name, RANGE)
                if name not in conns:
                    conns[name] = writer.add_connection(name, msgtype, typestore=ROS1,
                                                        latching=1 if name == '/tf_static' else None)
                writer.write(conns[name], ns, ROS1.serialize_ros1(msg, msgtype))
    else:
        path = out
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {}
            for ns, name, msg in records:
                msgtype = types.get(name, RANGE)
                if name not in conns:
                    conns[name] = writer.add_connection(name, msgtype, typestore=ROS2)
                writer.write(conns[name], ns, ROS2.serialize_cdr(msg, msgtype))
    ring_yaml = write_ring(out.parent / f'{out.name}_ring.yaml', sensors)
    return Log(path, n, ring_yaml, np.asarray(scan_times), poses)
