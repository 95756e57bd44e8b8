"""``bag_to_map``: replay a bag through the fusion core offline and write the map.

Streams the bag (constant memory), feeds its Range and pose messages to the same live mapper the
node uses (so a bag gives the same map offline and through fusion_mapper_node), and writes
map_server YAML + PGM plus the evidence layers (.npz). Reads rosbag2 MCAP / sqlite3 and ROS 1
bags. Topic names, the sensor ring, the pose source (a topic, TF or a fixed rig) and the map's
extent are options; the defaults are the suite's. Readings are handed to the grid in batches
bounded by count and by bag time, and wait for their pose as long as the bag goes on: a reading
is only dropped for a reason in the data (no pose ever came for it, an invalid value, a frame
no ring or TF knows), and every drop is counted.
"""
from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NoReturn

import numpy as np

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS
from sonar_fusion_common.geometry import GridGeometry, from_float32, pose_2d, quaternion_to_yaw, quaternions_to_yaw
from sonar_fusion_common.mapio import save_map
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ring import Mount, load_ring
from sonar_fusion_common.stamps import stamp_to_ns

from . import IMPORTED
from .bag_replay import (
    GRID,
    ODOMETRY,
    POSE_COV,
    RANGE,
    SCAN,
    BagError,
    BagStream,
    inspect_bag,
    messages,
    typestore,
    warn,
)
from .cdr import parse_grid_info, parse_pose, parse_range
from .grids import DEFAULT_DOMBI_LAMBDA
from .laser import LASER_DELTA_R, LASER_K_E, LASER_K_O, laser_model
from .live import EXTENTS, LiveMapper
from .mcap_bulk import Block, DamagedChunkError, blocks, parse_poses, parse_ranges
from .rules import RULES
from .sensor_model import AXIS_FOV_SCALE, SonarModel
from .tf_tree import DynamicPoses, StaticTree

TF, TF_STATIC = '/tf', '/tf_static'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
POSE_SOURCES = ('topic', 'tf', 'fixed')
BATCH = 32768                   # messages handed to the grid at once at most ...
BATCH_SPAN_NS = 8_000_000_000   # ... and at most this much bag time apart (inside the 10 s pose horizon)
MAX_PENDING = 1_000_000         # readings waiting for a pose at once (memory bound)


@dataclass(frozen=True)
class ReplayOptions:
    """How a bag is mapped (the command-line flags of bag_to_map)."""

    rule: str = 'bayes'
    model: SonarModel | None = None
    dombi_lambda: float = DEFAULT_DOMBI_LAMBDA
    ring: str = 'sim_ring8'
    range_topics: list[str] | None = None
    pose_topic: str = '/odom'
    pose_source: str = 'topic'
    fixed_pose: tuple[float, float, float] | None = None
    base_frame: str = 'base_link'
    tf_map_frame: str = 'odom'
    geometry: GridGeometry | None = None
    resolution: float | None = None
    map_extent: str = 'auto'
    max_cells: int = DEFAULT_MAX_CELLS
    scan_topics: list[str] | None = None       # sensor_msgs/LaserScan topics (mounts: the ring's lasers, TF)
    laser_model: SonarModel | None = None      # default fusion_mapper.laser.laser_model()
    beam_stride: int = 1
    laser_beam_width: float | None = None


def replay(bag: str | Path, *, progress: bool = False, keep_evidence: bool = False, bulk: bool = True,
           **options) -> LiveMapper:
    """Fuse a bag; returns the LiveMapper holding the map and the counters. BagError on bad input.

    Options are the fields of :class:`ReplayOptions`. Memory stays flat whatever the bag's size
    unless ``keep_evidence`` keeps every reading. ``bulk``: read an MCAP file with an intact
    summary a chunk at a time (False: message by message, as every other bag; same result).
    """
    opts = ReplayOptions(**options)
    if opts.pose_source not in POSE_SOURCES:
        raise ValueError(f'pose_source must be one of {", ".join(POSE_SOURCES)}, got "{opts.pose_source}"')
    if opts.pose_source == 'fixed' and opts.fixed_pose is None:
        raise ValueError('pose_source "fixed" needs fixed_pose (x, y, yaw)')
    stream = inspect_bag(bag)
    try:
        return _replay(stream, opts, progress, keep_evidence, bulk)
    finally:
        stream.close()


