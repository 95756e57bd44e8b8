"""``bag_to_map``: replay a bag through the fusion core offline and write the map.

Streams the bag (constant memory) through the same intake and live mapper the node uses, so a
bag gives the same map offline and through fusion_mapper_node, and writes map_server YAML + PGM
plus the evidence layers (.npz). Reads rosbag2 MCAP / sqlite3 and ROS 1 bags: Range, LaserScan,
PointCloud and PointCloud2 sonar topics, Odometry or PoseWithCovarianceStamped poses, TF (mounts
from /tf_static and from /tf edges that never change; poses from /tf) or a fixed pose. Its flags
are fusion_mapper_node's parameters that mean something offline (one spec,
:mod:`fusion_mapper.config`: ``k_e`` -> ``--k-e``). Readings wait for their pose as long as the
bag goes on: a reading is only dropped for a reason in the data, and every drop is counted.
"""
from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

from sonar_fusion_common.geometry import GridGeometry, from_float32
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ring import load_ring

from . import IMPORTED
from .bag_feed import BATCH, TF_TYPES, Feed, Topics, decode, warn
from .bag_replay import GRID, BagError, BagStream, inspect_bag, messages
from .bag_view import close_view, linger, start_view, true_map, view_hooks
from .cdr import parse_grid_info
from .config import BY_NAME, OFFLINE, flag, settings, start_geometry, topics
from .config import make_mapper as mapper_of
from .evidence_io import grid_outputs
from .intake import CLOUD, CLOUD2, ODOMETRY, POSE_COV, RANGE, SCAN, TF, TF_STATIC, Intake
from .live import LiveMapper
from .mcap_bulk import DamagedChunkError, blocks
from .sensor_model import SonarModel
from .tf_tree import constant_edges

#: Older names of some options, still taken (Python keyword and command-line flag).
ALIASES = {'rule': 'fusion_rule', 'ring': 'sensor_ring', 'pose_topic': 'odom_topic',
           'clear_on_max': 'clear_on_max_reading'}
GRID_OPTIONS = ('width', 'height', 'resolution', 'origin_x', 'origin_y')


class Robot(NamedTuple):
    """One robot's bag in a fleet: its topics' namespace ('' none) and its odom frame's pose in the
    map (None: its poses are map poses)."""

    namespace: str = ''
    map_from_odom: tuple[float, float, float] | None = None


def replay(bag: str | Path, *, progress: bool = False, keep_evidence: bool = False, bulk: bool = True,
           model: SonarModel | None = None, laser_model: SonarModel | None = None,
           geometry: GridGeometry | None = None, namespace: str = '',
           map_from_odom: tuple[float, float, float] | None = None, batch: int | Callable[[], int] = BATCH,
           on_batch: Callable[[Intake, int], None] | None = None, **options: Any) -> LiveMapper:
    """Fuse a bag; returns the LiveMapper holding the map and the counters. BagError on bad input.

    ``options`` are the mapper's offline settings by their parameter names (:data:`config.OFFLINE`,
    or the older ``rule``, ``ring``, ``pose_topic``); ``range_topics`` defaults to every Range
    topic of the bag, the grid to ``geometry``, else the grid options given, else the bag's
    OccupancyGrid, else the spec's. ``model`` / ``laser_model`` replace the settings' sensor
    models. Memory stays flat whatever the bag's size unless ``keep_evidence`` keeps every
    reading. ``bulk``: read an MCAP file with an intact summary a chunk at a time (False: message
    by message, as every other bag; same result). A robot of a fleet: ``namespace`` (e.g.
    ``/robot1``) prefixes its topics (the default Range topics are those under it; /tf and
    /tf_static are read as recorded), and ``map_from_odom`` (x, y, yaw) is the pose of its odom
    frame in the map, which its poses are composed with. ``batch``: readings fused at once (the
    map is the same whatever it is; a callable is asked after each batch); ``on_batch(intake,
    bag_time_ns)`` is called after each batch and at the end (a live view).
    """
    given, s = _settings(options)
    stream = inspect_bag(bag)
    try:
        return _replay(stream, s, given, progress, keep_evidence, bulk, model, laser_model, geometry,
                       Robot(namespace, map_from_odom), batch, on_batch)
    finally:
        stream.close()


