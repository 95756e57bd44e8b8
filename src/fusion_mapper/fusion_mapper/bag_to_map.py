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
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sonar_sim.geometry import GridGeometry, from_float32, pose_2d, quaternion_to_yaw
from sonar_sim.mapio import save_map

from .bag_replay import (
    GRID,
    ODOMETRY,
    POSE_COV,
    RANGE,
    SCAN,
    TYPESTORE,
    BagError,
    BagStream,
    inspect_bag,
    messages,
    stamp_ns,
    warn,
)
from .cdr import parse_pose, parse_range
from .extent import DEFAULT_MAX_CELLS
from .grids import DEFAULT_DOMBI_LAMBDA
from .laser import LASER_DELTA_R, LASER_K_E, LASER_K_O, laser_model
from .live import EXTENTS, LiveMapper
from .readings import Readings
from .rules import RULES
from .sensor_model import AXIS_FOV_SCALE, SonarModel
from .sensor_ring import Mount, load_ring
from .tf_tree import DynamicPoses, StaticTree

TF, TF_STATIC = '/tf', '/tf_static'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
POSE_SOURCES = ('topic', 'tf', 'fixed')
BATCH = 4096                    # readings handed to the grid at once at most ...
BATCH_SPAN_NS = 2_000_000_000   # ... and at most this much bag time apart (well inside the 10 s pose horizon)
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


def replay(bag: str | Path, *, progress: bool = False, keep_evidence: bool = False, **options) -> LiveMapper:
    """Fuse a bag; returns the LiveMapper holding the map and the counters. BagError on bad input.

    Options are the fields of :class:`ReplayOptions`. Memory stays flat whatever the bag's size
    unless ``keep_evidence`` keeps every reading.
    """
    opts = ReplayOptions(**options)
    if opts.pose_source not in POSE_SOURCES:
        raise ValueError(f'pose_source must be one of {", ".join(POSE_SOURCES)}, got "{opts.pose_source}"')
    if opts.pose_source == 'fixed' and opts.fixed_pose is None:
        raise ValueError('pose_source "fixed" needs fixed_pose (x, y, yaw)')
    stream = inspect_bag(bag)
    try:
        return _replay(stream, opts, progress, keep_evidence)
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
        for _, _, msg in messages(stream, {grid_topic}):
            g = GridGeometry(width=int(msg.info.width), height=int(msg.info.height),
                             resolution=from_float32(msg.info.resolution), origin_x=float(msg.info.origin.position.x),
                             origin_y=float(msg.info.origin.position.y))
            if opts.resolution is None or opts.resolution == g.resolution:
                return g
            break
    res = opts.resolution or 0.1
    return GridGeometry(width=max(1, round(20.0 / res)), height=max(1, round(15.0 / res)), resolution=res)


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
        return TYPESTORE.deserialize_cdr(raw, msgtype)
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
        self.live.process(t)
        self.live.limit_pending(MAX_PENDING)
        self.pending = 0
        return True


def _extend(lo: int | None, hi: int | None, stamp: int) -> tuple[int, int]:
    return (stamp, stamp) if lo is None else (min(lo, stamp), max(hi, stamp))


def _span(stamps: list[int]) -> str:
    return f'{min(stamps) / 1e9:.3f} .. {max(stamps) / 1e9:.3f} s' if stamps else 'none'


