"""Intake and scan assembly: readings in the ring's terms, waiting for their pose.

Range readings (one by one, or many at once from a bag), laser scans and RosAria's sonar clouds
are checked against the ring (unknown frames, REP-117 values, impossible beams: counted), then
queued until their pose comes. Scans: readings with equal stamps form one scan (one firing of the
ring), fused whole (the neighbour-safe marking needs every reading of a scan at once). Live, a
reading of stamp S waits until every Range topic heard within ``scan_hold_ns`` has delivered a
stamp >= S (each topic arrives in order, so then its scan is complete), at most ``scan_hold_ns``:
no latency while all topics flow, a silent topic costs one hold and then no longer counts.
A topic whose stamps step back beyond ``jump_back_ns`` tells the owner time went back
(``on_jump``); for a moment after, messages far ahead of the new timeline are its stragglers.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sonar_fusion_common.ring import POLAROID_FOV, POLAROID_MAX_RANGE, POLAROID_MIN_RANGE

from .counters import Counters
from .pending import PendingReadings
from .sensors import Sensors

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


class ReadingQueue:
    """Readings and laser scans waiting for their pose (see the module docstring).

    ``hold(stamp)``: keep the poses a reading queued at ``stamp`` needs; ``rehold()``: recompute
    that from what still waits; ``on_jump(stamp, newest, stream)``: time went back on a stream."""

    def __init__(self, sensors: Sensors, counters: Counters, *, beam_stride: int, laser_beam_width: float | None,
                 jump_back_ns: int, on_jump: Callable[[int, int, str], None], hold: Callable[[int], None],
                 rehold: Callable[[], None]):
        self.sensors, self.counters = sensors, counters
        self.beam_stride, self.laser_beam_width, self.jump_back_ns = beam_stride, laser_beam_width, jump_back_ns
        self.on_jump, self.hold, self.rehold = on_jump, hold, rehold
        self.pending = PendingReadings()        # Range readings (and cloud points)
        self.scans: list[PendingScan] = []
        self.topics: list[str] = []             # topic id -> name
        self._topic_id: dict[str, int] = {}
        self._newest: dict[int, int] = {}       # topic id -> its newest Range stamp
        self._heard: dict[int, int] = {}        # topic id -> when (now_ns) it last delivered
        self._scan_newest: dict[int, int] = {}  # topic id -> its newest LaserScan stamp
        self._clock = 0                         # the newest arrival time seen (ns, the caller's clock)
        self._seam: list[int] | None = None     # after a jump back: [the new timeline's newest stamp, until when]
        self.surplus_beams = 0                  # scan ranges beyond what angle_max implies (dropped as invalid)
        self.unknown_frames: set[str] = set()   # the first UNKNOWN_NAMED frame ids no mount was found for

    def note_clock(self, now_ns: int) -> None:
        """The caller's clock has reached ``now_ns``."""
        self._clock = max(self._clock, int(now_ns))

    def forget_timeline(self, stamp: int) -> None:
        """Time went back to ``stamp``: no topic's stamps are known any more, and messages far ahead
        of the new timeline are stragglers of the old one for a moment (SEAM_NS)."""
        self._seam = [stamp, self._clock + SEAM_NS]
        self._newest.clear()
        self._heard.clear()
        self._scan_newest.clear()

    def oldest_stamp(self) -> int | None:
        """The stamp of the oldest reading or scan still waiting."""
        queued = self.pending.stamps()
        stamps = [sc.stamp for sc in self.scans] + ([int(queued.min())] if len(queued) else [])
        return min(stamps) if stamps else None

    def topic_id(self, topic: str) -> int:
        """The id of a topic (names given ids in the order they come)."""
        tid = self._topic_id.get(topic)
        if tid is None:
            tid = self._topic_id[topic] = len(self.topics)
            self.topics.append(topic)
        return tid

    def straggler(self, stamp: np.ndarray) -> np.ndarray:
        """Which stamps are of the old timeline a jump back just left (see :meth:`_time_jump`):
        shortly after it, those more than the pose horizon ahead of everything since."""
        seam = self._seam
        if seam is None or self._clock >= seam[1]:
            return np.zeros(len(stamp), dtype=bool)
        old = stamp > seam[0] + self.jump_back_ns
        if not old.all():
            seam[0] = max(seam[0], int(stamp[~old].max()))
        return old

    def add_range(self, topic: str, frame_id: str, stamp_ns: int, value: float, fov: float, min_range: float,
                  max_range: float, now_ns: int) -> str | None:
        """Queue one reading; returns a drop reason if it is rejected at once (else None)."""
        self.counters.received[topic] += 1
        sensor = self.sensors.row(topic, frame_id)
        if sensor is None:
            self._unknown(frame_id)
            return self.drop(topic, 'unknown_frame')
        o_fov, o_lo, o_hi = self.sensors.overrides[sensor]
        fov = o_fov if o_fov is not None else fov
        min_range = o_lo if o_lo is not None else min_range
        max_range = o_hi if o_hi is not None else max_range
        if math.isnan(value) or not (math.isfinite(fov) and 0 < fov <= math.pi and math.isfinite(max_range)
                                     and max_range > 0 and math.isfinite(min_range) and min_range >= 0):
            return self.drop(topic, 'invalid')
        if min_range == max_range and value == -math.inf:
            # REP-117 fixed-distance ranger: -inf = an object within the fixed distance. Policy: an
            # echo just inside max_range, so the sensor model marks the band at that distance
            # (+inf, no object within it, clears the cone as any no-echo reading)
            value, min_range = math.nextafter(max_range, 0.0), 0.0
        self._wait(self.topic_id(topic), sensor, int(stamp_ns), int(now_ns), float(value), float(fov),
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
            row = self.sensors.row(topics[p // len(frames)], frames[p % len(frames)])
            if row is None:
                self._unknown(frames[p % len(frames)])
            else:
                rows[p] = row
        sensor = rows[pair]
        known = sensor >= 0
        if not known.all():
            self._drop_each(topics, topic[~known], 'unknown_frame')
        fov, lo, hi = self.sensors.beams(sensor, fov, min_range, max_range)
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
        ids = np.array([self.topic_id(name) for name in topics], dtype=np.int64)
        self._queue_many(ids[topic[use]], sensor[use], stamp[use], arrival[use], value[use], fov[use], lo[use],
                         hi[use])

    def _queue_many(self, tid: np.ndarray, sensor: np.ndarray, stamp: np.ndarray, arrival: np.ndarray,
                    value: np.ndarray, fov: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Queue readings of known sensors (topic ids ``tid``), in arrival order; where a topic's
        stamps step back beyond the pose horizon, time went back (:meth:`_time_jump`) there."""
        self._clock = max(self._clock, int(arrival.max()))
        old = self.straggler(stamp)
        if old.any():
            self.drop_many(tid[old], 'no_pose')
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
        self.on_jump(int(stamp[i]), newest, f'topic {self.topics[int(tid[i])]}')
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
        self.pending.extend(tid, sensor, stamp, arrival, value, fov, lo, hi)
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
                self.drop(topics[k], reason, n)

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
        laser = self.sensors.laser_row(topic, frame_id)
        if laser is None:
            self._unknown(frame_id)
            return self.drop(topic, 'unknown_frame', len(beams))
        width = abs(angle_increment) * self.beam_stride if self.laser_beam_width is None else self.laser_beam_width
        if not (math.isfinite(angle_min) and math.isfinite(angle_increment) and angle_increment != 0.0
                and 0.0 < width <= math.pi and math.isfinite(range_min) and math.isfinite(range_max)
                and range_max > 0.0 and range_min >= 0.0 and (angle_max is None or math.isfinite(angle_max))):
            return self.drop(topic, 'invalid', len(beams))
        if angle_max is not None:
            implied = round(abs((angle_max - angle_min) / angle_increment)) + 1
            if len(every) > implied:
                extra = len(beams) - len(every[:implied][::self.beam_stride])
                every = every[:implied]
                self.surplus_beams += extra
                self.drop(topic, 'invalid', extra)
                beams = every[::self.beam_stride]
        if len(beams) == 0:
            return None
        tid = self.topic_id(topic)
        self._clock = max(self._clock, int(now_ns))
        if self.straggler(np.array([stamp_ns])).any():
            return self.drop(topic, 'no_pose', len(beams))
        newest = self._scan_newest.get(tid)
        if newest is not None and stamp_ns < newest - self.jump_back_ns:
            self.on_jump(int(stamp_ns), newest, f'topic {topic}')
        self._scan_newest[tid] = max(int(stamp_ns), self._scan_newest.get(tid, int(stamp_ns)))
        piece = MAX_SCAN_BEAMS * self.beam_stride       # a huge scan goes in pieces (scans of their own)
        for first in range(0, len(every), piece):
            self.scans.append(PendingScan(tid, laser, int(stamp_ns), int(now_ns),
                                           float(angle_min) + first * float(angle_increment), float(angle_increment),
                                           every[first:first + piece], float(range_min), float(range_max),
                                           float(width), self.beam_stride))
        self._hold_for(int(stamp_ns))
        return None

    def _wait(self, topic: int, sensor: int, stamp: int, arrival: int, value: float, fov: float, lo: float,
              hi: float) -> None:
        """Queue a reading; the pose buffer keeps every pose it may need until it is fused."""
        self._clock = max(self._clock, arrival)
        if self.straggler(np.array([stamp])).any():
            self.drop(self.topics[topic], 'no_pose')
            return
        newest = self._newest.get(topic)
        if newest is not None and stamp < newest - self.jump_back_ns:
            self.on_jump(stamp, newest, f'topic {self.topics[topic]}')
        self.pending.append(topic, sensor, stamp, arrival, value, fov, lo, hi)
        if stamp > self._newest.get(topic, -1):
            self._newest[topic] = stamp
        self._heard[topic] = arrival
        self._hold_for(stamp)

    def _hold_for(self, stamp: int) -> None:
        """The pose buffer keeps the poses a reading (or scan) queued at ``stamp`` needs."""
        self.hold(stamp)

    def reject(self, topic: str, reason: str) -> None:
        """Count a message of ``topic`` that could not be used at all (e.g. undecodable bytes)."""
        self.counters.received[topic] += 1
        self.drop(topic, reason)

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
            self.drop(topic, 'invalid', int((~finite).sum()))
        m = self.sensors.mounts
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
        n = len(use)
        fov, lo, hi = self.sensors.beams(sensor, np.full(n, POLAROID_FOV), np.full(n, POLAROID_MIN_RANGE),
                                         np.full(n, POLAROID_MAX_RANGE))
        value = np.where(dist >= hi - CLOUD_NO_ECHO_TOLERANCE, np.inf, dist)
        self._queue_many(np.full(n, self.topic_id(topic), dtype=np.int64), sensor.astype(np.int64),
                         np.full(n, int(stamp_ns), dtype=np.int64), np.full(n, int(now_ns), dtype=np.int64), value,
                         fov, lo, hi)
        return n

    def _unknown(self, frame_id: str) -> None:
        """Note a frame id no mount is known for (the first UNKNOWN_NAMED: a flood of ids stays small)."""
        if len(self.unknown_frames) < UNKNOWN_NAMED:
            self.unknown_frames.add(frame_id)

    def drop(self, topic: str, reason: str, n: int = 1) -> str:
        """Count ``n`` readings of ``topic`` dropped for ``reason``."""
        return self.counters.drop(topic, reason, n)

    def drop_many(self, topic_ids: np.ndarray, reason: str) -> None:
        """Count readings dropped for ``reason``, by their topic ids."""
        self.counters.drop_ids(self.topics, topic_ids, reason)

    def complete_through(self, now_ns: int, hold_ns: int) -> int:
        """The newest stamp whose scan is complete: every topic heard within ``hold_ns`` (the
        scan_hold_ns in force) has delivered that stamp or a later one."""
        active = [self._newest[t] for t, heard in self._heard.items() if now_ns - heard < hold_ns]
        return min(active) if active else np.iinfo(np.int64).max

    def limit_pending(self, most: int) -> int:
        """Give up the oldest readings still waiting for a pose beyond ``most`` (counted as
        no_pose): a stream whose poses stopped must not grow memory without bound."""
        while self.scans and sum(sc.beams for sc in self.scans) > most:
            old = self.scans.pop(0)
            self.drop(self.topics[old.topic], 'no_pose', old.beams)
        extra = len(self.pending) - most
        if extra <= 0:
            self.rehold()
            return 0
        q = self.pending.arrays()
        order = np.argsort(q['stamp'], kind='stable')
        keep = np.ones(len(order), dtype=bool)
        keep[order[:extra]] = False
        self.drop_many(q['topic'][~keep], 'no_pose')
        self._retain(q, keep)
        return extra

    def _retain(self, q: dict[str, np.ndarray], keep: np.ndarray) -> None:
        """Keep the queued readings where ``keep``; the pose buffer holds on for the oldest."""
        self.pending.retain(q, keep)
        self.rehold()