def _check_topics(stream: BagStream, opts: ReplayOptions) -> tuple[list[str], list[str], str | None]:
    scan_topics = list(opts.scan_topics or [])
    range_topics = opts.range_topics
    if range_topics is None:
        range_topics = sorted(t for t, ty in stream.topics.items() if ty == RANGE)
        if not range_topics and not scan_topics:
            raise BagError(f'{stream.path}: no {RANGE} topics (topics: {", ".join(sorted(stream.topics)) or "none"}; '
                           f'a laser: --scan-topics)')
    for topics, kind in ((range_topics, RANGE), (scan_topics, SCAN)):
        for topic in topics:
            if topic not in stream.topics:
                raise BagError(f'{stream.path}: no topic {topic}')
            if stream.topics[topic] != kind:
                raise BagError(f'{stream.path}: topic {topic} is {stream.topics[topic]}, not {kind}')
    pose_topic = None
    if opts.pose_source == 'topic':
        pose_type = stream.topics.get(opts.pose_topic)
        if pose_type not in (ODOMETRY, POSE_COV):
            hint = ' (a stationary rig: --fixed-pose X,Y,YAW; poses from TF: --pose-source tf)' \
                if pose_type is None else ''
            raise BagError(f'{stream.path}: pose topic {opts.pose_topic} is {pose_type or "missing"}, '
                           f'expected {ODOMETRY} or {POSE_COV}{hint}')
        pose_topic = opts.pose_topic
    elif opts.pose_source == 'tf' and stream.topics.get(TF) != TF_TYPE:
        raise BagError(f'{stream.path}: --pose-source tf needs a {TF} topic of {TF_TYPE}')
    return range_topics, scan_topics, pose_topic


def _start_geometry(stream: BagStream, opts: ReplayOptions) -> GridGeometry:
    """The grid to start from: --extent, else the bag's OccupancyGrid, else 20 x 15 m at the origin."""
    if opts.geometry is not None:
        return opts.geometry
    grid_topic = next((t for t, ty in stream.topics.items() if ty == GRID), None)
    if grid_topic:
        info = _first_grid_info(stream, grid_topic)
        if info is not None:
            res, width, height, x, y = info
            g = GridGeometry(width=int(width), height=int(height), resolution=from_float32(res), origin_x=float(x),
                             origin_y=float(y))
            if opts.resolution is None or opts.resolution == g.resolution:
                return g
    res = opts.resolution or 0.1
    return GridGeometry(width=max(1, round(20.0 / res)), height=max(1, round(15.0 / res)), resolution=res)


def _first_grid_info(stream: BagStream, topic: str) -> tuple[float, int, int, float, float] | None:
    """The first OccupancyGrid's (resolution, width, height, origin x, origin y) on ``topic``."""
    if stream.summary is not None:
        cids = {c for c, (t, _) in stream.summary.channels.items() if t == topic}
        try:
            for block in blocks(stream.summary, cids):
                if len(block):
                    info = parse_grid_info(block.data[block.offset[0]:block.offset[0] + block.length[0]].tobytes())
                    if info is not None:
                        return info
                    break
        except DamagedChunkError:
            return None
    for _, _, msg in messages(stream, {topic}):
        m = msg.info
        return m.resolution, m.width, m.height, m.origin.position.x, m.origin.position.y
    return None


def _tf(stream: BagStream, opts: ReplayOptions) -> tuple[StaticTree, DynamicPoses | None]:
    """The bag's static transforms (read first) and, for --pose-source tf, the pose extractor."""
    static = StaticTree()
    if stream.topics.get(TF_STATIC) == TF_TYPE:
        for _, _, msg in messages(stream, {TF_STATIC}):
            static.add(msg.transforms)
    dynamic = DynamicPoses(static, opts.tf_map_frame, opts.base_frame) if opts.pose_source == 'tf' else None
    return static, dynamic