def _settings(options: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the options given, by their parameter names; the settings they make): ValueError for an
    unknown option."""
    given = {ALIASES.get(k, k): v for k, v in options.items()}
    unknown = sorted(set(given) - set(OFFLINE))
    if unknown:
        raise ValueError(f'unknown option {unknown[0]} (options: {", ".join(OFFLINE)})')
    if given.get('pose_source') == 'topic':          # bag_to_map's older name: the pose topic, either type
        given['pose_source'] = 'odometry'
    if given.get('fixed_pose') is not None and 'pose_source' not in given:
        given['pose_source'] = 'fixed'
    return given, settings({k: v for k, v in given.items() if v is not None})


def start_geometry_of(bag: str | Path, geometry: GridGeometry | None = None, **options: Any) -> GridGeometry:
    """The grid :func:`replay` would start from for this bag and these options."""
    given, s = _settings(options)
    stream = inspect_bag(bag)
    try:
        return _start_geometry(stream, s, given, geometry)
    finally:
        stream.close()


def _topics(stream: BagStream, s: Mapping[str, Any], given: Mapping[str, Any], namespace: str = '') -> Topics:
    """The bag's topics to read (under ``namespace``), checked against their types (BagError names
    what is wrong)."""
    have = stream.topics
    space = _absolute(namespace).rstrip('/') if namespace else ''
    ranges = [space + _absolute(t) for t in topics(given['range_topics'])] \
        if given.get('range_topics') is not None else \
        sorted(t for t, ty in have.items() if ty == RANGE and t.startswith(space + '/'))
    scans, clouds, clouds2 = (topics([space + _absolute(t) if t else t for t in s[name]]) for name in
                              ('scan_topics', 'pointcloud_topics', 'pointcloud2_topics'))
    chosen = Topics([_absolute(t) for t in ranges], scans, clouds, clouds2)
    if not any((chosen.ranges, chosen.scans, chosen.clouds, chosen.clouds2)):
        raise BagError(f'{stream.path}: no {RANGE} topics (topics: {", ".join(sorted(have)) or "none"}; a laser: '
                       '--scan-topics; RosAria\'s sonar: --pointcloud-topics or --pointcloud2-topics)')
    for names, kind in ((chosen.ranges, RANGE), (chosen.scans, SCAN), (chosen.clouds, CLOUD),
                        (chosen.clouds2, CLOUD2)):
        for topic in names:
            if topic not in have:
                raise BagError(f'{stream.path}: no topic {topic}')
            if have[topic] != kind:
                raise BagError(f'{stream.path}: topic {topic} is {have[topic]}, not {kind}')
    source = s['pose_source']
    if source in ('odometry', 'pose'):
        pose_topic = space + _absolute(s['odom_topic'])
        pose_type = have.get(pose_topic)
        if pose_type not in (ODOMETRY, POSE_COV):
            hint = ' (a stationary rig: --fixed-pose X,Y,YAW; poses from TF: --pose-source tf)' \
                if pose_type is None else ''
            raise BagError(f'{stream.path}: pose topic {pose_topic} is {pose_type or "missing"}, '
                           f'expected {ODOMETRY} or {POSE_COV}{hint}')
        chosen.pose = pose_topic
    elif source == 'tf':
        if have.get(TF) not in TF_TYPES:
            raise BagError(f'{stream.path}: --pose-source tf needs a {TF} topic of {TF_TYPES[0]}')
        chosen.tf = TF
    return chosen


def _absolute(topic: str) -> str:
    """A topic name as a bag records it (a relative name resolves in the root namespace)."""
    return topic if not topic or topic.startswith('/') else '/' + topic


def _start_geometry(stream: BagStream, s: Mapping[str, Any], given: Mapping[str, Any],
                    geometry: GridGeometry | None) -> GridGeometry:
    """The grid to start from: ``geometry``, else the grid options given, else the bag's
    OccupancyGrid (at the resolution asked for, if any), else the spec's."""
    if geometry is not None:
        return geometry
    if any(given.get(k) is not None for k in GRID_OPTIONS if k != 'resolution'):
        return start_geometry(s)
    grid_topic = next((t for t, ty in stream.topics.items() if ty == GRID), None)
    info = _first_grid_info(stream, grid_topic) if grid_topic else None
    if info is not None:
        res, width, height, x, y = info
        g = GridGeometry(width=int(width), height=int(height), resolution=from_float32(res), origin_x=float(x),
                         origin_y=float(y))
        if given.get('resolution') is None or given['resolution'] == g.resolution:
            return g
    res = s['resolution']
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


