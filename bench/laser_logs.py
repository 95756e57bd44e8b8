"""Long, sparse laser logs shaped like real corrected logs (issue 22), as rosbag2 MCAP.

Each log holds ``/scan`` (sensor_msgs/LaserScan, frame ``laser``, a SICK-like 80 m range_max,
a "no return" written as +inf as REP-117 says, 0.01 m range noise), ``/odom`` (nav_msgs/Odometry,
odom -> base_link, at the exact stamp of every scan and every 0.5 s in between) and
``/tf_static`` (base_link -> laser, 0.2 m ahead). A scan comes every 0.2-3 s (uniform, seeded).
Ranges are exact ray casts of a world of wall segments (:mod:`sonar_sim.segment_world`), the
world turned 4 degrees and shifted off the 0.1 m lattice (real walls do not follow a map's cells).

- building: an office floor of 26 x 26 m (rooms round a corridor ring, four core rooms,
  doorways, windows and an open entrance to the outside), 180 beams at 1 degree, 900 scans,
  2.2 % no return (seed 0: beams leaving through windows and the entrance);
- campus: 230 x 230 m of streets between 16 blocks (four open squares, the others one, two or
  four buildings with gaps between them; poles along the streets) and a broken row of buildings
  across the outer streets, a serpentine drive of about 1.9 km, 361 beams at 0.5 degree, 2,000
  scans, 25 % no return (seed 0: open directions).

Variants of the same log: ``--no-return-as nan`` writes the no-returns as NaN (what a mapper
drops); ``--grazing DEG`` makes the beams that meet a wall more than DEG from its normal return
nothing, as a real scanner's weak echo at grazing incidence does (80 degrees: 4.1 % no return in
the building, 27 % on the campus); with it, no-returns lie along walls and not only in open
directions.

The ground truth is kept beside the bag, ``<out>_truth.npz`` (walls, poses, what /scan holds):
:class:`LaserLog`. ``--scale`` shrinks the number of scans (the robot drives a prefix of the
route) for quick versions.

    python bench/laser_logs.py --shape building --out logs/building [--scale 0.05] [--seed 0]
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from sonar_sim.bag_qos import offered_qos
from sonar_sim.bag_record import ODOM, SCAN, TYPESTORE, odom_message, scan_message
from sonar_sim.laser import Laser
from sonar_sim.segment_world import cast_index, rectangle, wall

TF = 'tf2_msgs/msg/TFMessage'
START_NS = 1_650_000_000_000_000_000
LASER_FRAME = 'laser'
MOUNT = (0.2, 0.0, 0.0)            # base_link -> laser
RANGE_MAX, RANGE_MIN, RANGE_STD = 80.0, 0.05, 0.01
SCAN_GAP = (0.2, 3.0)              # seconds between scans, uniform
ODOM_PERIOD = 0.5                  # odometry between the scans' own poses
TURN_RATE = 0.6                    # rad/s, the robot turns in place at the route's corners
#: the worlds are turned and shifted in the odom frame: a real log's walls are neither along the map's
#: axes nor on its cell boundaries (walls on the 0.1 m lattice would split their end points' cells)
WORLD_TURN_DEG, WORLD_SHIFT = 4.0, (0.033, 0.047)
VERSION = 2                        # of the logs' recipe (a cache of older logs is rewritten)


@dataclass(frozen=True)
class Shape:
    """What a log looks like: its scanner and how long it drives."""

    name: str
    scans: int
    beams: int
    increment_deg: float
    speed: float                   # m/s along the route

    def laser(self) -> Laser:
        """The scanner (180 degrees ahead, beams from -90 degrees)."""
        inc = math.radians(self.increment_deg)
        return Laser(x=MOUNT[0], y=MOUNT[1], yaw=MOUNT[2], angle_min=-math.pi / 2,
                     angle_max=-math.pi / 2 + (self.beams - 1) * inc, angle_increment=inc, range_min=RANGE_MIN,
                     range_max=RANGE_MAX, range_std=RANGE_STD, frame_id=LASER_FRAME)


SHAPES = {'building': Shape('building', 900, 180, 1.0, 0.3),
          'campus': Shape('campus', 2000, 361, 0.5, 0.6)}


# -- worlds ----------------------------------------------------------------------------------
def building_world(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(segments, route) of a 26 x 26 m office floor: rooms along the outer walls (windows in
    some, an open entrance in the south), a corridor ring 2 m wide (centre line the square 6..20)
    and four core rooms; the route drives the ring and visits rooms through their doorways."""
    segs: list[np.ndarray] = []
    side_rooms = ((5.0, 10.5), (10.5, 15.5), (15.5, 21.0))      # along each side, between the corner rooms
    door = 1.0

    # each side as a frame: along (a) and across (b, 0 at the outer wall, 5 at the corridor)
    def to_xy(side: int, a: float, b: float) -> tuple[float, float]:
        return [(a, b), (26.0 - b, a), (26.0 - a, 26.0 - b), (b, 26.0 - a)][side]

    def side_wall(side: int, a0: float, b0: float, a1: float, b1: float, openings=()) -> np.ndarray:
        return wall(*to_xy(side, a0, b0), *to_xy(side, a1, b1), openings=openings)

    visits: list[list[tuple[float, float]]] = []                # detours from the ring into a room
    for side in range(4):
        windows = []
        for k, (a0, a1) in enumerate(side_rooms):
            mid = (a0 + a1) / 2
            if side == 0 and k == 1:
                windows.append((mid - 1.0, mid + 1.0))          # the entrance: an open double door
            elif rng.random() < 0.8:                            # a window, 1.2-1.8 m wide
                c, w = mid + rng.uniform(-1.0, 1.0), rng.uniform(1.2, 1.8)
                windows.append((c - w / 2, c + w / 2))
            visits.append([to_xy(side, mid, 6.0), to_xy(side, mid, 2.5), to_xy(side, mid, 6.0)])
        segs.append(side_wall(side, 0.0, 0.0, 26.0, 0.0, windows))                      # outer wall
        doors = [(mid - door / 2, mid + door / 2) for mid in ((a0 + a1) / 2 for a0, a1 in side_rooms)]
        segs.append(side_wall(side, 5.0, 5.0, 21.0, 5.0, [(d0 - 5.0, d1 - 5.0) for d0, d1 in doors]))
        for a in (5.0, 10.5, 15.5, 21.0):                                               # partitions
            openings = [(2.0, 3.0)] if a == 5.0 else []         # the corner room opens to its neighbour
            segs.append(side_wall(side, a, 0.0, a, 5.0, openings))
        # the core's wall on this side (the square 7..19), a doorway into each of its two rooms
        segs.append(side_wall(side, 7.0, 7.0, 19.0, 7.0, [(2.5, 3.5), (8.5, 9.5)]))
        visits.append([to_xy(side, 10.0, 6.0), to_xy(side, 10.0, 10.0), to_xy(side, 10.0, 6.0)])
    segs += [wall(13.0, 7.0, 13.0, 19.0), wall(7.0, 13.0, 19.0, 13.0)]                 # core partitions
    ring = [(6.0, 6.0), (20.0, 6.0), (20.0, 20.0), (6.0, 20.0)]
    route: list[tuple[float, float]] = [ring[0]]
    for _ in range(12):                                         # laps; each visits some rooms on its way
        for side in range(4):
            a, b = np.array(ring[side]), np.array(ring[(side + 1) % 4])
            stops = [v for v in visits if rng.random() < 0.35 and _on_leg(v[0], a, b)]
            stops.sort(key=lambda v: float(np.hypot(*(np.array(v[0]) - a))))
            for v in stops:
                route += v
            route.append(tuple(b))
    return np.vstack(segs), np.array(route)