def _mount_from_tf(live: LiveMapper, static: StaticTree, base_frame: str, frame: str) -> None:
    """A Range frame with a static chain from the base frame gets its TF mount (the ring's beam
    overrides for that frame are kept)."""
    pose = static.chain(base_frame.lstrip('/'), frame.lstrip('/'))
    if pose is not None:
        old = live.ring.mounts.get(frame)
        live.set_mount(frame, Mount(*pose) if old is None else replace(old, x=pose[0], y=pose[1], yaw=pose[2]))


def _laser_mount_from_tf(live: LiveMapper, static: StaticTree, base_frame: str, frame: str) -> None:
    """A LaserScan frame with a static chain from the base frame gets its TF mount."""
    pose = static.chain(base_frame.lstrip('/'), frame.lstrip('/'))
    if pose is not None:
        live.set_laser_mount(frame, Mount(*pose))


def _decode(raw: bytes, msgtype: str, topic: str, undecodable: Counter):
    """A CDR message decoded by rosbags, or None (counted) if its bytes are not that type."""
    try:
        return typestore().deserialize_cdr(raw, msgtype)
    except Exception:  # rosbags raises SerdeError, struct.error, IndexError ... for damaged bytes
        undecodable[topic] += 1
        return None


class _Batches:
    """Hands the queued readings to the grid every BATCH messages or BATCH_SPAN_NS of bag time."""

    def __init__(self, live: LiveMapper) -> None:
        self.live = live
        self.pending = 0
        self.first_t = 0

    def note(self, t: int) -> bool:
        """One more message logged at ``t``; True when it closed a batch."""
        if self.pending == 0:
            self.first_t = t
        self.pending += 1
        if self.pending < BATCH and t - self.first_t < BATCH_SPAN_NS:
            return False
        self.close(t)
        return True

    def closing(self, times: np.ndarray) -> int | None:
        """Of the next messages (logged at ``times``), the index of the one that closes a batch,
        as :meth:`note` would find it; None if none does (they are then noted as pending)."""
        if not len(times):
            return None
        first = self.first_t if self.pending else int(times[0])
        by_count = BATCH - self.pending - 1
        by_time = int(np.searchsorted(times, first + BATCH_SPAN_NS, side='left'))
        end = min(by_count, by_time)
        if end >= len(times):
            if self.pending == 0:
                self.first_t = first
            self.pending += len(times)
            return None
        return end

    def close(self, t: int) -> None:
        """Fuse what is queued (at bag time ``t``) and start a new batch."""
        self.live.process(t)
        self.live.limit_pending(MAX_PENDING)
        self.pending = 0


def _extend(lo: int | None, hi: int | None, stamp: int) -> tuple[int, int]:
    if lo is None or hi is None:      # no stamp yet (the two are set together)
        return stamp, stamp
    return min(lo, stamp), max(hi, stamp)


def _span(stamps: list[int]) -> str:
    return f'{min(stamps) / 1e9:.3f} .. {max(stamps) / 1e9:.3f} s' if stamps else 'none'


_RANGE_MSG, _SCAN_MSG, _POSE_MSG, _OTHER_MSG = range(4)      # what a block's message is, to _Feed


