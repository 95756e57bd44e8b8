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


# -- a Pioneer 3-DX running RosAria, as its ROS 1 bags come -------------------------------------
PIONEER_FRONT = ((0.069, 0.136, 90), (0.114, 0.119, 50), (0.148, 0.078, 30), (0.166, 0.027, 10),
                 (0.166, -0.027, -10), (0.148, -0.078, -30), (0.114, -0.119, -50), (0.069, -0.136, -90))
PIONEER_MAX_RANGE = 5.0
BUMPER_MSG = 'std_msgs/Header header\nbool[] front_bumpers\nbool[] rear_bumpers\n'


@dataclass
class Corridor:
    """Two straight walls y = +-half_width from x0 to x1 (m), the left one with a doorway."""

    half_width: float = 1.2
    x0: float = -3.0
    x1: float = 26.0
    door: tuple[float, float] = (9.0, 11.0)     # a gap in the left wall (y > 0)

    def is_wall(self, x: float, wall: float) -> bool:
        """True where the wall at y = ``wall`` stands at ``x``."""
        return self.x0 <= x <= self.x1 and not (wall > 0 and self.door[0] <= x <= self.door[1])

    def first_echo(self, x: float, y: float, yaw: float, fov: float, max_range: float, rays: int = 61) -> float:
        """The nearest wall point within the cone (a real sonar's first echo), +inf beyond max_range."""
        best = math.inf
        for a in np.linspace(yaw - fov / 2, yaw + fov / 2, rays):
            s = math.sin(a)
            if abs(s) < 1e-9:
                continue
            for wall in (self.half_width, -self.half_width):
                d = (wall - y) / s
                if 0 < d < best and self.is_wall(x + d * math.cos(a), wall):
                    best = d
        return best if best < max_range else math.inf


@dataclass
class PioneerLog:
    """What the Pioneer bag holds, for the checks."""

    path: Path
    clouds: int
    dead_points: int
    trajectory: Callable[[float], tuple]
    duration: float
    corridor: Corridor