def _on_leg(p: tuple[float, float], a: np.ndarray, b: np.ndarray) -> bool:
    """True when p lies on the segment a-b (the route's straight legs)."""
    ab, ap = b - a, np.array(p) - a
    return abs(ab[0] * ap[1] - ab[1] * ap[0]) < 1e-9 and 0.0 < float(ab @ ap) < float(ab @ ab)


def campus_world(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(segments, route) of a 230 x 230 m campus: streets 10 m wide at 55 m spacing between 16
    blocks of 45 m; four blocks are open squares (a kiosk or nothing), the others hold one, two
    or four buildings with gaps between them; poles along the streets; across the outer streets a
    row of buildings with wide gaps, then nothing. The route is a serpentine along the east-west
    streets, then back along the north-south ones."""
    segs: list[np.ndarray] = []
    pitch, street, inset = 55.0, 10.0, 3.0
    squares = set(rng.choice(16, 4, replace=False).tolist())    # four open squares
    for i in range(4):
        for j in range(4):
            x0, y0 = i * pitch + street + inset, j * pitch + street + inset
            x1, y1 = x0 + pitch - street - 2 * inset, y0 + pitch - street - 2 * inset
            kind = 'square' if 4 * i + j in squares else rng.choice(['one', 'two', 'four'], p=[0.35, 0.4, 0.25])
            if kind == 'square':
                if rng.random() < 0.5:
                    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
                    segs.append(rectangle(cx - 2.0, cy - 2.0, cx + 2.0, cy + 2.0))
                continue
            xs, ys = [(x0, x1)], [(y0, y1)]
            if kind in ('two', 'four'):
                gap, cut = rng.uniform(5.0, 10.0), rng.uniform(0.35, 0.65)
                split = [(x0, x0 + cut * (x1 - x0) - gap / 2), (x0 + cut * (x1 - x0) + gap / 2, x1)]
                if kind == 'four' or rng.random() < 0.5:
                    xs = split
                if kind == 'four' or xs is not split:
                    gap, cut = rng.uniform(5.0, 10.0), rng.uniform(0.35, 0.65)
                    ys = [(y0, y0 + cut * (y1 - y0) - gap / 2), (y0 + cut * (y1 - y0) + gap / 2, y1)]
            for a0, a1 in xs:
                for b0, b1 in ys:
                    segs.append(rectangle(a0, b0, a1, b1))
    # across the outer streets, the neighbours: a row of buildings 15 m deep with gaps between them
    outer = 4 * pitch + street
    for side in range(4):
        a = rng.uniform(-10.0, 5.0)
        while a < outer + 10.0:
            length, gap = rng.uniform(15.0, 40.0), rng.uniform(20.0, 55.0)
            b0, b1 = -inset - 15.0, -inset                      # across: outside the street at 0
            box = [(a, b0, a + length, b1), (outer - b1, a, outer - b0, a + length),
                   (a, outer - b1, a + length, outer - b0), (b0, a, b1, a + length)][side]
            segs.append(rectangle(*box))
            a += length + gap
    for k in range(5):                                          # poles (0.3 m) along the streets
        c = k * pitch + street / 2
        for s in np.arange(8.0, 4 * pitch + street - 8.0, 12.0):
            for x, y in ((s, c + 3.5), (c + 3.5, s)):
                if rng.random() < 0.25:
                    segs.append(rectangle(x - 0.15, y - 0.15, x + 0.15, y + 0.15))
    lo, hi = street / 2, 4 * pitch + street / 2                 # street centre lines 5 .. 225
    route: list[tuple[float, float]] = []
    for k in range(5):                                          # east-west serpentine, south to north
        y = k * pitch + street / 2
        route += [(lo, y), (hi, y)] if k % 2 == 0 else [(hi, y), (lo, y)]
    for n, k in enumerate((3, 2, 1)):                           # back along three north-south streets
        x = k * pitch + street / 2
        route += [(x, hi), (x, lo)] if n % 2 == 0 else [(x, lo), (x, hi)]
    return np.vstack(segs), np.array(route)


WORLDS = {'building': building_world, 'campus': campus_world}


def placed(points: np.ndarray) -> np.ndarray:
    """(K, 2) points of a world as drawn, turned by WORLD_TURN_DEG and shifted by WORLD_SHIFT."""
    a = math.radians(WORLD_TURN_DEG)
    c, s = math.cos(a), math.sin(a)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([c * p[:, 0] - s * p[:, 1] + WORLD_SHIFT[0], s * p[:, 0] + c * p[:, 1] + WORLD_SHIFT[1]])


# -- trajectories ----------------------------------------------------------------------------
def route_knots(route: np.ndarray, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """(times (K,), poses (K, 3)) of driving the waypoints at ``speed``, heading along each leg,
    turning in place at TURN_RATE at each corner (yaw unwrapped, so it interpolates)."""
    times, poses = [0.0], []
    legs = np.diff(route, axis=0)
    yaw = np.unwrap(np.arctan2(legs[:, 1], legs[:, 0]))
    t = 0.0
    poses.append((route[0, 0], route[0, 1], yaw[0]))
    for k, (dx, dy) in enumerate(legs):
        if k:                                                   # turn in place at the corner
            t += abs(yaw[k] - yaw[k - 1]) / TURN_RATE
            times.append(t)
            poses.append((route[k, 0], route[k, 1], yaw[k]))
        t += math.hypot(dx, dy) / speed
        times.append(t)
        poses.append((route[k + 1, 0], route[k + 1, 1], yaw[k]))
    return np.array(times), np.array(poses)


def poses_at(knots: tuple[np.ndarray, np.ndarray], t: np.ndarray) -> np.ndarray:
    """(len(t), 3) poses at times t (s), yaw wrapped to (-pi, pi]."""
    times, poses = knots
    out = np.stack([np.interp(t, times, poses[:, i]) for i in range(3)], axis=1)
    out[:, 2] = np.arctan2(np.sin(out[:, 2]), np.cos(out[:, 2]))
    return out


# -- the log ---------------------------------------------------------------------------------
@dataclass
class LaserLog:
    """What a laser log holds, for the checks: scans with their poses, odometry, the walls."""

    shape: str
    stamps_ns: np.ndarray          # (N,) int64, each scan's stamp
    poses: np.ndarray              # (N, 3) base_link in odom at each scan
    ranges: np.ndarray             # (N, B) float32 as /scan holds them (+inf: no return)
    mount: np.ndarray              # (3,) laser in base_link
    angle_min: float
    angle_increment: float
    range_max: float
    odom_stamps_ns: np.ndarray     # (K,) int64
    odom_poses: np.ndarray         # (K, 3) the driven path
    segments: np.ndarray           # (M, 4) walls (empty when unknown)
    seed: int = 0
    scale: float = 1.0
    no_return_as: str = 'inf'      # how /scan writes a no-return: inf (REP-117) or nan (dropped by a mapper)
    grazing_deg: float = 0.0       # > 0: a beam meeting a wall farther than this from its normal returns nothing
    version: int = VERSION

    @property
    def angles(self) -> np.ndarray:
        """(B,) each beam's angle in the laser frame."""
        return self.angle_min + np.arange(self.ranges.shape[1]) * self.angle_increment

    @property
    def sensor_poses(self) -> np.ndarray:
        """(N, 3) the laser in odom at each scan."""
        c, s = np.cos(self.poses[:, 2]), np.sin(self.poses[:, 2])
        mx, my, myaw = self.mount
        return np.stack([self.poses[:, 0] + c * mx - s * my, self.poses[:, 1] + s * mx + c * my,
                         self.poses[:, 2] + myaw], axis=1)

    @property
    def beams(self) -> int:
        """Laser beams in the log."""
        return int(self.ranges.size)

    @property
    def no_return(self) -> float:
        """Fraction of beams with no return (+inf, or NaN in a log that writes them so)."""
        return float((np.isposinf(self.ranges) | np.isnan(self.ranges)).mean())

    @property
    def path_length(self) -> float:
        """Metres driven (along the odometry)."""
        return float(np.hypot(*np.diff(self.odom_poses[:, :2], axis=0).T).sum())

    def save(self, path: Path) -> Path:
        """Write as .npz."""
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in self.__dict__.items()})
        return path

    @classmethod
    def load(cls, path: Path) -> LaserLog:
        """Read an .npz written by :meth:`save`."""
        with np.load(path) as z:
            d = {k: z[k] for k in z.files}
        for kind, keys in ((str, ('shape', 'no_return_as')), (int, ('seed', 'version')),
                           (float, ('angle_min', 'angle_increment', 'range_max', 'scale', 'grazing_deg'))):
            for k in keys:
                if k in d:                 # an older file lacks the newer fields: their defaults
                    d[k] = kind(d[k])
        return cls(**d)