class _Feed:
    """Hands a bag's messages to the LiveMapper: one at a time (:meth:`message`) or a block of
    MCAP messages at once (:meth:`block`), with the same result."""

    def __init__(self, stream: BagStream, opts: ReplayOptions, live: LiveMapper, static: StaticTree,
                 dynamic: DynamicPoses | None, range_topics: list[str], scan_topics: list[str],
                 pose_topic: str | None, progress: bool, total: int | None = None) -> None:
        self.stream, self.opts, self.live, self.static, self.dynamic = stream, opts, live, static, dynamic
        self.range_topics = frozenset(range_topics)
        self.scans = frozenset(scan_topics)
        self.pose_topic = pose_topic
        self.child_frame = pose_topic is not None and stream.topics.get(pose_topic) == ODOMETRY
        self.frames: set[str] = set()          # frames already looked up in the static tree
        self.undecodable: Counter = Counter()
        self.unstamped = 0                     # readings stamped 0: their log time stands in
        # stamp spans of the readings and the poses, to explain an empty map
        self.r_lo: int | None = None
        self.r_hi: int | None = None
        self.p_lo: int | None = None
        self.p_hi: int | None = None
        self.batch = _Batches(live)
        self.last_t = 0
        self.bar = _progress_bar(total, progress)

    def _show(self) -> None:
        self.bar.update(self.stream.messages_read - self.bar.n)

    def message(self, topic: str, t: int, msg, raw: bool) -> None:
        """One message (``raw``: its CDR bytes, else a decoded message); a Range or scan message
        counts towards the batch."""
        self.last_t = t
        if self._one(topic, t, msg, raw) and self.batch.note(t):
            self._show()

    def _one(self, topic: str, t: int, msg, raw: bool) -> bool:
        """Hand one message to the mapper; True if it was a usable Range or scan message."""
        live = self.live
        if topic == TF:
            assert self.dynamic is not None  # /tf is read only for pose_source tf
            m = _decode(msg, TF_TYPE, topic, self.undecodable) if raw else msg
            for stamp, pose in self.dynamic.poses(m.transforms) if m is not None else ():
                self.p_lo, self.p_hi = _extend(self.p_lo, self.p_hi, stamp)
                live.add_pose(stamp, pose)
            return False
        if topic == self.pose_topic:
            pose_fields = parse_pose(msg, self.child_frame) if raw else None
            if pose_fields is None:                 # not the usual layout, or a ROS 1 bag: a decoded message
                m = _decode(msg, self.stream.topics[topic], topic, self.undecodable) if raw else msg
                if m is None:
                    return False
                stamp, pose = stamp_to_ns(m.header.stamp), pose_2d(m.pose.pose)   # Odometry, PoseWithCovarianceStamped
            else:
                stamp, pose = pose_fields[0], (pose_fields[1], pose_fields[2], quaternion_to_yaw(*pose_fields[3:]))
            self.p_lo, self.p_hi = _extend(self.p_lo, self.p_hi, stamp)
            live.add_pose(stamp, pose)
            return False
        if topic in self.scans:             # decoded by rosbags (its float32 ranges arrive as one array)
            m = _decode(msg, SCAN, topic, self.undecodable) if raw else msg
            if m is None:
                return False
            stamp, frame = stamp_to_ns(m.header.stamp) or t, m.header.frame_id
            if frame not in self.frames:
                self.frames.add(frame)
                _laser_mount_from_tf(live, self.static, self.opts.base_frame, frame)
            self.r_lo, self.r_hi = _extend(self.r_lo, self.r_hi, stamp)
            live.add_scan(topic, frame, stamp, float(m.angle_min), float(m.angle_increment), m.ranges,
                          float(m.range_min), float(m.range_max), t)
            return True
        fields = parse_range(msg) if raw else None
        if fields is None:
            m = _decode(msg, RANGE, topic, self.undecodable) if raw else msg
            if m is None:
                live.reject(topic, 'invalid')
                return False
            fields = (stamp_to_ns(m.header.stamp), m.header.frame_id, m.field_of_view, m.min_range, m.max_range,
                      m.range)
        stamp, frame, fov, lo, hi, value = fields
        if stamp == 0:                    # a driver that never stamps (rosserial without time, say)
            stamp = t
            self.unstamped += 1
        self._new_frame(frame)
        self.r_lo, self.r_hi = _extend(self.r_lo, self.r_hi, stamp)
        live.add_range(topic, frame, stamp, value, fov, lo, hi, t)
        return True

    def _raw(self, block: Block, i: int) -> bytes:
        return block.data[block.offset[i]:block.offset[i] + block.length[i]].tobytes()

    def _new_frame(self, frame: str) -> None:
        if frame not in self.frames:
            self.frames.add(frame)
            _mount_from_tf(self.live, self.static, self.opts.base_frame, frame)

    def block(self, block: Block, topic_of: dict[int, str]) -> None:
        """The messages of a block, in order; a batch closes where :meth:`message` would close it."""
        kind = np.array([_RANGE_MSG if topic_of.get(c) in self.range_topics else _SCAN_MSG
                         if topic_of.get(c) in self.scans else _POSE_MSG if topic_of.get(c) == self.pose_topic
                         else _OTHER_MSG for c in range(max(topic_of, default=0) + 1)], dtype=np.int8)[block.channel]
        counted = np.flatnonzero(kind <= _SCAN_MSG)       # Range and scan messages count towards a batch
        start = 0                                  # first message of the open segment
        k = 0                                      # first counted message not yet noted
        while True:
            close = self.batch.closing(block.log_time[counted[k:]])
            end = len(block) if close is None else int(counted[k + close]) + 1
            self._segment(block, kind, start, end, topic_of)
            if close is None:
                return
            self.batch.close(int(block.log_time[end - 1]))
            self._show()
            start, k = end, k + close + 1

    def _segment(self, block: Block, kind: np.ndarray, start: int, end: int, topic_of: dict[int, str]) -> None:
        """Messages start..end-1 of a block: its Range readings queued first (in bulk), then its
        poses and scans in order."""
        if end <= start:
            return
        sl = slice(start, end)
        self.stream.messages_read += end - start
        self.last_t = int(block.log_time[end - 1])
        ranges = np.flatnonzero(kind[sl] == _RANGE_MSG) + start
        if len(ranges):
            self._ranges(block, ranges, topic_of)
        poses = np.flatnonzero(kind[sl] == _POSE_MSG) + start
        if len(poses):
            self._poses(block, poses)
        for i in (np.flatnonzero((kind[sl] == _SCAN_MSG) | (kind[sl] == _OTHER_MSG)) + start).tolist():
            self._one(topic_of[int(block.channel[i])], int(block.log_time[i]), self._raw(block, i), raw=True)

    def _ranges(self, block: Block, rows: np.ndarray, topic_of: dict[int, str]) -> None:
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
            self.unstamped += int(unstamped.sum())
        for f in frames:
            self._new_frame(f)
        self.r_lo, self.r_hi = _extend(self.r_lo, self.r_hi, int(stamp[good].min()))
        self.r_lo, self.r_hi = _extend(self.r_lo, self.r_hi, int(stamp[good].max()))
        cids, topic = np.unique(channel[good], return_inverse=True)
        self.live.add_ranges([topic_of[c] for c in cids.tolist()], topic, frames, frame[good], stamp[good],
                             vals[good, 3], vals[good, 0], vals[good, 1], vals[good, 2], t[good])

    def _poses(self, block: Block, rows: np.ndarray) -> None:
        ok, stamp, vals = parse_poses(block.data, block.offset[rows], block.length[rows], self.child_frame)
        if not ok.all():                           # not the usual layout: everything in order, one by one
            assert self.pose_topic is not None  # pose rows come only from the pose topic
            for i in rows.tolist():
                self._one(self.pose_topic, int(block.log_time[i]), self._raw(block, i), raw=True)
            return
        yaw = quaternions_to_yaw(vals[:, 2:])
        self.p_lo, self.p_hi = _extend(self.p_lo, self.p_hi, int(stamp.min()))
        self.p_lo, self.p_hi = _extend(self.p_lo, self.p_hi, int(stamp.max()))
        self.live.add_poses(stamp, np.column_stack([vals[:, 0], vals[:, 1], yaw]))

    def finish(self) -> None:
        """Fuse what is left and report what the bag's data made the replay do."""
        stream, live = self.stream, self.live
        live.process(self.last_t, flush=True)
        self._show()
        self.bar.close()
        if self.unstamped:
            warn(f'{stream.path}: {self.unstamped} readings had no stamp (0); their log time stood in')
        for topic, n in sorted(self.undecodable.items()):
            warn(f'{stream.path}: {n} messages on {topic} cannot be decoded as {stream.topics[topic]}; skipped'
                 + (' (counted as dropped_invalid)' if topic in self.range_topics else ''))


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


