"""The demo's live view (``sonar_fusion_demo --view``): the four mappers' maps, the true map, the
robot and the counters, forwarded from ROS to one Foxglove WebSocket server
(:class:`fusion_mapper.view.View`): ``/<rule>/map``, ``/ground_truth_map``, ``/robot``,
``/robot/path``, ``/counters`` (``<rule>/<counter>``)."""
from __future__ import annotations

import math

from fusion_mapper.view import View, map_topic
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values


class DemoView:
    """Subscribes ``node`` to what the view shows and logs it to a View on ``port``."""

    def __init__(self, node, rules: tuple[str, ...], port: int) -> None:
        from nav_msgs.msg import OccupancyGrid, Odometry
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        self.view = View(port=port, maps=[map_topic(r) for r in rules], truth=True)
        self.node = node
        self.counters: dict[str, int] = {}
        for topic in (map_topic(r) for r in rules):
            node.create_subscription(OccupancyGrid, topic, lambda msg, topic=topic: self._grid(topic, msg), MAP_QOS)
        node.create_subscription(OccupancyGrid, '/ground_truth_map',
                                 lambda msg: self._grid('/ground_truth_map', msg), MAP_QOS)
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
        self.view.grid(topic, cells, geometry, self._now(), msg.header.frame_id or 'odom')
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

    def linger(self) -> None:
        """At the end: serve the last state while a client is connected, until Ctrl-C."""
        if self.view.clients():
            print(f'view: done; serving the final maps on {self.url} while a client is connected (Ctrl-C to stop)',
                  flush=True)
            self.view.linger()

    def close(self) -> None:
        self.view.close()