def truth_path(bag: Path) -> Path:
    """Where the ground truth of the bag ``bag`` is kept."""
    return Path(bag).parent / f'{Path(bag).name}_truth.npz'


def make_log(shape: str, *, seed: int = 0, scale: float = 1.0, no_return_as: str = 'inf',
             grazing_deg: float = 0.0) -> LaserLog:
    """Draw the world, the drive and the scans of a log (nothing written). ``no_return_as`` nan
    writes the no-returns as NaN (the same log, its no-returns dropped by a mapper).
    ``grazing_deg`` > 0: a beam meeting a wall more than this from the wall's normal returns
    nothing (a real scanner's echo is too weak at grazing incidence; default off: every beam
    that meets a wall within range_max returns)."""
    if no_return_as not in ('inf', 'nan'):
        raise ValueError(f'no_return_as must be inf or nan, got "{no_return_as}"')
    if shape not in SHAPES:
        raise ValueError(f'shape must be one of {", ".join(SHAPES)}, got "{shape}"')
    if not scale > 0:
        raise ValueError(f'scale must be > 0, got {scale}')
    spec = SHAPES[shape]
    rng = np.random.default_rng([seed, list(SHAPES).index(shape)])
    segments, route = WORLDS[shape](rng)
    segments, route = placed(segments).reshape(-1, 4), placed(route)
    knots = route_knots(route, spec.speed)
    n = max(2, round(spec.scans * scale))
    t_scan = 0.5 + np.concatenate([[0.0], np.cumsum(rng.uniform(*SCAN_GAP, n - 1))])
    if t_scan[-1] > knots[0][-1]:
        raise ValueError(f'the {shape} route is too short for {n} scans')
    to_ns = np.vectorize(lambda t: START_NS + round(t * 1e9), otypes=[np.int64])
    stamps = to_ns(t_scan)
    t_odom = np.arange(0.0, t_scan[-1] + ODOM_PERIOD, ODOM_PERIOD)
    odom_ns = np.union1d(to_ns(t_odom), stamps)
    odom_poses = poses_at(knots, (odom_ns - START_NS) / 1e9)
    poses = odom_poses[np.searchsorted(odom_ns, stamps)]     # the very poses /odom gives at those stamps
    laser = spec.laser()
    log = LaserLog(shape=shape, stamps_ns=stamps, poses=poses, ranges=np.zeros((n, laser.beams), np.float32),
                   mount=np.array(MOUNT), angle_min=laser.angle_min, angle_increment=laser.angle_increment,
                   range_max=RANGE_MAX, odom_stamps_ns=odom_ns, odom_poses=odom_poses, segments=segments,
                   seed=seed, scale=scale, no_return_as=no_return_as, grazing_deg=grazing_deg)
    sensor = log.sensor_poses
    theta = sensor[:, 2:3] + log.angles[None, :]
    theta = theta.ravel()
    dist, which = cast_index(segments, np.repeat(sensor[:, 0], laser.beams), np.repeat(sensor[:, 1], laser.beams),
                             theta, RANGE_MAX)
    if grazing_deg > 0:                                       # the same log, its grazing beams lost
        hit = np.flatnonzero(which >= 0)
        e = segments[which[hit], 2:] - segments[which[hit], :2]
        # |sin| of the angle between beam and wall = |cos| of the angle from the wall's normal
        cos_normal = np.abs(e[:, 0] * np.sin(theta[hit]) - e[:, 1] * np.cos(theta[hit])) / np.hypot(e[:, 0], e[:, 1])
        dist[hit[cos_normal < math.cos(math.radians(grazing_deg))]] = np.inf
    dist = dist.reshape(n, laser.beams)
    dist = dist + rng.normal(0.0, RANGE_STD, dist.shape)      # inf stays inf
    ranges = dist.astype(np.float32)
    ranges[dist >= RANGE_MAX] = np.inf if no_return_as == 'inf' else np.nan
    log.ranges = ranges
    return log


