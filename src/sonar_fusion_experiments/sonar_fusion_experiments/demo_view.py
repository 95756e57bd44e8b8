"""The demo's live view (``sonar_fusion_demo --view``): the four mappers' maps, the true map, the
newest cones, the robot, the counters and, once planned, each rule's paths, forwarded from ROS to
one Foxglove WebSocket server (:class:`fusion_mapper.view.View`): ``/<rule>/map``,
``/ground_truth_map``, ``/cones`` (the first rule's mapper's ``~/cones``: every mapper fuses the
same readings with the same model), ``/robot``, ``/robot/path``, ``/counters``
(``<rule>/<counter>``) and ``/<rule>/plans`` (the paths of each planner's ``evaluate``, red where
unsafe: every few seconds on the maps so far while a client watches, and on the final maps)."""
from __future__ import annotations

import json
import math
import time

import numpy as np

from fusion_mapper.view import Line, View, map_topic, plans_topic
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values

PLAN_PERIOD = 3.0          # s between two rounds of planning on the maps so far, while a client watches


def cone_topic(rule: str) -> str:
    """A demo mapper's ``~/cones`` (node fusion_mapper_node in namespace /<rule>)."""
    return f'/{rule}/fusion_mapper_node/cones'


class DemoView:
    """Subscribes ``node`` to what the view shows and logs it to a View on ``port``."""

    def __init__(self, node, rules: tuple[str, ...], port: int) -> None:
        from nav_msgs.msg import OccupancyGrid, Odometry
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger
        from visualization_msgs.msg import MarkerArray
        self.view = View(port=port, maps=[map_topic(r) for r in rules], truth=True,
                         plans=[plans_topic(r) for r in rules])
        self.node = node
        self.rules = rules
        self.frame = 'odom'
        # each planner's evaluate, made now: found by the time a client watches
        self._evaluate = {rule: node.create_client(Trigger, f'/{rule}/evaluate') for rule in rules}
        self._pending: dict = {}                  # rule -> the evaluate request in flight
        self._asked = -math.inf
        self.counters: dict[str, int] = {}
        for topic in (map_topic(r) for r in rules):
            node.create_subscription(OccupancyGrid, topic, lambda msg, topic=topic: self._grid(topic, msg), MAP_QOS)
        node.create_subscription(OccupancyGrid, '/ground_truth_map',
                                 lambda msg: self._grid('/ground_truth_map', msg), MAP_QOS)
        node.create_subscription(MarkerArray, cone_topic(rules[0]), self._cones, MAP_QOS)
        # best effort, the newest only: a viewer must never hold back the simulator's reliable writer
        node.create_subscription(Odometry, '/odom', self._odom, QoSProfile(
            depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT))

    @property
    def url(self) -> str | None:
        """ws://127.0.0.1:port."""
        return self.view.url

    def _now(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _grid(self, topic: str, msg) -> None:
        cells, geometry = grid_values(msg)
        self.frame = msg.header.frame_id or self.frame
        self.view.grid(topic, cells, geometry, self._now(), msg.header.frame_id or 'odom')
        self.view.catch_up()

    def _cones(self, msg) -> None:
        """A mapper's MarkerArray of cones (LINE_STRIP) and beams (LINE_LIST) as /cones."""
        lines = [Line(np.array([[p.x, p.y] for p in m.points]).reshape(-1, 2), (m.color.r, m.color.g, m.color.b,
                      m.color.a), m.scale.x, strip=m.type == m.LINE_STRIP)
                 for m in msg.markers if m.action == m.ADD and m.type in (m.LINE_STRIP, m.LINE_LIST)]
        frame = next((m.header.frame_id for m in msg.markers if m.header.frame_id), self.frame)
        self.view.cone_lines(lines, self._now(), frame)
        self.view.catch_up()

    def _odom(self, msg) -> None:
        if not self.view.due():                  # at most the view's rate (the simulator sends 80 Hz)
            return
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.view.pose((p.x, p.y, yaw), self._now(), msg.header.frame_id or 'odom')
        self.view.counts(self.counters, self._now())
        self.view.catch_up()
        self.view.sent()

    def count(self, rule: str, values: dict[str, int]) -> None:
        """A mapper's counters (from /diagnostics)."""
        self.counters.update({f'{rule}/{k}': v for k, v in values.items()})
        self.view.counts(self.counters, self._now())

    def replan(self) -> None:
        """While a client is subscribed, every PLAN_PERIOD seconds: ask each rule's planner to
        ``evaluate`` its current map (asynchronously; one request at a time per planner) and show the
        paths of the answers that came (:meth:`plans`)."""
        from std_srvs.srv import Trigger
        for rule, future in list(self._pending.items()):
            if future.done():
                del self._pending[rule]
                answer = future.result()
                if answer is not None and answer.success:
                    self.plans({rule: json.loads(answer.message)}, final=False)
        if self._pending or not self.view.clients() or time.monotonic() - self._asked < PLAN_PERIOD:
            return
        self._asked = time.monotonic()
        for rule, client in self._evaluate.items():
            if client.service_is_ready():
                self._pending[rule] = client.call_async(Trigger.Request())

    def plans(self, results: dict[str, dict], final: bool = True) -> None:
        """Each rule's planned paths (a planner's ``evaluate`` JSON: ``paths`` with their ``points``
        and ``unsafe_points``) on ``/<rule>/plans``; the entity's metadata says on which map
        (``map``: ``final`` or ``so far``), how many were found and how many are unsafe."""
        t = time.time_ns()
        for rule, doc in results.items():
            paths = []
            for path in doc.get('paths') or []:
                if not path or not path.get('points'):
                    continue
                points = np.asarray(path['points'], dtype=float).reshape(-1, 2)
                unsafe = np.zeros(len(points), dtype=bool)
                unsafe[np.asarray(path.get('unsafe_points', []), dtype=np.int64)] = True
                paths.append((points, unsafe))
            self.view.planned(paths, t, self.frame, topic=plans_topic(rule), metadata={
                'map': 'final' if final else 'so far', 'found': f'{len(paths)}/{doc.get("pairs", "?")}',
                'unsafe': str(doc.get('unsafe_paths', '?'))})

    def linger(self) -> None:
        """At the end: serve the last state while a client is connected, until Ctrl-C."""
        if self.view.clients():
            print(f'view: done; serving the final maps on {self.url} while a client is connected (Ctrl-C to stop)',
                  flush=True)
            self.view.linger()

    def close(self) -> None:
        self.view.close()