def _replay(stream: BagStream, opts: ReplayOptions, progress: bool, keep_evidence: bool,
            bulk: bool = True) -> LiveMapper:
    for w in stream.warnings:
        warn(w)
    shown = len(stream.warnings)
    range_topics, scan_topics, pose_topic = _check_topics(stream, opts)
    static, dynamic = _tf(stream, opts)
    live = LiveMapper(_start_geometry(stream, opts), load_ring(opts.ring), rule=opts.rule, model=opts.model,
                      dombi_lambda=opts.dombi_lambda, pose_timeout_ns=None, scan_hold_ns=None,
                      keep_evidence=keep_evidence, extent=opts.map_extent, max_cells=opts.max_cells,
                      fixed_pose=opts.fixed_pose if opts.pose_source == 'fixed' else None, laser=opts.laser_model,
                      beam_stride=opts.beam_stride, laser_beam_width=opts.laser_beam_width)
    wanted = set(range_topics) | set(scan_topics) | ({pose_topic} if pose_topic else set()) | \
        ({TF} if dynamic else set())
    feed = _Feed(stream, opts, live, static, dynamic, range_topics, scan_topics, pose_topic, progress,
                 stream.message_count(wanted) if progress else None)
    stream.messages_read = 0
    summary = stream.summary if bulk and not stream.warnings else None     # else message by message
    if summary is not None:
        topic_of = {c: t for c, (t, _) in summary.channels.items() if t in wanted}
        try:
            for block in blocks(summary, set(topic_of)):
                feed.block(block, topic_of)
        except DamagedChunkError as exc:        # keep what came before it, as the message reader does
            stream.warnings.append(f'{stream.path}: stopped at a damaged record ({exc}); '
                                   f'used the {stream.messages_read} messages before it')
    else:
        # CDR bytes of these topics go to the fixed-layout parsers (ROS 1 bags are decoded by rosbags)
        raw = (frozenset(range_topics) | ({pose_topic} if pose_topic else set())) if stream.cdr else frozenset()
        for topic, t, msg in messages(stream, wanted, raw):
            feed.message(topic, t, msg, topic in raw)
    for w in stream.warnings[shown:]:
        warn(w)
    feed.finish()
    _check_result(stream, live, opts, [v for v in (feed.r_lo, feed.r_hi) if v is not None],
                  [v for v in (feed.p_lo, feed.p_hi) if v is not None], feed.undecodable)
    return live