def _read_tf(stream: BagStream, intake: Intake) -> None:
    """The bag's static transforms and its /tf edges that never change (ROS 1 tools re-send
    static transforms on /tf), read before the readings: the mounts."""
    if not intake.use_tf:
        return
    if stream.topics.get(TF_STATIC) in TF_TYPES:
        for _, t, msg in messages(stream, {TF_STATIC}):
            intake.tf_message(msg, True, t)
    if stream.topics.get(TF) in TF_TYPES:
        intake.tf.set_constant(constant_edges(msg for _, _, msg in messages(stream, {TF})))


def _replay(stream: BagStream, s: Mapping[str, Any], given: Mapping[str, Any], progress: bool, keep_evidence: bool,
            bulk: bool, model: SonarModel | None, laser_model: SonarModel | None,
            geometry: GridGeometry | None, robot: Robot, batch: int | Callable[[], int] = BATCH,
            on_batch: Callable[[Intake, int], None] | None = None) -> LiveMapper:
    for w in stream.warnings:
        warn(w)
    shown = len(stream.warnings)
    chosen = _topics(stream, s, given, robot.namespace)
    live = mapper_of(s, live=False, geometry=_start_geometry(stream, s, given, geometry),
                     ring=load_ring(s['sensor_ring']), model=model, laser=laser_model, keep_evidence=keep_evidence)
    live.map_from_odom = robot.map_from_odom
    intake = Intake(live, pose_source=s['pose_source'], base_frame=s['base_frame'], tf_map_frame=s['tf_map_frame'],
                    use_tf=s['use_tf'], decode=decode, log=warn, report_unknown=False)
    _read_tf(stream, intake)
    wanted = chosen.wanted()
    feed = Feed(stream, intake, chosen, progress, stream.message_count(wanted) if progress else None, batch=batch,
                on_batch=on_batch)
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
        raw = frozenset([*chosen.ranges, *([chosen.pose] if chosen.pose else [])]) if stream.cdr else frozenset()
        for topic, t, msg in messages(stream, wanted, raw):
            feed.message(topic, t, msg, topic in raw)
    for w in stream.warnings[shown:]:
        warn(w)
    feed.finish()
    _check_result(stream, live, s, feed)
    return live


