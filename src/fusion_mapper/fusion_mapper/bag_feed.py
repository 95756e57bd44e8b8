"""A bag's messages into the mapper's :class:`~fusion_mapper.intake.Intake`, one at a time or a
block of MCAP messages at once (the same result), in batches of what is ready: a batch closes
after BATCH readings (a laser scan counts its beams over BEAMS_PER_READING), however far apart
in bag time they are (readings wait for their pose as long as the bag goes on; the pose buffer
keeps what they need)."""
from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sonar_fusion_common.geometry import quaternions_to_yaw

from .bag_replay import BagStream, typestore
from .intake import CLOUD, CLOUD2, ODOMETRY, RANGE, SCAN, Intake
from .live import LiveMapper
from .mcap_bulk import Block, parse_poses, parse_ranges

BATCH = 65536                   # readings (Range readings, laser beams, cloud points) handed to the grid at once
#: laser beams that count as one reading in a batch (a batch holds up to 262,144 beams): a ray
#: costs a fraction of a cone, and larger batches grow the map in fewer steps. Measured on the
#: campus log (bench/laser_logs.py): the map grew 2 times, not 7; peak RSS 372 MB for Bayes (354 at
#: 1 beam a reading, 435 at 8, 488 at 16) and 507 MB for Dempster-Shafer (538 at 1); the
#: simulator's dense laser bag 249 MB (191 at 1)
BEAMS_PER_READING = 4
MAX_PENDING = 1_000_000         # readings waiting for a pose at once (memory bound)
TF_TYPES = ('tf2_msgs/msg/TFMessage', 'tf/msg/tfMessage')   # ROS 2 and ROS 1 (tf's old type) /tf messages


@dataclass
class Topics:
    """The bag's topics the mapper reads, by what they carry."""

    ranges: list[str]
    scans: list[str] = field(default_factory=list)
    clouds: list[str] = field(default_factory=list)
    clouds2: list[str] = field(default_factory=list)
    pose: str | None = None
    tf: str | None = None             # /tf, read in the main pass for pose_source tf

    def wanted(self) -> set[str]:
        """Every topic of the main pass."""
        out = {*self.ranges, *self.scans, *self.clouds, *self.clouds2}
        return out | {t for t in (self.pose, self.tf) if t}


def decode(raw: bytes, msgtype: str):
    """CDR bytes decoded by rosbags' Jazzy types (an Intake's ``decode``)."""
    return typestore().deserialize_cdr(raw, msgtype)


class Batches:
    """Hands the queued readings to the grid every ``size`` readings (the map is the same
    whatever the size: bitwise for one kind of sensor; with sonar and laser, each batch fuses its
    sonar first, so the order of the sums, and their last bits, follow the batches); a callable is
    asked at each batch, e.g. small while a view is watched; ``on_batch(intake, t)`` is called
    after each batch is fused."""

    def __init__(self, live: LiveMapper, intake: Intake, size: int | Callable[[], int] = BATCH,
                 on_batch: Callable[[Intake, int], None] | None = None) -> None:
        self.live = live
        self.intake = intake
        self._size = size if callable(size) else (lambda: size)
        self.size = self._checked()
        self.on_batch = on_batch
        self.pending = 0

    def _checked(self) -> int:
        size = int(self._size())
        if size < 1:
            raise ValueError(f'a batch holds at least one reading, not {size}')
        return size

    def note(self, t: int, weight: int = 1) -> bool:
        """``weight`` more readings of a message logged at ``t``; True when it closed a batch."""
        self.pending += weight
        if self.pending < self.size:
            return False
        self.close(t)
        return True

    def closing(self, count: int) -> int | None:
        """Of the next ``count`` messages of one reading each, the index of the one that closes a
        batch, as :meth:`note` would find it; None if none does (they are then noted as pending)."""
        end = self.size - self.pending - 1
        if end >= count:
            self.pending += count
            return None
        return end

    def close(self, t: int) -> None:
        """Fuse what is queued (at bag time ``t``) and start a new batch."""
        self.live.process(t)
        self.live.limit_pending(MAX_PENDING)
        for note in self.live.take_notes():
            self.intake.warnings.log(note)
        self.pending = 0
        if self.on_batch is not None:
            self.on_batch(self.intake, t)
        self.size = self._checked()


_RANGE_MSG, _SCAN_MSG, _POSE_MSG, _OTHER_MSG = range(4)      # what a block's message is