def _replay(stream: BagStream, opts: ReplayOptions, progress: bool, keep_evidence: bool) -> LiveMapper:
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
    scans = frozenset(scan_topics)
    wanted = set(range_topics) | scans | ({pose_topic} if pose_topic else set()) | ({TF} if dynamic else set())
    # CDR bytes of these topics go to the fixed-layout parsers (ROS 1 bags are decoded by rosbags)
    raw = (frozenset(range_topics) | ({pose_topic} if pose_topic else set())) if stream.cdr else frozenset()
    child_frame = stream.topics.get(pose_topic) == ODOMETRY
    frames: set[str] = set()          # Range frames already looked up in the static tree
    undecodable: Counter = Counter()
    unstamped = 0                     # readings stamped 0: their log time stands in
    r_lo = r_hi = p_lo = p_hi = None  # stamp spans of readings and poses, to explain a bag where nothing fused
    batch = _Batches(live)
    last_t = 0
    t0 = time.perf_counter()
    stream.messages_read = 0
    for topic, t, msg in messages(stream, wanted, raw):
        last_t = t
        if topic == TF:
            for stamp, pose in dynamic.poses(msg.transforms):
                p_lo, p_hi = _extend(p_lo, p_hi, stamp)
                live.add_pose(stamp, pose)
            continue
        if topic == pose_topic:
            fields = parse_pose(msg, child_frame) if topic in raw else None
            if fields is None:                 # not the usual layout, or a ROS 1 bag: a decoded message
                m = _decode(msg, stream.topics[topic], topic, undecodable) if topic in raw else msg
                if m is None:
                    continue
                stamp, pose = stamp_ns(m.header), pose_2d(m.pose.pose)   # Odometry, PoseWithCovarianceStamped
            else:
                stamp, pose = fields[0], (fields[1], fields[2], quaternion_to_yaw(*fields[3:]))
            p_lo, p_hi = _extend(p_lo, p_hi, stamp)
            live.add_pose(stamp, pose)
            continue
        if topic in scans:             # decoded by rosbags (its float32 ranges arrive as one array)
            m = msg
            stamp, frame = stamp_ns(m.header) or t, m.header.frame_id
            if frame not in frames:
                frames.add(frame)
                _laser_mount_from_tf(live, static, opts.base_frame, frame)
            r_lo, r_hi = _extend(r_lo, r_hi, stamp)
            live.add_scan(topic, frame, stamp, float(m.angle_min), float(m.angle_increment), m.ranges,
                          float(m.range_min), float(m.range_max), t)
            batch.note(t)
            continue
        fields = parse_range(msg) if topic in raw else None
        if fields is None:
            m = _decode(msg, RANGE, topic, undecodable) if topic in raw else msg
            if m is None:
                live.reject(topic, 'invalid')
                continue
            fields = (stamp_ns(m.header), m.header.frame_id, m.field_of_view, m.min_range, m.max_range, m.range)
        stamp, frame, fov, lo, hi, value = fields
        if stamp == 0:                    # a driver that never stamps (rosserial without time, say)
            stamp = t
            unstamped += 1
        if frame not in frames:
            frames.add(frame)
            _mount_from_tf(live, static, opts.base_frame, frame)
        r_lo, r_hi = _extend(r_lo, r_hi, stamp)
        live.add_range(topic, frame, stamp, value, fov, lo, hi, t)
        if batch.note(t) and progress:
            print(f'\r  {stream.messages_read} messages, {time.perf_counter() - t0:.1f} s', end='', flush=True,
                  file=sys.stderr)
    live.process(last_t, flush=True)
    if progress:
        print(f'\r  {stream.messages_read} messages, {time.perf_counter() - t0:.1f} s', file=sys.stderr)
    for w in stream.warnings[shown:]:
        warn(w)
    if unstamped:
        warn(f'{stream.path}: {unstamped} readings had no stamp (0); their log time stood in')
    for topic, n in sorted(undecodable.items()):
        warn(f'{stream.path}: {n} messages on {topic} cannot be decoded as {stream.topics[topic]}; skipped'
             + (' (counted as dropped_invalid)' if topic in range_topics else ''))
    _check_result(stream, live, opts, [v for v in (r_lo, r_hi) if v is not None],
                  [v for v in (p_lo, p_hi) if v is not None], undecodable)
    return live


def _check_result(stream: BagStream, live: LiveMapper, opts: ReplayOptions, reading_stamps: list[int],
                  pose_stamps: list[int], undecodable: Counter) -> None:
    """Refuse what would be an empty or silently wrong map; warn about partial ones."""
    c = live.counters.summary()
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
    np.savez_compressed(npz, state=live.grid._state, count=live.grid.count, map=live.grid.map(),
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
    t0 = time.perf_counter()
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
    dt = time.perf_counter() - t0
    dropped = ', '.join(f'{k[8:]} {v}' for k, v in c.items() if k.startswith('dropped_') and v) or 'none'
    g = live.geometry
    print(f'{c["fused"]} readings fused of {c["received"]} ({c["too_close"]} too close, {c["no_echo_ignored"]} '
          f'no-echo ignored, {c["off_map"]} off the map; {c["received"] / dt:.0f} readings/s including start-up), '
          f'dropped: {dropped}')
    print(f'map {g.width} x {g.height} cells at {g.resolution} m, origin ({g.origin_x:.6g}, {g.origin_y:.6g}), '
          f'grew {c["grown"]} times, {c["clipped"]} readings clipped at its edge')
    print(f'wrote {yaml_path}, {npz}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
