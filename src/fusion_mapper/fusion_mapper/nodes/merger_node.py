"""``evidence_merger``: one exact map of a fleet from its robots' evidence (sonar_fusion_msgs/EvidenceTiles).

Subscribes ``<robot>/<evidence_topic>`` for every namespace in ``robots`` (reliable), holds each
robot's evidence (:class:`.merger_feed.RobotFeed`) and publishes, at ``publish_rate`` when
anything changed, ``map`` (nav_msgs/OccupancyGrid, reliable + transient_local): the merge of
:mod:`fusion_mapper.merge`, equal to the map one mapper would make of every robot's readings;
with ``publish_robot_maps`` also ``~<robot>/map``. A robot that joins late is merged in; one that
leaves keeps its evidence; a missed sequence number (or a first message that is not a full state:
the merger joined late or restarted) makes it ask the robot's ``<evidence_topic>_state`` service
for the full state; evidence of another rule than the fleet's (``fusion_rule``, or the first
robot's) is refused with one logged line and counted. /diagnostics once a second, per robot:
messages, tiles, bytes, lag, gaps asked for, refusals. ``~/save_map`` writes the merged map
and its evidence (.npz, as merge_evidence writes it) into ``save_dir/map_name``.
"""
from __future__ import annotations

import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from std_srvs.srv import Trigger

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS, DEFAULT_MAX_EXTENT_CELLS
from sonar_fusion_common.mapio import probability_to_occupancy
from sonar_fusion_common.params import Param, declare_all
from sonar_fusion_common.ros_messages import MAP_QOS, occupancy_grid
from sonar_fusion_common.runner import run_node

from ..evidence_io import grid_outputs
from ..merge import Evidence, MergeError, merge, to_grid
from ..rules import RULES
from .evidence_out import evidence_types
from .evidence_wire import EVIDENCE_QOS
from .merger_feed import RobotFeed

PARAMETERS = (
    Param('robots', ['/robot1', '/robot2', '/robot3'],
          "the robots' namespaces: each one's mapper publishes <robot>/<evidence_topic>", topic=True),
    Param('evidence_topic', 'evidence', "the mappers' evidence_topic (relative to each robot's namespace)",
          topic=True),
    Param('fusion_rule', '', "the fleet's rule: evidence of another is refused; empty: the first robot's",
          choices=('', *RULES)),
    Param('map_frame', 'map', 'frame of the merged map (the shared frame the robots map in)'),
    Param('publish_rate', 1.0, 'merged map publications per second at most (when something changed)',
          lo=0.01, hi=100.0),
    Param('publish_robot_maps', False, "also publish each robot's map as the merger holds it, on ~<robot>/map"),
    Param('full_state_timeout', 5.0, 'seconds before a full state asked for and not answered is asked again',
          lo=0.1, hi=600.0),
    Param('max_cells', DEFAULT_MAX_CELLS, "the most cells of tiles one message may carry (as the mappers' max_cells)",
          lo=1, hi=2**40),
    Param('max_extent_cells', DEFAULT_MAX_EXTENT_CELLS,
          "the largest robot's grid taken (width x height cells; as the mappers' max_extent_cells); the merger holds "
          'each robot dense: 16 bytes a cell (bayes) to 32 (dempster_shafer)', lo=1, hi=2**40),
    Param('save_dir', 'maps', 'folder ~/save_map writes into'),
    Param('map_name', 'fleet', 'file name (no folders) ~/save_map writes: .yaml, .pgm, .npz'),
)


def robot_name(ns: str) -> str:
    """A namespace as the merger names the robot: '/robot1' (a leading slash, none trailing)."""
    return '/' + ns.strip('/')