def write_pioneer_bag(out: Path, *, length: float = 20.0, speed: float = 0.5, rate: float = 10.0,
                      pose_rate: float = 20.0) -> PioneerLog:
    """A ROS 1 bag shaped like a Pioneer 3-DX's under RosAria driving ``length`` m along a corridor:
    /RosAria/sonar (sensor_msgs/PointCloud, 16 points per message in sonar order, the rear ring not
    fitted so points 8-15 are (0, 0, 0); no echo: a point at 5 m), /RosAria/sonar_pointcloud2, the
    odometry /RosAria/pose on its own clock, /tf (odom -> base_link, and base_link -> sonar re-sent
    as ROS 1's static_transform_publisher does), /rosout, a vendor type (rosaria/BumperState),
    dynamic_reconfigure's parameter updates and /RosAria/cmd_vel."""
    from rosbags.typesys import get_types_from_msg
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(BUMPER_MSG, 'rosaria/msg/BumperState'))
    ts.register(get_types_from_msg('geometry_msgs/TransformStamped[] transforms\n', 'tf2_msgs/msg/TFMessage'))
    t = ts.types
    duration = length / speed
    corridor = Corridor()
    traj = line((0.0, 0.0), (length, 0.0), duration)
    fov = math.radians(30.0)

    def stamp(ns):
        return t['builtin_interfaces/msg/Time'](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(ns, frame, seq=0):
        return t['std_msgs/msg/Header'](seq=seq, stamp=stamp(ns), frame_id=frame)

    def transform(ns, parent, child, x, y, yaw):
        q = t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        return t['geometry_msgs/msg/TransformStamped'](
            header=header(ns, parent), child_frame_id=child,
            transform=t['geometry_msgs/msg/Transform'](translation=t['geometry_msgs/msg/Vector3'](x=x, y=y, z=0.0),
                                                       rotation=q))

    records: list[tuple[int, str, str, object]] = []
    clouds = dead = 0
    for k, tk in enumerate(np.arange(0.0, duration, 1.0 / rate)):
        ns = START_NS + round(tk * 1e9) + 3_000_000           # the sonar cycle's own stamps
        x, y, yaw = traj(tk + 0.003)
        pts = []
        for mx, my, deg in PIONEER_FRONT:
            a = math.radians(deg)
            sx, sy = x + math.cos(yaw) * mx - math.sin(yaw) * my, y + math.sin(yaw) * mx + math.cos(yaw) * my
            r = corridor.first_echo(sx, sy, yaw + a, fov, PIONEER_MAX_RANGE)
            r = PIONEER_MAX_RANGE if math.isinf(r) else r
            pts.append((mx + r * math.cos(a), my + r * math.sin(a)))
        pts += [(0.0, 0.0)] * 8
        dead += 8
        clouds += 1
        points = [t['geometry_msgs/msg/Point32'](x=float(px), y=float(py), z=0.0) for px, py in pts]
        records.append((ns, '/RosAria/sonar', 'sensor_msgs/msg/PointCloud', t['sensor_msgs/msg/PointCloud'](
            header=header(ns, 'sonar', k), points=points, channels=[])))
        data = np.array([(px, py, 0.0) for px, py in pts], dtype='<f4').tobytes()
        fields = [t['sensor_msgs/msg/PointField'](name=n, offset=4 * i, datatype=7, count=1)
                  for i, n in enumerate('xyz')]
        cloud2 = t['sensor_msgs/msg/PointCloud2']
        records.append((ns, '/RosAria/sonar_pointcloud2', 'sensor_msgs/msg/PointCloud2', cloud2(
            header=header(ns, 'sonar', k), height=1, width=16, fields=fields, is_bigendian=False, point_step=12,
            row_step=12 * 16, data=np.frombuffer(data, dtype=np.uint8), is_dense=True)))
        records.append((ns, '/RosAria/bumper_state', 'rosaria/msg/BumperState', t['rosaria/msg/BumperState'](
            header=header(ns, 'base_link', k), front_bumpers=np.zeros(5, dtype=bool),
            rear_bumpers=np.zeros(5, dtype=bool))))
        if k % 10 == 0:
            records.append((ns, '/rosout', 'rosgraph_msgs/msg/Log', t['rosgraph_msgs/msg/Log'](
                header=header(ns, ''), level=2, name='/RosAria', msg=f'cycle {k}', file='RosAria.cpp',
                function='publish', line=1, topics=['/RosAria/sonar'])))
            records.append((ns, '/tf', 'tf2_msgs/msg/TFMessage', t['tf2_msgs/msg/TFMessage'](transforms=[
                transform(ns, 'base_link', 'sonar', 0.0, 0.0, 0.0)])))
    zero3 = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    for k, tp in enumerate(np.arange(0.0, duration + 0.5, 1.0 / pose_rate)):
        ns = START_NS + round(tp * 1e9)
        x, y, yaw = traj(tp)
        q = t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        pose = t['geometry_msgs/msg/Pose'](position=t['geometry_msgs/msg/Point'](x=x, y=y, z=0.0), orientation=q)
        records.append((ns, '/RosAria/pose', 'nav_msgs/msg/Odometry', t['nav_msgs/msg/Odometry'](
            header=header(ns, 'odom', k), child_frame_id='base_link',
            pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
            twist=t['geometry_msgs/msg/TwistWithCovariance'](
                twist=t['geometry_msgs/msg/Twist'](linear=zero3, angular=zero3), covariance=np.zeros(36)))))
        records.append((ns, '/tf', 'tf2_msgs/msg/TFMessage', t['tf2_msgs/msg/TFMessage'](transforms=[
            transform(ns, 'odom', 'base_link', x, y, yaw)])))
        if k % 20 == 0:
            records.append((ns, '/RosAria/cmd_vel', 'geometry_msgs/msg/Twist', t['geometry_msgs/msg/Twist'](
                linear=t['geometry_msgs/msg/Vector3'](x=speed, y=0.0, z=0.0), angular=zero3)))
    cfg = t['dynamic_reconfigure/msg/Config'](bools=[], ints=[], strs=[], doubles=[], groups=[])
    records.append((START_NS, '/RosAria/parameter_updates', 'dynamic_reconfigure/msg/Config', cfg))
    records.sort(key=lambda r: r[0])
    path = Path(out).with_suffix('.bag')
    if path.exists():
        path.unlink()
    with Writer1(path) as writer:
        conns = {}
        for ns, name, msgtype, msg in records:
            if name not in conns:
                conns[name] = writer.add_connection(name, msgtype, typestore=ts)
            writer.write(conns[name], ns, ts.serialize_ros1(msg, msgtype))
    return PioneerLog(path, clouds, dead, traj, duration, corridor)


def trajectory_cells(geometry, traj: Callable[[float], tuple], duration: float, radius: float = 0.12) -> tuple:
    """(rows, cols) of the cells whose centres lie within ``radius`` of the driven path."""
    xy = np.array([traj(v)[:2] for v in np.linspace(0.0, duration, int(duration * 20) + 1)])
    rows, cols = np.mgrid[0:geometry.height, 0:geometry.width]
    cx = geometry.origin_x + (cols + 0.5) * geometry.resolution
    cy = geometry.origin_y + (rows + 0.5) * geometry.resolution
    near = np.zeros(geometry.shape, dtype=bool)
    for x, y in xy:
        near |= (cx - x) ** 2 + (cy - y) ** 2 <= radius * radius
    return np.nonzero(near)