def write_bag(log: LaserLog, out: Path) -> Path:
    """Write the log as a rosbag2 MCAP directory and its truth beside it. An existing bag there is
    replaced; any other existing file or folder is refused (ValueError), not deleted."""
    out = Path(out)
    if out.exists():
        if not (out.is_dir() and (out / 'metadata.yaml').is_file()
                and all(p.name == 'metadata.yaml' or p.suffix == '.mcap' for p in out.iterdir())):
            raise ValueError(f'{out} exists and is not a rosbag2 MCAP bag: not replaced')
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    laser = SHAPES[log.shape].laser()
    t = TYPESTORE.types
    stream = offered_qos(reliable=True, transient_local=False, depth=1000)
    latched = offered_qos(reliable=True, transient_local=True, depth=1)
    q = t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(MOUNT[2] / 2), w=math.cos(MOUNT[2] / 2))
    mount = t['geometry_msgs/msg/TransformStamped'](
        header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=START_NS // 10 ** 9, nanosec=0),
                                        frame_id='base_link'),
        child_frame_id=LASER_FRAME,
        transform=t['geometry_msgs/msg/Transform'](
            translation=t['geometry_msgs/msg/Vector3'](x=MOUNT[0], y=MOUNT[1], z=0.0), rotation=q))
    records: list[tuple[int, int, str, bytes]] = []     # (log time, order, topic, message)
    for ns, pose in zip(log.odom_stamps_ns, log.odom_poses, strict=True):
        records.append((int(ns), 0, '/odom', TYPESTORE.serialize_cdr(odom_message(pose, int(ns)), ODOM)))
    for ns, ranges in zip(log.stamps_ns, log.ranges, strict=True):
        records.append((int(ns), 1, '/scan', TYPESTORE.serialize_cdr(scan_message(ranges, int(ns), laser), SCAN)))
    records.sort(key=lambda r: (r[0], r[1]))
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        tf = writer.add_connection('/tf_static', TF, typestore=TYPESTORE, offered_qos_profiles=[latched])
        conns = {name: writer.add_connection(name, kind, typestore=TYPESTORE, offered_qos_profiles=[stream])
                 for name, kind in (('/odom', ODOM), ('/scan', SCAN))}
        writer.write(tf, START_NS, TYPESTORE.serialize_cdr(t[TF](transforms=[mount]), TF))
        for ns, _, name, data in records:
            writer.write(conns[name], ns, data)
    log.save(truth_path(out))
    return out