def _check_result(stream: BagStream, live: LiveMapper, opts: ReplayOptions, reading_stamps: list[int],
                  pose_stamps: list[int], undecodable: Counter) -> None:
    """Refuse what would be an empty or silently wrong map; warn about partial ones."""
    c = live.counters.summary()
    if c['received'] == 0:
        damaged = ' (it is damaged before the first one: see the warnings)' if stream.warnings else ''
        raise BagError(f'{stream.path}: not one message of its Range or LaserScan topics could be read{damaged}; '
                       'nothing to map')
    if live.unknown_frames:
        empty = '"" (empty: name the topic in the ring YAML, topic: ...)'
        frames = ', '.join(f or empty for f in sorted(live.unknown_frames))
        text = (f'{stream.path}: the sensor ring "{opts.ring}" has no mount for frame_id {frames} '
                f'({c["dropped_unknown_frame"]} readings dropped; '
                f'ring frames: {", ".join([*live.ring.mounts, *live.ring.lasers])})')
        if c['fused'] == 0:
            raise BagError(text)
        warn(text)
    if c['received'] and c['fused'] == 0 and undecodable and c['dropped_invalid'] == c['received']:
        raise BagError(f'{stream.path}: no Range message could be decoded (on {", ".join(sorted(undecodable))})')
    if c['received'] and c['fused'] == 0 and (c['dropped_no_pose'] or c['dropped_stale_pose']):
        raise BagError(f'{stream.path}: no reading got a pose: readings are stamped {_span(reading_stamps)}, '
                       f'poses {_span(pose_stamps)} (no_pose {c["dropped_no_pose"]}, '
                       f'stale_pose {c["dropped_stale_pose"]})')
    if live.limit_reached:
        warn(f'{c["clipped"]} readings reach farther than max_cells = {live.max_cells} lets the map grow (it is '
             f'{live.geometry.width} x {live.geometry.height} cells); they were clipped at its edge '
             '(raise --max-cells or coarsen --resolution)')