class Feed:
    """Hands a bag's messages to the intake: one at a time (:meth:`message`) or a block of MCAP
    messages at once (:meth:`block`), with the same result."""

    def __init__(self, stream: BagStream, intake: Intake, topics: Topics, progress: bool,
                 total: int | None = None, *, batch: int | Callable[[], int] = BATCH,
                 on_batch: Callable[[Intake, int], None] | None = None) -> None:
        self.stream, self.intake, self.live, self.topics = stream, intake, intake.live, topics
        self.range_topics = frozenset(topics.ranges)
        self.sensors = frozenset([*topics.ranges, *topics.scans, *topics.clouds, *topics.clouds2])
        self.odometry = topics.pose is not None and stream.topics.get(topics.pose) == ODOMETRY
        self.undecodable: Counter = Counter()
        self.reading_stamps: list[int] = []    # lowest and highest stamp of the readings and the poses,
        self.pose_stamps: list[int] = []       # to explain an empty map
        self.batch = Batches(self.live, intake, batch, on_batch)
        self.last_t = 0
        self.bar = _progress_bar(total, progress)

    def _show(self) -> None:
        self.bar.update(self.stream.messages_read - self.bar.n)

    def message(self, topic: str, t: int, msg, raw: bool) -> None:
        """One message (``raw``: its CDR bytes, else a decoded message); its readings count
        towards the batch."""
        self.last_t = t
        weight = self._one(topic, t, msg, raw)
        if weight and self.batch.note(t, weight):
            self._show()

    def _decoded(self, topic: str, msg, raw: bool, msgtype: str):
        if not raw:
            return msg
        try:
            return decode(msg, msgtype)
        except Exception:  # rosbags raises SerdeError, struct.error, IndexError ... for damaged bytes
            self.undecodable[topic] += 1
            return None

    def _one(self, topic: str, t: int, msg, raw: bool) -> int:
        """Hand one message to the intake; returns how many readings it held (0: no sensor message)."""
        intake, types = self.intake, self.stream.topics
        if topic == self.topics.tf:
            m = self._decoded(topic, msg, raw, types[topic])
            if m is not None:
                self._poses(intake.tf_message(m, False, t))
            return 0
        if topic == self.topics.pose:
            stamp = intake.pose_bytes(msg, self.odometry) if raw else intake.pose_msg(msg)[0]
            if stamp is None:
                self.undecodable[topic] += 1
            else:
                self._poses([stamp])
            return 0
        if topic in self.range_topics:
            stamp = intake.range_bytes(topic, msg, t, log_ns=t) if raw else intake.range_msg(topic, msg, t, log_ns=t)
            if stamp is None:
                self.undecodable[topic] += 1
            else:
                self._readings([stamp])
            return 1
        kind = SCAN if topic in self.topics.scans else CLOUD if topic in self.topics.clouds else CLOUD2
        m = self._decoded(topic, msg, raw, kind)
        if m is None:
            self.live.reject(topic, 'invalid')
            return 1
        self._readings([int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec) or t])
        before = sum(self.live.counters.received.values())
        if kind == SCAN:
            intake.scan(topic, m, t, log_ns=t)
        else:
            intake.cloud(topic, m, t, log_ns=t, two=kind == CLOUD2)
        readings = sum(self.live.counters.received.values()) - before
        return max(1, -(-readings // BEAMS_PER_READING) if kind == SCAN else readings)

    def _readings(self, stamps) -> None:
        self.reading_stamps = _span(self.reading_stamps, stamps)

    def _poses(self, stamps) -> None:
        self.pose_stamps = _span(self.pose_stamps, stamps)

    def _raw(self, block: Block, i: int) -> bytes:
        return block.data[block.offset[i]:block.offset[i] + block.length[i]].tobytes()

    def block(self, block: Block, topic_of: dict[int, str]) -> None:
        """The messages of a block, in order; a batch closes where :meth:`message` would close it.
        Runs of Range, pose and other messages go in bulk; each scan or cloud message alone (it
        weighs its readings)."""
        kinds = np.array([_RANGE_MSG if topic_of.get(c) in self.range_topics else _SCAN_MSG
                          if topic_of.get(c) in self.sensors else _POSE_MSG if topic_of.get(c) == self.topics.pose
                          else _OTHER_MSG for c in range(max(topic_of, default=0) + 1)], dtype=np.int8)
        kind = kinds[block.channel]
        singles = np.flatnonzero(kind == _SCAN_MSG)
        start = 0
        for stop in [*singles.tolist(), len(block)]:
            self._run(block, kind, start, stop, topic_of)
            if stop == len(block):
                return
            t = int(block.log_time[stop])
            self.stream.messages_read += 1
            self.message(topic_of[int(block.channel[stop])], t, self._raw(block, stop), raw=True)
            start = stop + 1

    def _run(self, block: Block, kind: np.ndarray, start: int, stop: int, topic_of: dict[int, str]) -> None:
        """Messages start..stop-1 (no scan or cloud among them) in segments that end where a batch closes."""
        counted = np.flatnonzero(kind[start:stop] == _RANGE_MSG) + start       # one reading each
        k = 0                                      # first counted message not yet noted
        while True:
            close = self.batch.closing(len(counted) - k)
            end = stop if close is None else int(counted[k + close]) + 1
            self._segment(block, kind, start, end, topic_of)
            if close is None:
                return
            self.batch.close(int(block.log_time[end - 1]))
            self._show()
            start, k = end, k + close + 1

    def _segment(self, block: Block, kind: np.ndarray, start: int, end: int, topic_of: dict[int, str]) -> None:
        """Messages start..end-1 of a block: its Range readings queued first (in bulk), then its
        poses and other messages in order."""
        if end <= start:
            return
        sl = slice(start, end)
        self.stream.messages_read += end - start
        self.last_t = int(block.log_time[end - 1])
        ranges = np.flatnonzero(kind[sl] == _RANGE_MSG) + start
        if len(ranges):
            self._bulk_ranges(block, ranges, topic_of)
        poses = np.flatnonzero(kind[sl] == _POSE_MSG) + start
        if len(poses):
            self._bulk_poses(block, poses)
        for i in (np.flatnonzero(kind[sl] == _OTHER_MSG) + start).tolist():
            self._one(topic_of[int(block.channel[i])], int(block.log_time[i]), self._raw(block, i), raw=True)

    def _bulk_ranges(self, block: Block, rows: np.ndarray, topic_of: dict[int, str]) -> None:
        channel = block.channel[rows]
        ok, stamp, frame_of, f_start, f_len, vals = parse_ranges(block.data, block.offset[rows], block.length[rows],
                                                                 channel)
        t = block.log_time[rows]
        # each row's frame_id is that of row frame_of[row]: decode those few rows only
        heads, head_of = np.unique(np.where(ok, frame_of, -1), return_inverse=True)
        names: list[str | None] = []
        for i in heads.tolist():
            try:
                names.append(None if i < 0 else block.data[f_start[i]:f_start[i] + f_len[i]].tobytes().decode())
            except UnicodeDecodeError:
                names.append(None)
        frames = sorted({n for n in names if n is not None})
        code = np.array([-1 if n is None else frames.index(n) for n in names], dtype=np.int64)
        frame = code[head_of]
        bad = frame < 0
        for i in np.flatnonzero(bad).tolist():     # not the usual layout: decoded one by one
            self._one(topic_of[int(channel[i])], int(t[i]), self._raw(block, int(rows[i])), raw=True)
        good = ~bad
        if not good.any():
            return
        unstamped = good & (stamp == 0)
        if unstamped.any():
            stamp = np.where(unstamped, t, stamp)
            self.intake.unstamped += int(unstamped.sum())
        for f in frames:
            self.intake.mount_frame(f)
        self._readings([int(stamp[good].min()), int(stamp[good].max())])
        cids, topic = np.unique(channel[good], return_inverse=True)
        self.live.add_ranges([topic_of[c] for c in cids.tolist()], topic, frames, frame[good], stamp[good],
                             vals[good, 3], vals[good, 0], vals[good, 1], vals[good, 2], t[good])

    def _bulk_poses(self, block: Block, rows: np.ndarray) -> None:
        ok, stamp, vals = parse_poses(block.data, block.offset[rows], block.length[rows], self.odometry)
        if not ok.all() or not self.intake.pose_frame:   # another layout, or the first: one by one, in order
            assert self.topics.pose is not None  # pose rows come only from the pose topic
            for i in rows.tolist():
                self._one(self.topics.pose, int(block.log_time[i]), self._raw(block, i), raw=True)
            return
        yaw = quaternions_to_yaw(vals[:, 2:])
        self._poses([int(stamp.min()), int(stamp.max())])
        self.live.add_poses(stamp, np.column_stack([vals[:, 0], vals[:, 1], yaw]))

    def finish(self) -> None:
        """Fuse what is left and report what the bag's data made the replay do."""
        live = self.live
        self.intake.release(self.last_t, everything=True)
        live.process(self.last_t, flush=True)
        for note in live.take_notes():
            self.intake.warnings.log(note)
        if self.batch.on_batch is not None:
            self.batch.on_batch(self.intake, self.last_t)
        self._show()
        self.bar.close()
        path = self.stream.path
        if self.intake.unstamped:
            warn(f'{path}: {self.intake.unstamped} readings had no stamp (0); their log time stood in')
        for topic, n in sorted(self.undecodable.items()):
            if n:
                warn(f'{path}: {n} messages on {topic} cannot be decoded as {self.stream.topics[topic]}; skipped'
                     + (' (counted as dropped_invalid)' if topic in self.sensors else ''))


def _span(span: list[int], stamps) -> list[int]:
    """The lowest and highest of ``span`` and ``stamps``."""
    values = [*span, *stamps]
    return [min(values), max(values)] if values else []


def warn(text: str) -> None:
    """One warning line on stderr."""
    print(f'warning: {text}', file=sys.stderr)


class _NoBar:
    """What the replay asks of a progress bar, doing nothing (no terminal: tqdm not even imported)."""

    n = 0

    def update(self, n: int) -> None:
        self.n += n

    def close(self) -> None:
        pass


def _progress_bar(total: int | None, progress: bool):
    """A tqdm bar on stderr, or a _NoBar when no progress is shown."""
    if not progress:
        return _NoBar()
    from tqdm import tqdm
    return tqdm(total=total, desc='bag_to_map', unit=' msgs', file=sys.stderr, unit_scale=True)


__all__ = ['BATCH', 'MAX_PENDING', 'RANGE', 'TF_TYPES', 'Feed', 'Topics', 'decode', 'warn']