def _check_result(stream: BagStream, live: LiveMapper, s: Mapping[str, Any], feed: Feed) -> None:
    """Refuse what would be an empty or silently wrong map; warn about partial ones."""
    c = live.counters.summary()
    if c['received'] == 0:
        damaged = ' (it is damaged before the first one: see the warnings)' if stream.warnings else ''
        raise BagError(f'{stream.path}: not one message of its Range or LaserScan topics could be read{damaged}; '
                       'nothing to map')
    if live.unknown_frames:
        empty = '"" (empty: name the topic in the ring YAML, topic: ...)'
        names = sorted(live.unknown_frames)
        frames = ', '.join(f or empty for f in names[:10]) + (' and more' if len(names) > 10 else '')
        text = (f'{stream.path}: the sensor ring "{s["sensor_ring"]}" has no mount for frame_id {frames}, nor has '
                f'TF ({c["dropped_unknown_frame"]} readings dropped; '
                f'ring frames: {", ".join([*live.ring.mounts, *live.ring.lasers])})')
        if c['fused'] == 0:
            raise BagError(text)
        warn(text)
    if c['received'] and c['fused'] == 0 and feed.undecodable and c['dropped_invalid'] == c['received']:
        raise BagError(f'{stream.path}: no Range message could be decoded (on {", ".join(sorted(feed.undecodable))})')
    if c['received'] and c['fused'] == 0 and (c['dropped_no_pose'] or c['dropped_stale_pose']):
        raise BagError(f'{stream.path}: no reading got a pose: readings are stamped {_span(feed.reading_stamps)}, '
                       f'poses {_span(feed.pose_stamps)} (no_pose {c["dropped_no_pose"]}, '
                       f'stale_pose {c["dropped_stale_pose"]})')
    if live.limit_reached:
        warn(f'{c["clipped"]} readings reach farther than max_extent_cells = {live.max_extent_cells} lets the map '
             f'grow (it is {live.geometry.width} x {live.geometry.height} cells); they were clipped at its edge '
             '(raise --max-extent-cells or coarsen --resolution)')
    if live.budget_reached:
        warn(f'{c["over_max_cells"]} readings were refused: their cones needed more tiles than max_cells = '
             f'{live.max_cells} cells lets the map hold (raise --max-cells or coarsen --resolution)')


def _span(stamps: list[int]) -> str:
    return f'{min(stamps) / 1e9:.3f} .. {max(stamps) / 1e9:.3f} s' if stamps else 'none'


def bag_readings(bag: str | Path, **kwargs) -> Readings:
    """Every fusable reading of a bag in the map frame, in order (to fuse with several rules)."""
    live = replay(bag, keep_evidence=True, **kwargs)
    return Readings.concatenate(live.kept_sonar())


def write_outputs(live: LiveMapper, out: Path) -> tuple[Path, Path]:
    """map_server YAML + PGM (trinary) and the evidence .npz (the readings' state layers, counts,
    footprint visits, map, and the rule and geometry merge_evidence needs: :mod:`.evidence_io`)."""
    return grid_outputs(live.grid, out)


# -- the command line ------------------------------------------------------------------------
def _on_off(text: str) -> bool:
    value = {'on': True, 'true': True, 'yes': True, '1': True, 'off': False, 'false': False, 'no': False,
             '0': False}.get(text.lower())
    if value is None:
        raise argparse.ArgumentTypeError(f'expected on or off, got "{text}"')
    return value


def _numbers(count: int):
    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(',')]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f'needs {count} comma-separated finite numbers, got "{text}"')
        return values
    return parse


def _number(kind: type):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not a number: "{text}"') from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'must be a finite number, got "{text}"')
        return value
    return parse


def _pose_source(text: str) -> str:
    return 'odometry' if text == 'topic' else text       # the older name: the pose topic, whatever its type