def bag_readings(bag: str | Path, **kwargs) -> Readings:
    """Every fusable reading of a bag in the map frame, in order (to fuse with several rules)."""
    live = replay(bag, keep_evidence=True, **kwargs)
    return Readings.concatenate(live.kept)


def write_outputs(live: LiveMapper, out: Path) -> tuple[Path, Path]:
    """map_server YAML + PGM (trinary) and the evidence .npz (state layers, counts, map)."""
    yaml_path = save_map(live.occupancy(), live.geometry, out.with_suffix('.yaml'))
    npz = out.with_suffix('.npz')
    np.savez_compressed(npz, state=live.grid.evidence_layers(), count=live.grid.count, map=live.grid.map(),
                        occupancy=live.occupancy(), rule=live.rule)
    return yaml_path, npz


def _positive(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f'{name} must be a positive finite number, got "{text}"')
        return value
    return parse


def _numbers(name: str, count: int):
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(','))
        except ValueError:
            values = ()
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f'{name} needs {count} comma-separated finite numbers, got "{text}"')
        return values
    return parse


def _extent_geometry(extent: tuple[float, ...], resolution: float | None) -> GridGeometry:
    xmin, ymin, xmax, ymax = extent
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f'--extent xmin,ymin,xmax,ymax needs xmax > xmin and ymax > ymin, got {extent}')
    res = resolution or 0.1
    return GridGeometry(width=max(1, math.ceil((xmax - xmin) / res - 1e-9)),
                        height=max(1, math.ceil((ymax - ymin) / res - 1e-9)), resolution=res, origin_x=xmin,
                        origin_y=ymin)