def ensure_log(shape: str, out: Path, *, seed: int = 0, scale: float = 1.0, no_return_as: str = 'inf',
               grazing_deg: float = 0.0) -> tuple[Path, LaserLog]:
    """The bag and truth at ``out``, written unless a log of the same recipe is already there."""
    out = Path(out)
    truth = truth_path(out)
    if out.is_dir() and truth.exists():
        try:
            log = LaserLog.load(truth)
        except (OSError, ValueError, KeyError, TypeError):
            log = None
        want = (shape, seed, scale, no_return_as, grazing_deg, VERSION)
        if log is not None and (log.shape, log.seed, log.scale, log.no_return_as, log.grazing_deg,
                                log.version) == want:
            return out, log
    log = make_log(shape, seed=seed, scale=scale, no_return_as=no_return_as, grazing_deg=grazing_deg)
    return write_bag(log, out), log


def log_from_bag(bag: Path, mount: tuple[float, float, float], shape: str = 'bag') -> LaserLog:
    """The scans and odometry of a bag with /scan and /odom (a pose at every scan's exact stamp),
    the laser at ``mount`` on base_link; no walls. For bags this module did not write."""
    from rosbags.highlevel import AnyReader
    scans: list[tuple[int, np.ndarray]] = []
    odom: dict[int, tuple[float, float, float]] = {}
    first = None
    with AnyReader([Path(bag)], default_typestore=TYPESTORE) as reader:
        conns = [c for c in reader.connections if c.topic in ('/scan', '/odom')]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            if conn.topic == '/scan':
                first = first or msg
                scans.append((ns, np.asarray(msg.ranges, dtype=np.float32)))
            else:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                odom[ns] = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
    if first is None:
        raise ValueError(f'{bag}: no /scan messages')
    missing = [ns for ns, _ in scans if ns not in odom]
    if missing:
        raise ValueError(f'{bag}: {len(missing)} scans have no pose at their stamp')
    stamps = np.array([ns for ns, _ in scans], dtype=np.int64)
    odom_ns = np.array(sorted(odom), dtype=np.int64)
    return LaserLog(shape=shape, stamps_ns=stamps, poses=np.array([odom[ns] for ns in stamps.tolist()]),
                    ranges=np.stack([r for _, r in scans]), mount=np.array(mount, dtype=float),
                    angle_min=float(first.angle_min), angle_increment=float(first.angle_increment),
                    range_max=float(first.range_max), odom_stamps_ns=odom_ns,
                    odom_poses=np.array([odom[ns] for ns in odom_ns.tolist()]), segments=np.zeros((0, 4)))