def add_spec_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per offline parameter of the spec, its type, choices and description; unset
    flags are None (the spec's default, or the bag's)."""
    group = parser.add_argument_group('mapper settings (fusion_mapper_node\'s parameters of the same names)')
    for name in OFFLINE:
        p = BY_NAME[name]
        names = [flag(name)] + [flag(old) for old, new in ALIASES.items() if new == name]
        extra: dict[str, Any] = {}
        if isinstance(p.default, bool):
            extra = {'type': _on_off, 'metavar': 'on|off'}
        elif isinstance(p.default, list) and p.default and isinstance(p.default[0], float):
            extra = {'type': _numbers(len(p.default)), 'metavar': 'X,Y,YAW'}
        elif isinstance(p.default, list):
            extra = {'type': lambda text: [t for t in text.split(',') if t] or [''], 'metavar': 'TOPIC,...'}
        elif isinstance(p.default, (int, float)):
            extra = {'type': _number(type(p.default))}
        elif p.choices:
            extra = {'choices': p.choices, 'type': _pose_source if name == 'pose_source' else str}
        default = f'default {p.default}' if name != 'range_topics' else 'default: every Range topic of the bag'
        group.add_argument(*names, dest=name, default=None, help=f'{p.description} ({default})', **extra)


def _extent_geometry(extent: list[float], resolution: float | None) -> GridGeometry:
    xmin, ymin, xmax, ymax = extent
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f'--extent xmin,ymin,xmax,ymax needs xmax > xmin and ymax > ymin, got {extent}')
    res = resolution or 0.1
    return GridGeometry(width=max(1, math.ceil((xmax - xmin) / res - 1e-9)),
                        height=max(1, math.ceil((ymax - ymin) / res - 1e-9)), resolution=res, origin_x=xmin,
                        origin_y=ymin)


def build_parser() -> argparse.ArgumentParser:
    """bag_to_map's command line: the bag(s), the output, the start extent and the spec's flags."""
    parser = argparse.ArgumentParser(prog='bag_to_map', description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('--bag', required=True, action='append',
                        help='rosbag2 directory, .mcap/.db3 file or ROS 1 .bag; several --bag: one robot each, '
                             'fused into one map')
    parser.add_argument('--namespace', action='append', default=None, metavar='NS',
                        help='with several --bag, one per bag in order: its topics\' prefix (e.g. /robot1; "" none)')
    parser.add_argument('--map-from-odom', action='append', type=_numbers(3), default=None, metavar='X,Y,YAW',
                        help='one per --bag in order: where that robot\'s odom frame lies in the map (its poses '
                             'are odom poses; default 0,0,0)')
    parser.add_argument('--out', type=Path, required=True, help='output path without suffix (e.g. maps/lab_bayes)')
    parser.add_argument('--extent', type=_numbers(4), default=None, metavar='XMIN,YMIN,XMAX,YMAX',
                        help='the starting map in metres (default: the bag\'s map, else 0,0,20,15)')
    view = parser.add_argument_group('live view (Foxglove; needs foxglove-sdk)')
    view.add_argument('--view', action='store_true',
                      help='serve the map as it grows to Foxglove on ws://127.0.0.1:PORT; at the end, wait while a '
                      'client is connected, until Ctrl-C')
    view.add_argument('--view-port', type=int, default=8765, metavar='PORT',
                      help='the view\'s port on 127.0.0.1 (default 8765; 0: a free one, printed)')
    view.add_argument('--view-mcap', type=Path, default=None, metavar='FILE.mcap',
                      help='write the same channels to an MCAP file, every batch (the map as it grew)')
    view.add_argument('--view-batch', type=int, default=2000, metavar='READINGS',
                      help='while a client watches (or with --view-mcap), fuse this many readings at a time '
                      '(default 2000; the map is the same)')
    view.add_argument('--view-rate', type=float, default=4.0, metavar='HZ',
                      help='the most updates per second a client is sent (default 4)')
    view.add_argument('--view-wait-client', type=float, default=0.0, metavar='SECONDS',
                      help='with --view, wait up to this long for a client before mapping (default 0)')
    add_spec_flags(parser)
    return parser


def _robots(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[Robot]:
    """One Robot per --bag from --namespace and --map-from-odom (exits if the counts differ)."""
    n = len(args.bag)
    for name, values in (('--namespace', args.namespace), ('--map-from-odom', args.map_from_odom)):
        if values is not None and len(values) != n:
            parser.exit(2, f'bag_to_map: {name}: give one per --bag ({n} bags, {len(values)} given)\n')
    spaces = args.namespace or [''] * n
    moves = args.map_from_odom or [None] * n
    return [Robot(space, tuple(move) if move is not None else None)
            for space, move in zip(spaces, moves, strict=True)]


def _report(live: LiveMapper, label: str = '') -> None:
    """The readings' line of a bag: fused, dropped and why."""
    c = live.counters.summary()
    dt = time.perf_counter() - IMPORTED          # the rate counts the imports too
    dropped = ', '.join(f'{k[8:]} {v}' for k, v in c.items() if k.startswith('dropped_') and v) or 'none'
    dead = f', {c["dead_points"]} dead cloud points' if c['dead_points'] else ''
    dead += f', {c["over_max_cells"]} over max_cells' if c['over_max_cells'] else ''
    print(f'{label}{c["fused"]} readings fused of {c["received"]} ({c["too_close"]} too close, '
          f'{c["no_echo_ignored"]} no-echo ignored, {c["off_map"]} off the map{dead}; {c["received"] / dt:.0f} '
          f'readings/s including start-up), dropped: {dropped}')


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``ros2 run fusion_mapper bag_to_map``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    options = {name: getattr(args, name) for name in OFFLINE if getattr(args, name) is not None}
    for name, value in options.items():
        reason = BY_NAME[name].refusal(value)
        if reason:
            parser.exit(2, f'bag_to_map: {flag(name)}: {reason}\n')
    robots = _robots(parser, args)
    if args.view_batch < 1 or not args.view_rate > 0 or not 0 <= args.view_port <= 65535:
        parser.exit(2, 'bag_to_map: --view-batch must be >= 1, --view-rate > 0, --view-port 0..65535\n')
    watch = args.view or args.view_mcap is not None
    if watch and robots != [Robot()]:
        parser.exit(2, 'bag_to_map: --view and --view-mcap show one robot\'s bag: give one --bag\n')
    view = None
    try:
        geometry = _extent_geometry(args.extent, args.resolution) if args.extent else None
        if robots == [Robot()]:
            extra = {}
            if watch:
                view = start_view(args, true_map(args.bag[0]))
                extra = view_hooks(view, args)
            live = replay(args.bag[0], geometry=geometry, progress=sys.stderr.isatty(), **extra, **options)
            lives, grid = [live], live.grid
        else:
            from .fleet_replay import replay_fleet
            lives, grid = replay_fleet(args.bag, robots, geometry=geometry, progress=sys.stderr.isatty(), **options)
        yaml_path, npz = grid_outputs(grid, args.out)
    except KeyboardInterrupt:
        close_view(view)
        print('bag_to_map: interrupted; nothing written', file=sys.stderr, flush=True)
        return 130
    except BagError as exc:
        close_view(view)
        parser.exit(2, f'bag_to_map: {exc}\n')
    except (ValueError, OSError, RuntimeError) as exc:      # RuntimeError: ViewUnavailableError
        close_view(view)
        parser.exit(2, f'bag_to_map: {" ".join(str(exc).split())}\n')
    for i, live in enumerate(lives):
        _report(live, f'{args.bag[i]}: ' if len(lives) > 1 else '')
    g = grid.geometry
    grew = sum(live.counters.grown for live in lives)
    clipped = sum(live.counters.clipped for live in lives)
    merged = f', merged from {len(lives)} bags' if len(lives) > 1 else ''
    print(f'map {g.width} x {g.height} cells at {g.resolution} m, origin ({g.origin_x:.6g}, {g.origin_y:.6g}), '
          f'grew {grew} times, {clipped} readings clipped at its edge{merged}')
    held = grid.allocated_cells()
    print(f'memory: {held} cells in tiles that hold evidence ({100.0 * held / max(g.width * g.height, 1):.0f} % of '
          'the map)')
    print(f'wrote {yaml_path}, {npz}', flush=True)
    if view is not None:
        linger(view, lives[0])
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
