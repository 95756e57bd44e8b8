"""The mapper's live state without ROS: pending readings, poses, the grid, evidence and counters.

``fusion_mapper_node`` feeds it messages; tests and tools can drive it directly.
Scans: readings with equal stamps form one scan (one firing of the ring), fused whole (the
neighbour-safe marking needs every reading of a scan at once). Live, a reading of stamp S waits
until every Range topic heard within ``scan_hold_ns`` has delivered a stamp >= S (each topic
arrives in order, so then its scan is complete), at most ``scan_hold_ns``: no latency while all
topics flow, a silent topic costs one hold and then no longer counts. Offline
(``scan_hold_ns=None``) the newest stamp's readings wait for the next batch or the end.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS, cells, snap_to_lattice
from sonar_fusion_common.geometry import GridGeometry, compose_pairs
from sonar_fusion_common.mapio import UNKNOWN, probability_to_occupancy
from sonar_fusion_common.readings import Kind, Readings
from sonar_fusion_common.ring import POLAROID_FOV, POLAROID_MAX_RANGE, POLAROID_MIN_RANGE, Mount, SensorRing

from .counters import Counters, add_by_topic
from .footprint import FootprintTrail, capsule_cells
from .grids import FusionGrid, make_grid
from .growth import Growth, misses
from .laser import cut, fuse_beams, laser_model, scan_readings
from .pending import PendingReadings
from .pose_buffer import OK, TOO_OLD, WAIT, FixedPose, PoseBuffer
from .rule_switch import KeptReadings
from .sensor_model import SonarModel

POSE_HORIZON_NS = 60_000_000_000   # poses kept behind the newest: readings of a backlog this long still get theirs
JUMP_BACK_NS = 10_000_000_000      # stamps stepping back more than this: time jumped back (a loop, a restart)
SEAM_NS = 2_000_000_000            # after a jump back, messages of the old timeline are stragglers this long
UNKNOWN_NAMED = 100                # unknown frame ids kept to name (the counters count them all)
MAX_SCAN_BEAMS = 16384             # a scan with more beams is fused in pieces of this many (scans of their own)
CLOUD_NO_ECHO_TOLERANCE = 0.005   # m: a cloud point this close to a sonar's max_range is its no-echo point


@dataclass(frozen=True, eq=False)
class PendingScan:
    """A laser scan waiting for its pose: the beams kept (after the stride) and their geometry."""

    topic: int
    laser: int                 # row of the ring's laser mounts
    stamp: int
    arrival: int
    angle_min: float
    angle_increment: float     # between the beams of the message
    ranges: np.ndarray         # every beam of the message
    range_min: float
    range_max: float
    width: float
    stride: int

    @property
    def beams(self) -> int:
        """How many beams are readings (every stride-th)."""
        return -(-len(self.ranges) // self.stride)


class LiveMapper:
    """Readings in, map out.

    ``extent``: ``auto`` grows the grid in whole chunks whenever a reading's cone reaches beyond
    it (evidence kept exactly, origin on the resolution's lattice), up to ``max_cells``;
    ``fixed`` keeps ``geometry``. Beams reaching off the map are clipped and counted.
    ``pose_timeout_ns``: how long (by ``now_ns``) a reading waits for a pose at or after its
    stamp; None waits until the end of the stream (``process(flush=True)``), as offline replay
    does. ``fixed_pose``: a stationary rig's (x, y, yaw); pose messages are then ignored.
    """

    def __init__(self, geometry: GridGeometry, ring: SensorRing, *, rule: str = 'bayes',
                 model: SonarModel | None = None, dombi_lambda: float = 4.0, neighbour_safe: bool = True,
                 pose_timeout_ns: int | None = 500_000_000, scan_hold_ns: int | None = 500_000_000,
                 pose_horizon_ns: int = POSE_HORIZON_NS, keep_evidence: bool = True, extent: str = 'auto',
                 max_cells: int = DEFAULT_MAX_CELLS, fixed_pose: tuple[float, float, float] | None = None,
                 max_kept_readings: int | None = None, laser: SonarModel | None = None,
                 beam_stride: int = 1, laser_beam_width: float | None = None,
                 footprint_radius: float | None = None):
        self.growth = Growth(extent, max_cells)
        if extent == 'auto':
            geometry = snap_to_lattice(geometry)
        if cells(geometry) > max_cells:
            raise ValueError(f'a {geometry.width} x {geometry.height} grid has more than max_cells = {max_cells} cells')
        self.ring = ring
        self.model = model if model is not None else SonarModel()
        self.laser_model = laser if laser is not None else laser_model()
        if beam_stride < 1:
            raise ValueError(f'beam_stride must be >= 1, got {beam_stride}')
        if laser_beam_width is not None and not (math.isfinite(laser_beam_width) and 0 < laser_beam_width <= math.pi):
            raise ValueError(f'laser_beam_width must be in (0, pi] rad, got {laser_beam_width}')
        self.beam_stride = int(beam_stride)
        self.laser_beam_width = laser_beam_width
        self.neighbour_safe = neighbour_safe
        self.pose_timeout_ns = pose_timeout_ns
        self.scan_hold_ns = scan_hold_ns
        self.pose_horizon_ns = int(pose_horizon_ns)     # poses kept this far behind the newest
        self.jump_back_ns = min(JUMP_BACK_NS, self.pose_horizon_ns)   # stamps going back more: time jumped back
        # footprint clearing (None: off): capsules swept by the poses, fused by process()
        self.footprint = None if footprint_radius is None else FootprintTrail(footprint_radius, geometry.resolution / 2)
        self._sweeps: list[np.ndarray] = []
        self.notes: list[str] = []              # lines for the owner's log (time jumps), taken by take_notes()
        self._clock = 0                         # the newest arrival time seen (ns, the caller's clock)
        self._seam: list[int] | None = None     # after a jump back: [the new timeline's newest stamp, until when]
        self._newest: dict[int, int] = {}       # topic id -> its newest Range stamp
        self._scan_newest: dict[int, int] = {}  # topic id -> its newest LaserScan stamp
        self.surplus_beams = 0                  # scan ranges beyond what angle_max implies (dropped as invalid)
        self._heard: dict[int, int] = {}        # topic id -> when (now_ns) it last delivered
        self.keep_evidence = keep_evidence
        self.poses: PoseBuffer | FixedPose = PoseBuffer(pose_horizon_ns) if fixed_pose is None else FixedPose(
            fixed_pose)
        self.counters = Counters()
        self._set_ring(ring)
        self._queue = PendingReadings()
        self._topics: list[str] = []            # topic id -> name
        self._topic_id: dict[str, int] = {}
        self.kept = KeptReadings(max_kept_readings)      # fused batches kept to re-fuse on a rule change
        self.latest: dict[bool, Readings] = {}           # the last fused batch, sonar (False) and laser (True)
        self._scans: list[PendingScan] = []
        self.unknown_frames: set[str] = set()    # the first UNKNOWN_NAMED frame ids no mount was found for
        self.grid: FusionGrid = make_grid(rule, geometry, self.model, dombi_lambda=dombi_lambda,
                                          neighbour_safe=neighbour_safe)
        self.version = 0

    @property
    def extent(self) -> str:
        """``auto`` (the map grows) or ``fixed``."""
        return self.growth.extent

    @property
    def max_cells(self) -> int:
        """The largest map an ``auto`` extent grows to."""
        return self.growth.max_cells

    @property
    def limit_reached(self) -> bool:
        """True once max_cells stopped the map's growth."""
        return self.growth.limit_reached

    @property
    def geometry(self) -> GridGeometry:
        """The grid's current geometry (it changes as an ``auto`` map grows)."""
        return self.grid.geometry

    def set_mount(self, frame_id: str, mount: Mount) -> None:
        """Add or move a sensor (e.g. from TF); readings still queued are composed with the new mount."""
        mounts = dict(self.ring.mounts)
        mounts[frame_id] = mount
        self._set_ring(SensorRing(mounts=mounts, robot_radius=self.ring.robot_radius, source=self.ring.source,
                                  topics=self.ring.topics, lasers=self.ring.lasers))
        self.unknown_frames.discard(frame_id)

    def set_laser_mount(self, frame_id: str, mount: Mount) -> None:
        """Add or move a laser scanner (e.g. from TF)."""
        lasers = dict(self.ring.lasers)
        lasers[frame_id] = mount
        self._set_ring(SensorRing(mounts=self.ring.mounts, robot_radius=self.ring.robot_radius,
                                  source=self.ring.source, topics=self.ring.topics, lasers=lasers))
        self.unknown_frames.discard(frame_id)

    def _set_ring(self, ring: SensorRing) -> None:
        self.ring = ring
        self._index = ring.index()
        self._mounts = ring.mount_array()
        self._overrides = [(m.fov, m.min_range, m.max_range) for m in ring.mounts.values()]
        self._override_array = np.array([[np.nan if v is None else v for v in o] for o in self._overrides],
                                        dtype=np.float64).reshape(-1, 3)
        self._laser_index = ring.index(lasers=True)
        self._laser_mounts = ring.mount_array(lasers=True)

    def _sensor(self, topic: str, frame_id: str, index: dict[str, int] | None = None) -> int | None:
        """The ring's row for a message (of ``index``, the sonars' by default): by frame_id (with or
        without a leading '/'), else by topic."""
        index = self._index if index is None else index
        sensor = index.get(frame_id)
        if sensor is None:
            sensor = index.get(frame_id.lstrip('/'))
        if sensor is None and topic in self.ring.topics:
            sensor = index.get(self.ring.topics[topic])
        return sensor

    def _topic(self, topic: str) -> int:
        tid = self._topic_id.get(topic)
        if tid is None:
            tid = self._topic_id[topic] = len(self._topics)
            self._topics.append(topic)
        return tid

    @property
    def rule(self) -> str:
        """The fusion rule in use."""
        return self.grid.rule

    def add_pose(self, stamp_ns: int, pose: tuple[float, float, float]) -> bool:
        """Store a robot pose; a non-finite (e.g. a zero quaternion's) or out-of-order pose is
        counted and ignored. Poses that jumped far ahead of the stream and are contradicted by the
        next pose are taken out again (``dropped_future_pose``, see :meth:`PoseBuffer.add`)."""
        if isinstance(self.poses, FixedPose):
            return False                    # a stationary rig: pose messages are not used
        if not all(math.isfinite(v) for v in pose):
            self.counters.dropped['invalid_pose'] += 1
            return False
        if self._straggler(np.array([stamp_ns])).any():
            self.counters.dropped['out_of_order_pose'] += 1     # of the timeline a jump back left
            return False
        newest = self.poses.newest_ns
        if newest is not None and stamp_ns < newest - self.jump_back_ns and not self.poses.inside_jump(stamp_ns):
            self._time_jump(int(stamp_ns), newest, 'the poses')
        ok, withdrawn = self.poses.add(stamp_ns, pose)
        if withdrawn:
            self.counters.dropped['future_pose'] += withdrawn
            self.counters.poses -= withdrawn
        if ok:
            self.counters.poses += 1
            self._sweep(np.array([pose[0]]), np.array([pose[1]]))
            return True
        self.counters.dropped['out_of_order_pose'] += 1
        return False

    def _sweep(self, x: np.ndarray, y: np.ndarray) -> None:
        """Footprint clearing: the capsules these poses (in order) sweep, fused by process()."""
        if self.footprint is not None:
            segments = self.footprint.segments(x, y)
            if len(segments):
                self._sweeps.append(segments)

    def _time_jump(self, stamp: int, newest: int, stream: str) -> None:
        """Time went back beyond the pose horizon (a looped bag, a restarted driver, a reset
        simulator) on one stream: it is the first message of the new timeline (any other stream's
        first new message would have been found first), so every pose and waiting reading is of
        the old one. Waiting readings are fused where their pose came, else given up
        (dropped_no_pose); the poses are forgotten; the map is kept, and fusing goes on."""
        # what still comes of the old timeline shortly after (the mapper takes its streams in turn, so
        # some of their last messages come after another stream's first new ones) is given up
        self._seam = [stamp, self._clock + SEAM_NS]
        before = self.counters.dropped['no_pose']
        self._process_ranges(0, flush=True)
        self._process_scans(0, flush=True)
        dropped = self.counters.dropped['no_pose'] - before
        cleared = self.poses.drop_after(np.iinfo(np.int64).min)
        self._newest.clear()
        self._heard.clear()
        self._scan_newest.clear()
        if self.footprint is not None:
            self.footprint.reset()
        self._hold()
        if cleared or (dropped and isinstance(self.poses, FixedPose)):
            self.counters.time_jumps_back += 1
            self.notes.append(f'time went back {(newest - stamp) / 1e9:.1f} s on {stream} (a looped bag or a '
                              f'restarted driver?): {cleared} poses of the old timeline forgotten, {dropped} '
                              'readings still waiting for one given up (dropped_no_pose); the map is kept')

    def _straggler(self, stamp: np.ndarray) -> np.ndarray:
        """Which stamps are of the old timeline a jump back just left (see :meth:`_time_jump`):
        shortly after it, those more than the pose horizon ahead of everything since."""
        seam = self._seam
        if seam is None or self._clock >= seam[1]:
            return np.zeros(len(stamp), dtype=bool)
        old = stamp > seam[0] + self.jump_back_ns
        if not old.all():
            seam[0] = max(seam[0], int(stamp[~old].max()))
        return old

    def take_notes(self) -> list[str]:
        """The lines noted for the owner's log since the last call."""
        notes, self.notes = self.notes, []
        return notes

    def add_range(self, topic: str, frame_id: str, stamp_ns: int, value: float, fov: float, min_range: float,
                  max_range: float, now_ns: int) -> str | None:
        """Queue one reading; returns a drop reason if it is rejected at once (else None)."""
        self.counters.received[topic] += 1
        sensor = self._sensor(topic, frame_id)
        if sensor is None:
            self._unknown(frame_id)
            return self._drop(topic, 'unknown_frame')
        o_fov, o_lo, o_hi = self._overrides[sensor]
        fov = o_fov if o_fov is not None else fov
        min_range = o_lo if o_lo is not None else min_range
        max_range = o_hi if o_hi is not None else max_range
        if math.isnan(value) or not (math.isfinite(fov) and 0 < fov <= math.pi and math.isfinite(max_range)
                                     and max_range > 0 and math.isfinite(min_range) and min_range >= 0):
            return self._drop(topic, 'invalid')
        if min_range == max_range and value == -math.inf:
            # REP-117 fixed-distance ranger: -inf = an object within the fixed distance. Policy: an
            # echo just inside max_range, so the sensor model marks the band at that distance
            # (+inf, no object within it, clears the cone as any no-echo reading)
            value, min_range = math.nextafter(max_range, 0.0), 0.0
        self._wait(self._topic(topic), sensor, int(stamp_ns), int(now_ns), float(value), float(fov),
                   float(min_range), float(max_range))
        return None

    def add_ranges(self, topics: list[str], topic: np.ndarray, frames: list[str], frame: np.ndarray,
                   stamp: np.ndarray, value: np.ndarray, fov: np.ndarray, min_range: np.ndarray,
                   max_range: np.ndarray, arrival: np.ndarray) -> None:
        """Queue many readings at once, each exactly as :meth:`add_range` would: ``topic``
        indexes ``topics`` and ``frame`` indexes ``frames`` (the frame_ids); the rest are
        per-reading columns, in arrival order."""
        n = len(stamp)
        if n == 0:
            return
        for k, name in enumerate(topics):
            self.counters.received[name] += int(np.count_nonzero(topic == k))
        # the ring's row of each (topic, frame) pair, as add_range looks it up
        pair = topic * len(frames) + frame
        pairs = np.unique(pair)
        rows = np.full(len(topics) * len(frames), -1, dtype=np.int64)
        for p in pairs.tolist():
            row = self._sensor(topics[p // len(frames)], frames[p % len(frames)])
            if row is None:
                self._unknown(frames[p % len(frames)])
            else:
                rows[p] = row
        sensor = rows[pair]
        known = sensor >= 0
        if not known.all():
            self._drop_each(topics, topic[~known], 'unknown_frame')
        over = self._override_array[sensor]
        fov = np.where(np.isnan(over[:, 0]), fov, over[:, 0])
        lo = np.where(np.isnan(over[:, 1]), min_range, over[:, 1])
        hi = np.where(np.isnan(over[:, 2]), max_range, over[:, 2])
        value = np.asarray(value, dtype=np.float64)
        valid = ~np.isnan(value) & np.isfinite(fov) & (fov > 0) & (fov <= math.pi) & np.isfinite(hi) & (hi > 0) & \
            np.isfinite(lo) & (lo >= 0)
        if not (valid | ~known).all():
            self._drop_each(topics, topic[known & ~valid], 'invalid')
        fixed = valid & (lo == hi) & (value == -math.inf)        # REP-117 fixed-distance ranger (add_range)
        value = np.where(fixed, np.nextafter(hi, 0.0), value)
        lo = np.where(fixed, 0.0, lo)
        use = known & valid
        if not use.any():
            return
        ids = np.array([self._topic(name) for name in topics], dtype=np.int64)
        self._queue_many(ids[topic[use]], sensor[use], stamp[use], arrival[use], value[use], fov[use], lo[use],
                         hi[use])

    def _queue_many(self, tid: np.ndarray, sensor: np.ndarray, stamp: np.ndarray, arrival: np.ndarray,
                    value: np.ndarray, fov: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Queue readings of known sensors (topic ids ``tid``), in arrival order; where a topic's
        stamps step back beyond the pose horizon, time went back (:meth:`_time_jump`) there."""
        self._clock = max(self._clock, int(arrival.max()))
        old = self._straggler(stamp)
        if old.any():
            self._drop_many(tid[old], 'no_pose')
            tid, sensor, stamp, arrival, value, fov, lo, hi = (c[~old] for c in
                                                               (tid, sensor, stamp, arrival, value, fov, lo, hi))
            if not len(tid):
                return
        cols = (tid, sensor, stamp, arrival, value, fov, lo, hi)
        jump = self._first_step_back(tid, stamp)
        if jump is None:
            self._enqueue(*cols)
            return
        i, newest = jump
        if i > 0:
            self._enqueue(*(c[:i] for c in cols))
        self._time_jump(int(stamp[i]), newest, f'topic {self._topics[int(tid[i])]}')
        self._queue_many(*(c[i:] for c in cols))

    def _first_step_back(self, tid: np.ndarray, stamp: np.ndarray) -> tuple[int, int] | None:
        """(index, that topic's newest stamp before it) of the first reading whose stamp is more
        than the pose horizon older than an earlier one of its topic; None if there is none."""
        first: tuple[int, int] | None = None
        for k in np.unique(tid).tolist():
            mine = np.flatnonzero(tid == k)
            own = stamp[mine]
            prev = np.empty_like(own)
            prev[0] = self._newest.get(k, own[0])
            prev[1:] = np.maximum(np.maximum.accumulate(own)[:-1], prev[0])
            back = np.flatnonzero(own < prev - self.jump_back_ns)
            if len(back) and (first is None or mine[back[0]] < first[0]):
                first = (int(mine[back[0]]), int(prev[back[0]]))
        return first

    def _enqueue(self, tid: np.ndarray, sensor: np.ndarray, stamp: np.ndarray, arrival: np.ndarray,
                 value: np.ndarray, fov: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        self._queue.extend(tid, sensor, stamp, arrival, value, fov, lo, hi)
        for k in np.unique(tid).tolist():
            mine = tid == k
            newest = int(stamp[mine].max())
            if newest > self._newest.get(k, -1):
                self._newest[k] = newest
            self._heard[k] = int(arrival[mine][-1])
        self._hold_for(int(stamp.min()))

    def _drop_each(self, topics: list[str], topic: np.ndarray, reason: str) -> None:
        """Count drops of readings by their index into ``topics``."""
        for k, n in enumerate(np.bincount(topic, minlength=len(topics)).tolist()):
            if n:
                self._drop(topics[k], reason, n)

    def add_poses(self, stamps: np.ndarray, poses: np.ndarray) -> None:
        """Store many poses (n, 3) in order, each exactly as :meth:`add_pose` would."""
        if isinstance(self.poses, PoseBuffer) and self.poses.extend(stamps, poses):
            self.counters.poses += len(stamps)
            self._sweep(poses[:, 0], poses[:, 1])
            return
        for stamp, pose in zip(stamps.tolist(), poses.tolist(), strict=True):
            self.add_pose(stamp, tuple(pose))

    def add_scan(self, topic: str, frame_id: str, stamp_ns: int, angle_min: float, angle_increment: float,
                 ranges: np.ndarray, range_min: float, range_max: float, now_ns: int,
                 angle_max: float | None = None) -> str | None:
        """Queue a laser scan (sensor_msgs/LaserScan's fields); every ``beam_stride``-th beam is a
        reading, counted per topic like a Range. Ranges beyond the count ``angle_max`` implies are
        dropped as invalid (``surplus_beams`` says how many, for a warning). Returns a drop reason
        if the whole scan is rejected at once (unknown frame, impossible geometry), else None."""
        every = np.asarray(ranges, dtype=np.float64).ravel()
        beams = every[::self.beam_stride]
        self.counters.received[topic] += len(beams)
        laser = self._laser_row(topic, frame_id)
        if laser is None:
            self._unknown(frame_id)
            return self._drop(topic, 'unknown_frame', len(beams))
        width = abs(angle_increment) * self.beam_stride if self.laser_beam_width is None else self.laser_beam_width
        if not (math.isfinite(angle_min) and math.isfinite(angle_increment) and angle_increment != 0.0
                and 0.0 < width <= math.pi and math.isfinite(range_min) and math.isfinite(range_max)
                and range_max > 0.0 and range_min >= 0.0 and (angle_max is None or math.isfinite(angle_max))):
            return self._drop(topic, 'invalid', len(beams))
        if angle_max is not None:
            implied = round(abs((angle_max - angle_min) / angle_increment)) + 1
            if len(every) > implied:
                extra = len(beams) - len(every[:implied][::self.beam_stride])
                every = every[:implied]
                self.surplus_beams += extra
                self._drop(topic, 'invalid', extra)
                beams = every[::self.beam_stride]
        if len(beams) == 0:
            return None
        tid = self._topic(topic)
        self._clock = max(self._clock, int(now_ns))
        if self._straggler(np.array([stamp_ns])).any():
            return self._drop(topic, 'no_pose', len(beams))
        newest = self._scan_newest.get(tid)
        if newest is not None and stamp_ns < newest - self.jump_back_ns:
            self._time_jump(int(stamp_ns), newest, f'topic {topic}')
        self._scan_newest[tid] = max(int(stamp_ns), self._scan_newest.get(tid, int(stamp_ns)))
        piece = MAX_SCAN_BEAMS * self.beam_stride       # a huge scan goes in pieces (scans of their own)
        for first in range(0, len(every), piece):
            self._scans.append(PendingScan(tid, laser, int(stamp_ns), int(now_ns),
                                           float(angle_min) + first * float(angle_increment), float(angle_increment),
                                           every[first:first + piece], float(range_min), float(range_max),
                                           float(width), self.beam_stride))
        self._hold_for(int(stamp_ns))
        return None

    def _laser_row(self, topic: str, frame_id: str) -> int | None:
        """The ring's laser row for a scan; a frame the ring lists as a sensor is taken as a laser
        (the message type decides)."""
        laser = self._sensor(topic, frame_id, self._laser_index)
        if laser is None:
            sonar = self._sensor(topic, frame_id)
            if sonar is not None:
                frame, mount = list(self.ring.mounts.items())[sonar]
                self.set_laser_mount(frame, Mount(mount.x, mount.y, mount.yaw))
                laser = self._sensor(topic, frame_id, self._laser_index)
        return laser

    def _wait(self, topic: int, sensor: int, stamp: int, arrival: int, value: float, fov: float, lo: float,
              hi: float) -> None:
        """Queue a reading; the pose buffer keeps every pose it may need until it is fused."""
        self._clock = max(self._clock, arrival)
        if self._straggler(np.array([stamp])).any():
            self._drop(self._topics[topic], 'no_pose')
            return
        newest = self._newest.get(topic)
        if newest is not None and stamp < newest - self.jump_back_ns:
            self._time_jump(stamp, newest, f'topic {self._topics[topic]}')
        self._queue.append(topic, sensor, stamp, arrival, value, fov, lo, hi)
        if stamp > self._newest.get(topic, -1):
            self._newest[topic] = stamp
        self._heard[topic] = arrival
        self._hold_for(stamp)

    def _hold_for(self, stamp: int) -> None:
        """The pose buffer keeps the poses a reading (or scan) queued at ``stamp`` needs."""
        hold = self.poses.hold_ns
        if hold is None or stamp < hold:
            self.poses.hold_ns = stamp

    def reject(self, topic: str, reason: str) -> None:
        """Count a message of ``topic`` that could not be used at all (e.g. undecodable bytes)."""
        self.counters.received[topic] += 1
        self._drop(topic, reason)

    def add_cloud(self, topic: str, stamp_ns: int, points: np.ndarray, now_ns: int) -> int:
        """Queue the echoes of a RosAria-style sonar cloud: end points (n, 2 or 3) in the base frame.

        A cloud with one point per sonar of the ring is in sonar order (RosAria publishes sonar i
        as point i); any other cloud's points go each to the sonar whose axis points closest to it
        (bearing from the sonar's mount). A point at exactly (0, 0, 0) is no reading (a sonar that
        is not fitted or not fired): counted as ``dead_points``, never fused. A reading's range is
        the point's distance from its sonar; a point at the sonar's max_range (within 5 mm: the
        float32 of a driver's "no echo" point) or beyond is that sonar's no-echo reading. Beam
        geometry comes from the ring YAML (Polaroid defaults where it says nothing). Returns the
        number of readings queued.
        """
        pts = np.asarray(points, dtype=np.float64)
        pts = pts.reshape(-1, pts.shape[-1] if pts.ndim > 1 else 2)
        if len(pts) == 0:
            return 0
        self.counters.received[topic] += len(pts)
        dead = (pts == 0.0).all(axis=1)
        finite = np.isfinite(pts[:, :2]).all(axis=1)
        self.counters.dead_points += int(dead.sum())
        if (~finite).any():
            self._drop(topic, 'invalid', int((~finite).sum()))
        m = self._mounts
        use = np.flatnonzero(finite & ~dead)
        if len(pts) == len(m):
            sensor = use                                   # sonar order
        else:
            dx = pts[use, None, 0] - m[None, :, 0]
            dy = pts[use, None, 1] - m[None, :, 1]
            sensor = np.argmin(np.abs(np.remainder(np.arctan2(dy, dx) - m[None, :, 2] + np.pi, 2 * np.pi) - np.pi),
                               axis=1)
        if not len(use):
            return 0
        dist = np.hypot(pts[use, 0] - m[sensor, 0], pts[use, 1] - m[sensor, 1])
        over = self._override_array[sensor]
        fov = np.where(np.isnan(over[:, 0]), POLAROID_FOV, over[:, 0])
        lo = np.where(np.isnan(over[:, 1]), POLAROID_MIN_RANGE, over[:, 1])
        hi = np.where(np.isnan(over[:, 2]), POLAROID_MAX_RANGE, over[:, 2])
        value = np.where(dist >= hi - CLOUD_NO_ECHO_TOLERANCE, np.inf, dist)
        n = len(use)
        self._queue_many(np.full(n, self._topic(topic), dtype=np.int64), sensor.astype(np.int64),
                         np.full(n, int(stamp_ns), dtype=np.int64), np.full(n, int(now_ns), dtype=np.int64), value,
                         fov, lo, hi)
        return n

    def _unknown(self, frame_id: str) -> None:
        """Note a frame id no mount is known for (the first UNKNOWN_NAMED: a flood of ids stays small)."""
        if len(self.unknown_frames) < UNKNOWN_NAMED:
            self.unknown_frames.add(frame_id)

    def _drop(self, topic: str, reason: str, n: int = 1) -> str:
        return self.counters.drop(topic, reason, n)

    def _drop_many(self, topic_ids: np.ndarray, reason: str) -> None:
        self.counters.drop_ids(self._topics, topic_ids, reason)

    def process(self, now_ns: int, flush: bool = False, laser_budget: int | None = None) -> int:
        """Fuse every pending reading (and laser scan) whose pose is known; drop those that waited
        too long.

        ``flush`` fuses held-back scans at once and gives up on readings still without a pose
        (end of a stream). ``laser_budget``: fuse at most about this many laser beams now (the
        oldest scans first), the rest at the next call (a node stays responsive under huge scans).
        Returns the number of readings (laser beams included) fused.
        """
        self._clock = max(self._clock, int(now_ns))
        done = self._process_ranges(now_ns, flush) + self._process_scans(now_ns, flush, laser_budget)
        self._process_sweeps()
        self._hold()
        return done

    def _process_sweeps(self, chunk: int = 4096) -> None:
        """Footprint clearing: one visit for every cell of every capsule the poses swept."""
        if not self._sweeps:
            return
        assert self.footprint is not None  # sweeps come only with a footprint
        segments = np.concatenate(self._sweeps)
        self._sweeps = []
        xmin, xmax, ymin, ymax = self.footprint.boxes(segments)
        self.growth.make_room(self.grid, xmin, xmax, ymin, ymax, self.counters)
        on = np.flatnonzero(~misses(self.geometry, xmin, xmax, ymin, ymax))
        for k in range(0, len(on), chunk):
            self.grid.visit(capsule_cells(self.geometry, segments[on[k:k + chunk]], self.footprint.radius))
        self.version += 1

    def _process_ranges(self, now_ns: int, flush: bool) -> int:
        if not len(self._queue):
            return 0
        q = self._queue.arrays()
        codes, poses = self.poses.lookup_many(q['stamp'])
        ok = codes == OK
        waited = now_ns - q['arrival']
        held = np.zeros_like(ok)
        hold_ns = self.scan_hold_ns
        if not flush:
            if hold_ns is None:
                held = ok & (q['stamp'] == q['stamp'].max())      # offline: its scan may go on in the next batch
            elif hold_ns > 0:
                held = ok & (q['stamp'] > self._complete_through(now_ns, hold_ns)) & (waited < hold_ns)
        ready = ok & ~held
        wait = codes == WAIT
        expired = wait & (flush or (self.pose_timeout_ns is not None and waited >= self.pose_timeout_ns))
        self._drop_many(q['topic'][codes == TOO_OLD], 'stale_pose')
        self._drop_many(q['topic'][expired], 'no_pose')
        self._queue.retain(q, held | (wait & ~expired))
        if not ready.any():
            return 0
        idx = np.flatnonzero(ready)
        idx = idx[np.lexsort((q['sensor'][idx], q['stamp'][idx]))]
        self._fuse_batch(self._to_readings(q, poses, idx), q['topic'][idx], laser=False)
        return len(idx)

    def _complete_through(self, now_ns: int, hold_ns: int) -> int:
        """The newest stamp whose scan is complete: every topic heard within ``hold_ns`` (the
        scan_hold_ns in force) has delivered that stamp or a later one."""
        active = [self._newest[t] for t, heard in self._heard.items() if now_ns - heard < hold_ns]
        return min(active) if active else np.iinfo(np.int64).max

    def _process_scans(self, now_ns: int, flush: bool, budget: int | None = None) -> int:
        """Fuse the laser scans whose pose is known in one call of the kernel: all of them, or the
        oldest up to ``budget`` beams (at least one scan; the others wait for the next call)."""
        if not self._scans:
            return 0
        stamps = np.array([sc.stamp for sc in self._scans], dtype=np.int64)
        codes, poses = self.poses.lookup_many(stamps)
        waited = now_ns - np.array([sc.arrival for sc in self._scans], dtype=np.int64)
        expired = (codes == WAIT) & (flush or (self.pose_timeout_ns is not None and waited >= self.pose_timeout_ns))
        ready, keep = [], []
        for sc, code, gone in zip(self._scans, codes.tolist(), expired.tolist(), strict=True):
            if code == TOO_OLD or gone:
                self._drop(self._topics[sc.topic], 'stale_pose' if code == TOO_OLD else 'no_pose', sc.beams)
            elif code == OK:
                ready.append(sc)
            else:
                keep.append(sc)
        ok = np.flatnonzero(codes == OK)
        self._scans = keep
        if not ready:
            return 0
        order = np.argsort(stamps[ok], kind='stable')
        ready = [ready[i] for i in order]
        if budget is not None and not flush:
            beams = np.cumsum([sc.beams for sc in ready])
            take = max(1, int(np.searchsorted(beams, budget, side='right')))
            self._scans = ready[take:] + self._scans          # ready, fused by a later call
            ready, order = ready[:take], order[:take]
        sensor = compose_pairs(poses[ok][order], self._laser_mounts[[sc.laser for sc in ready]])
        batches = [scan_readings(sensor[i], sc.angle_min, sc.angle_increment, sc.ranges[None, :], sc.range_min,
                                 sc.range_max, beam_width=sc.width, stride=sc.stride) for i, sc in enumerate(ready)]
        readings = Readings.concatenate(batches)
        topics = np.concatenate([np.full(sc.beams, sc.topic, dtype=np.int64) for sc in ready])
        self._fuse_batch(cut(readings, self.laser_model), topics, laser=True)
        return len(readings)

    def _fuse_batch(self, readings: Readings, topic_ids: np.ndarray, laser: bool) -> None:
        """Grow the map for, fuse and count one batch of readings (sonar or laser)."""
        self.latest[laser] = readings            # for views of the latest cones and beams
        kinds = readings.kinds()
        changes = self.growth.fit(self.grid, readings, kinds, self.laser_model if laser else self.model,
                                  self.counters)
        stats = self._fuse_into(self.grid, readings, laser)
        c = self.counters
        c.no_echo += int((changes & (kinds == Kind.NO_ECHO)).sum())
        c.too_close += stats.too_close
        c.no_echo_ignored += stats.no_echo_skipped
        c.off_map += int(((kinds == Kind.ECHO) | (kinds == Kind.NO_ECHO)).sum()) - stats.no_echo_skipped - \
            int(changes.sum())
        self._drop_many(topic_ids[kinds == Kind.INVALID], 'invalid')
        add_by_topic(c.fused, self._topics, topic_ids[changes])
        if self.keep_evidence:
            self.kept.keep(readings, laser)
        self.version += 1

    def _fuse_into(self, grid: FusionGrid, readings: Readings, laser: bool):
        """Fuse a batch into ``grid`` with its sensor's model."""
        return fuse_beams(grid, readings, self.laser_model) if laser else grid.fuse(readings)

    def limit_pending(self, most: int) -> int:
        """Give up the oldest readings still waiting for a pose beyond ``most`` (counted as
        no_pose): a stream whose poses stopped must not grow memory without bound."""
        while self._scans and sum(sc.beams for sc in self._scans) > most:
            old = self._scans.pop(0)
            self._drop(self._topics[old.topic], 'no_pose', old.beams)
        extra = len(self._queue) - most
        if extra <= 0:
            self._hold()
            return 0
        q = self._queue.arrays()
        order = np.argsort(q['stamp'], kind='stable')
        keep = np.ones(len(order), dtype=bool)
        keep[order[:extra]] = False
        self._drop_many(q['topic'][~keep], 'no_pose')
        self._retain(q, keep)
        return extra

    def _retain(self, q: dict[str, np.ndarray], keep: np.ndarray) -> None:
        """Keep the queued readings where ``keep``; the pose buffer holds on for the oldest."""
        self._queue.retain(q, keep)
        self._hold()

    def _hold(self) -> None:
        """The pose buffer keeps every pose that a waiting reading or scan may still need."""
        queued = self._queue.stamps()
        stamps = [sc.stamp for sc in self._scans] + ([int(queued.min())] if len(queued) else [])
        self.poses.hold_ns = min(stamps) if stamps else None

    def _to_readings(self, q: dict[str, np.ndarray], poses: np.ndarray, idx: np.ndarray) -> Readings:
        """The readings at ``idx`` (sorted by stamp, then sensor) in the map frame."""
        world = compose_pairs(poses[idx], self._mounts[q['sensor'][idx]])   # the simulator's own composition
        # readings with one stamp are one scan; idx is sorted by stamp, so ids never decrease
        _, scans = np.unique(q['stamp'][idx], return_inverse=True)
        return Readings.build(world[:, 0], world[:, 1], world[:, 2], q['value'][idx], q['fov'][idx],
                              q['min_range'][idx], q['max_range'][idx], scans)

    def start_rule(self, rule: str, dombi_lambda: float) -> None:
        """Begin a switch of rule (or lambda): the kept evidence is re-fused into a new grid by
        :meth:`refuse_step`, a little at a time, while the current grid goes on serving and
        fusing; ValueError if the rule or lambda is invalid. A second call restarts the switch."""
        self.kept.start(make_grid(rule, self.geometry, self.model, dombi_lambda=dombi_lambda,
                                  neighbour_safe=self.neighbour_safe))

    @property
    def changing(self) -> bool:
        """True while a rule switch is being re-fused."""
        return self.kept.change is not None

    def refuse_step(self, seconds: float = math.inf) -> bool:
        """Re-fuse kept batches into the pending rule's grid for about ``seconds`` (at least one
        batch); when every kept batch is in it, it becomes the grid (version bumped): True then."""
        grid = self.kept.step(seconds, self.geometry, self._fuse_into)
        if grid is None:
            return False
        grid.visits[...] = self.grid.visits      # footprint visits are the same for every rule
        self.grid = grid
        self.version += 1
        return True

    def reset(self) -> None:
        """Forget every reading fused so far (poses and counters stay); a pending rule switch
        starts from nothing too."""
        self.grid.reset()
        self.kept.reset()
        self.version += 1

    @property
    def kept_readings(self) -> int:
        """Fused readings kept to re-fuse on a rule change."""
        return self.kept.readings

    @property
    def forgotten_readings(self) -> int:
        """Fused readings no longer kept (max_kept_readings, or restored from a checkpoint)."""
        return self.kept.forgotten

    @property
    def switch_missing(self) -> int:
        """Fused readings the last rule switch's grid lacks (they were no longer kept)."""
        return self.kept.switch_missing

    def occupancy(self) -> np.ndarray:
        """The map as OccupancyGrid values: 0..100, -1 for cells no reading has touched."""
        return probability_to_occupancy(self.grid.map(), ~self.grid.seen())

    def ignorance(self) -> np.ndarray | None:
        """Dempster-Shafer's m_I as 0..100 (-1 unseen), None for the other rules."""
        if not hasattr(self.grid, 'ignorance'):
            return None
        values = probability_to_occupancy(self.grid.ignorance())
        values[~self.grid.seen()] = UNKNOWN
        return values

    def kept_sonar(self) -> list[Readings]:
        """The sonar batches fused so far (kept for re-fusion), oldest first."""
        return [b for b, laser in self.kept.batches if not laser]