def describe(log: LaserLog) -> str:
    """One line: what the log holds."""
    n, b = log.ranges.shape
    gaps = np.diff(log.stamps_ns) / 1e9
    xy = log.odom_poses[:, :2]
    span = xy.max(axis=0) - xy.min(axis=0)
    world = log.segments.reshape(-1, 2)
    extent = world.max(axis=0) - world.min(axis=0) if len(world) else (math.nan, math.nan)
    return (f'{log.shape}: {n} scans of {b} beams ({log.beams:,} beams), {100 * log.no_return:.1f} % no return '
            f'(as {log.no_return_as}), '
            f'a scan every {gaps.min():.2f}-{gaps.max():.2f} s (mean {gaps.mean():.2f} s), '
            f'{len(log.odom_stamps_ns)} odometry poses, {log.path_length:,.0f} m driven over '
            f'{span[0]:.0f} x {span[1]:.0f} m, walls {extent[0]:.0f} x {extent[1]:.0f} m ({len(log.segments)} '
            f'segments)')


def main(argv: list[str] | None = None) -> int:
    """Write one log (bag + truth)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--shape', choices=sorted(SHAPES), required=True)
    parser.add_argument('--out', type=Path, required=True, help='bag directory to write')
    parser.add_argument('--scale', type=float, default=1.0, help='fraction of the full log\'s scans')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--no-return-as', choices=('inf', 'nan'), default='inf',
                        help='how a no-return is written (default inf, as REP-117 says)')
    parser.add_argument('--grazing', type=float, default=0.0, metavar='DEG',
                        help='beams meeting a wall farther than DEG from its normal return nothing (default 0: off)')
    args = parser.parse_args(argv)
    try:
        log = make_log(args.shape, seed=args.seed, scale=args.scale, no_return_as=args.no_return_as,
                       grazing_deg=args.grazing)
        path = write_bag(log, args.out)
    except (ValueError, OSError) as exc:
        parser.exit(2, f'laser_logs: {exc}\n')
    print(f'wrote {path} and {truth_path(path).name}: {describe(log)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