class EvidenceMergerNode(Node):
    """Thin ROS shell around :class:`.merger_feed.RobotFeed` and :func:`fusion_mapper.merge.merge`."""

    def __init__(self) -> None:
        super().__init__('evidence_merger')
        p = declare_all(self, PARAMETERS)
        self.p = p
        names = [robot_name(r) for r in p['robots'] if r.strip('/')]
        if not names or len(set(names)) != len(names):
            raise ValueError(f'parameter robots: give each robot\'s namespace once (got {p["robots"]})')
        msg_type, self.srv_type = evidence_types()
        self.rule: str | None = p['fusion_rule'] or None
        self.feeds = {n: RobotFeed(n, p['max_cells'], p['max_extent_cells']) for n in names}
        self.state_clients = {n: self.create_client(self.srv_type, f'{n}/{p["evidence_topic"]}_state') for n in names}
        for n in names:
            self.create_subscription(msg_type, f'{n}/{p["evidence_topic"]}', self._callback(n), EVIDENCE_QOS)
        self.map_pub = self.create_publisher(OccupancyGrid, 'map', MAP_QOS)
        self.robot_pubs = {n: self.create_publisher(OccupancyGrid, f'~{n}/map', MAP_QOS)
                           for n in names} if p['publish_robot_maps'] else {}
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/save_map', self._on_save)
        self.merged = None
        self.merges = 0
        self.merge_seconds = 0.0
        self.create_timer(1.0 / p['publish_rate'], self._publish)
        self.create_timer(1.0, self._tick)
        self.get_logger().info(f'merging the evidence of {", ".join(names)} on <robot>/{p["evidence_topic"]}, '
                               f'rule {self.rule or "of the first robot"}; publishing map in {p["map_frame"]}')

    # -- evidence in ------------------------------------------------------------------------
    def _callback(self, name: str):
        def on_message(msg) -> None:
            self._on_evidence(name, msg)
        return on_message

    def _on_evidence(self, name: str, msg) -> None:
        feed = self.feeds[name]
        now = self.get_clock().now().nanoseconds
        lag = (now - (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)) / 1e9
        try:
            ask = feed.receive(msg, self.rule, lag)
        except MergeError as exc:
            self._refuse(feed, str(exc))
            if msg.rule == (self.rule or msg.rule) and not feed.asking:
                feed.gaps += 1                    # its tiles are missing now
                self._ask(feed, f'message {msg.sequence} did not fit')
            return
        self._adopt_rule(feed)
        if ask is not None:
            self._ask(feed, ask)

    def _adopt_rule(self, feed: RobotFeed) -> None:
        if self.rule is None and feed.snap is not None:
            self.rule = feed.snap.rule
            self.get_logger().info(f'fleet rule {self.rule} (of {feed.name}, the first robot heard)')

    def _refuse(self, feed: RobotFeed, reason: str) -> None:
        feed.refused += 1
        if reason != feed.last_refusal:
            feed.last_refusal = reason
            self.get_logger().error(reason)

    def _ask(self, feed: RobotFeed, why: str) -> None:
        """Ask a robot's mapper for its full state (again after full_state_timeout)."""
        client = self.state_clients[feed.name]
        feed.asking, feed.asked_at = True, time.monotonic()
        if not client.service_is_ready():
            feed.asked_at = 0.0           # asked on the next tick that finds the service up
            self.get_logger().info(f'{feed.name}: {why}; its full state is asked for once its service is up')
            return
        self.get_logger().info(f'{feed.name}: {why}; asking for its full state')
        future = client.call_async(self.srv_type.Request())
        future.add_done_callback(lambda f, feed=feed, at=feed.asked_at: self._answered(feed, f, at))

    def _answered(self, feed: RobotFeed, future, asked_at: float) -> None:
        if not feed.asking or feed.asked_at != asked_at:
            return                        # a full state came on the topic meanwhile, or it was asked again
        response = future.result()
        if response is None or not response.success:
            self.get_logger().warning(f'{feed.name}: no full state ({getattr(response, "message", "no answer")})')
            return
        try:
            again = feed.answered(response.evidence, self.rule)
        except MergeError as exc:
            self._refuse(feed, str(exc))
            return
        self._adopt_rule(feed)
        self.get_logger().info(f'{feed.name}: full state of {len(response.evidence.tile_rows)} tiles, as of message '
                               f'{response.evidence.sequence}')
        if again:
            feed.gaps += 1
            self._ask(feed, 'a message was lost while its full state was asked for')

    def _tick(self) -> None:
        now = time.monotonic()
        for feed in self.feeds.values():
            if not feed.messages and not feed.full_states and not feed.asking and not feed.refused \
                    and self.state_clients[feed.name].service_is_ready():
                # a robot not heard (it is idle, or the merger restarted): its evidence is asked for
                feed.gaps += 1
                self._ask(feed, 'its mapper is up, nothing heard of it yet')
            elif feed.asking and not feed.asked_at and self.state_clients[feed.name].service_is_ready():
                self._ask(feed, 'its service is up')
            elif feed.asking and feed.asked_at and now - feed.asked_at > self.p['full_state_timeout']:
                self._ask(feed, f'no full state within {self.p["full_state_timeout"]:g} s')
        self._diagnostics()

    # -- map out ----------------------------------------------------------------------------
    def _merge(self):
        """The merged grid of every robot held (a robot whose evidence does not merge with the
        others' is left out, its refusal logged and counted); None before any evidence."""
        held = [(f, e) for f in self.feeds.values() if (e := f.evidence()) is not None]
        items = [e for _, e in held]
        if not items:
            return None
        try:
            merged = merge(items)
        except MergeError:
            kept: list[Evidence] = []
            for feed, e in held:
                try:
                    merge([*kept, e])
                    kept.append(e)
                except MergeError as exc:
                    self._refuse(feed, f'{exc}: left out of the fleet map')
            merged = merge(kept)
        return to_grid(merged)

    def _publish(self) -> None:
        if not any(f.changed for f in self.feeds.values()):
            return
        start = time.perf_counter()
        grid = self._merge()
        for feed in self.feeds.values():
            feed.changed = False
        if grid is None:
            return
        self.merged = grid
        stamp = self.get_clock().now().to_msg()
        frame = self.p['map_frame']
        self.map_pub.publish(occupancy_grid(probability_to_occupancy(grid.map(), ~grid.seen()), grid.geometry,
                                            frame, stamp))
        for name, pub in self.robot_pubs.items():
            evidence = self.feeds[name].evidence()
            if evidence is not None:
                one = to_grid(evidence)
                pub.publish(occupancy_grid(probability_to_occupancy(one.map(), ~one.seen()), one.geometry, frame,
                                           stamp))
        self.merges += 1
        self.merge_seconds += time.perf_counter() - start

    def _diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        now = time.monotonic()
        for feed in self.feeds.values():
            status = DiagnosticStatus(name=f'{self.get_name()}: {feed.name}', hardware_id='evidence_merger')
            silent = now - feed.heard_at if feed.messages else float('inf')
            status.level = DiagnosticStatus.ERROR if feed.refused else \
                DiagnosticStatus.OK if feed.snap is not None else DiagnosticStatus.WARN
            status.message = feed.last_refusal if feed.refused else \
                'not heard yet' if not feed.messages else f'heard {silent:.1f} s ago'
            values = {'messages': feed.messages, 'tiles': feed.tiles, 'bytes': feed.bytes, 'cells': feed.cells,
                      'lag_s': f'{feed.lag_s:.4f}', 'max_lag_s': f'{feed.max_lag_s:.4f}', 'gaps_asked': feed.gaps,
                      'full_states': feed.full_states, 'refused': feed.refused, 'sequence': feed.expected - 1,
                      'asking': feed.asking, 'silent_s': f'{silent:.1f}',
                      'rule': feed.snap.rule if feed.snap is not None else ''}
            status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
            msg.status.append(status)
        summary = DiagnosticStatus(name=f'{self.get_name()}: map', hardware_id='evidence_merger',
                                   message=f'{self.merges} merges, rule {self.rule or "not known yet"}')
        summary.values = [KeyValue(key='merges', value=str(self.merges)),
                          KeyValue(key='merge_seconds', value=f'{self.merge_seconds:.3f}'),
                          KeyValue(key='rule', value=self.rule or '')]
        msg.status.append(summary)
        self.diag_pub.publish(msg)

    def _on_save(self, request, response):
        name = str(self.p['map_name'])
        base = Path(self.p['save_dir']).resolve()
        if not name or '/' in name or name in ('.', '..') or name.startswith('-'):
            response.success, response.message = False, f'map_name "{name}" must be a plain file name'
            return response
        grid = self._merge()
        if grid is None:
            response.success, response.message = False, 'no evidence yet'
            return response
        try:
            base.mkdir(parents=True, exist_ok=True)
            yaml_path, npz = grid_outputs(grid, base / name)
        except OSError as exc:
            response.success, response.message = False, f'cannot write into {base}: {exc.strerror}'
            return response
        response.success, response.message = True, f'{yaml_path} {npz}'
        return response

    def summary(self) -> str:
        """Per robot: messages, tiles, gaps asked for, refusals (the shutdown log line)."""
        return '; '.join(f'{f.name}: {f.messages} messages, {f.tiles} tiles, {f.bytes} bytes, {f.gaps} gaps asked, '
                         f'{f.refused} refused' for f in self.feeds.values())


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run fusion_mapper evidence_merger``."""
    run_node(EvidenceMergerNode, 'evidence_merger', args, (ValueError, OSError))