def _topics(text: str) -> list[str]:
    """Comma-separated topic names (empty ones left out)."""
    return [t for t in text.split(',') if t]


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``ros2 run fusion_mapper bag_to_map``)."""
    parser = argparse.ArgumentParser(prog='bag_to_map', description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('--bag', required=True, help='rosbag2 directory, .mcap/.db3 file or ROS 1 .bag')
    parser.add_argument('--rule', default='bayes', choices=RULES)
    parser.add_argument('--out', type=Path, required=True, help='output path without suffix (e.g. maps/lab_bayes)')
    parser.add_argument('--dombi-lambda', type=float, default=DEFAULT_DOMBI_LAMBDA)
    parser.add_argument('--ring', default='sim_ring8', help='sensor ring preset or YAML (TF mounts, where the bag '
                        'has /tf_static, take precedence)')
    parser.add_argument('--range-topics', default=None,
                        help='comma-separated (default: every Range topic; "" for none, a laser alone)')
    parser.add_argument('--scan-topics', default='', help='comma-separated sensor_msgs/LaserScan topics to fuse too '
                        '(mounts: the ring YAML\'s lasers, or static TF)')
    parser.add_argument('--beam-stride', type=int, default=1, help='fuse every n-th laser beam')
    parser.add_argument('--laser-k-e', type=float, default=LASER_K_E, help='laser model k_E')
    parser.add_argument('--laser-k-o', type=float, default=LASER_K_O, help='laser model k_O')
    parser.add_argument('--laser-delta-r', type=float, default=LASER_DELTA_R, help='laser model delta_r (m)')
    parser.add_argument('--pose-topic', default='/odom', help='nav_msgs/Odometry or PoseWithCovarianceStamped')
    parser.add_argument('--pose-source', choices=POSE_SOURCES, default=None,
                        help='topic (default), tf (/tf: --tf-map-frame -> --base-frame) or fixed (--fixed-pose)')
    parser.add_argument('--fixed-pose', type=_numbers('--fixed-pose', 3), default=None, metavar='X,Y,YAW',
                        help='a stationary rig: the sensors\' base pose (m, m, rad); no pose topic needed')
    parser.add_argument('--base-frame', default='base_link', help='robot frame of the mounts (TF)')
    parser.add_argument('--tf-map-frame', default='odom', help='frame of robot poses from TF')
    parser.add_argument('--resolution', type=_positive('--resolution'), default=None,
                        help='cell size in metres (default: the bag\'s map, else 0.1)')
    parser.add_argument('--extent', type=_numbers('--extent', 4), default=None, metavar='XMIN,YMIN,XMAX,YMAX',
                        help='the starting map in metres (default: the bag\'s map, else 0,0,20,15)')
    parser.add_argument('--map-extent', choices=EXTENTS, default='auto',
                        help='auto: grow the map wherever readings reach; fixed: keep it, clip the readings')
    parser.add_argument('--max-cells', type=int, default=DEFAULT_MAX_CELLS, help='largest map an auto extent grows to')
    parser.add_argument('--clear-on-max', choices=('on', 'off'), default='on',
                        help="clear the cone on no-echo readings (off for the simulator's axis echoes)")
    parser.add_argument('--fov-scale', type=_positive('--fov-scale'), default=1.0,
                        help="the model's cone as a fraction of the sensor's field of view (1 for a real "
                             f"sonar, {AXIS_FOV_SCALE} for the simulator's axis echoes)")
    args = parser.parse_args(argv)
    pose_source = args.pose_source or ('fixed' if args.fixed_pose else 'topic')
    if pose_source == 'fixed' and args.fixed_pose is None:
        parser.exit(2, 'bag_to_map: --pose-source fixed needs --fixed-pose X,Y,YAW\n')
    if args.max_cells <= 0:
        parser.exit(2, f'bag_to_map: --max-cells must be positive, got {args.max_cells}\n')
    try:
        model = SonarModel(clear_on_max_reading=args.clear_on_max == 'on', fov_scale=args.fov_scale)
    except ValueError as exc:
        parser.exit(2, f'bag_to_map: --fov-scale: {exc}\n')
    try:
        lasers = laser_model(args.laser_k_e, args.laser_k_o, args.laser_delta_r)
    except ValueError as exc:
        parser.exit(2, f'bag_to_map: --laser-*: {exc}\n')
    if args.beam_stride < 1:
        parser.exit(2, f'bag_to_map: --beam-stride must be >= 1, got {args.beam_stride}\n')
    try:
        geometry = _extent_geometry(args.extent, args.resolution) if args.extent else None
        live = replay(args.bag, rule=args.rule, model=model, dombi_lambda=args.dombi_lambda, ring=args.ring,
                      range_topics=None if args.range_topics is None else _topics(args.range_topics),
                      scan_topics=_topics(args.scan_topics), laser_model=lasers,
                      beam_stride=args.beam_stride,
                      pose_topic=args.pose_topic, pose_source=pose_source, fixed_pose=args.fixed_pose,
                      base_frame=args.base_frame, tf_map_frame=args.tf_map_frame, geometry=geometry,
                      resolution=args.resolution, map_extent=args.map_extent, max_cells=args.max_cells,
                      progress=sys.stderr.isatty())
        yaml_path, npz = write_outputs(live, args.out)
    except BagError as exc:
        parser.exit(2, f'bag_to_map: {exc}\n')
    except (ValueError, OSError) as exc:
        parser.exit(2, f'bag_to_map: {" ".join(str(exc).split())}\n')
    c = live.counters.summary()
    dt = time.perf_counter() - IMPORTED          # the rate counts the imports too
    dropped = ', '.join(f'{k[8:]} {v}' for k, v in c.items() if k.startswith('dropped_') and v) or 'none'
    g = live.geometry
    print(f'{c["fused"]} readings fused of {c["received"]} ({c["too_close"]} too close, {c["no_echo_ignored"]} '
          f'no-echo ignored, {c["off_map"]} off the map; {c["received"] / dt:.0f} readings/s including start-up), '
          f'dropped: {dropped}')
    print(f'map {g.width} x {g.height} cells at {g.resolution} m, origin ({g.origin_x:.6g}, {g.origin_y:.6g}), '
          f'grew {c["grown"]} times, {c["clipped"]} readings clipped at its edge')
    print(f'wrote {yaml_path}, {npz}')
    return 0


def cli(argv: list[str] | None = None) -> NoReturn:
    """The command: :func:`main`, then exit without the interpreter's final garbage collections
    (they walk every object numba made, 0.2-0.3 s; frozen, those objects are freed with the
    process as they would have been)."""
    status = main(argv)
    gc.freeze()
    raise SystemExit(status)


if __name__ == '__main__':
    cli()
