"""The mapper's evidence for a fleet's merger (``publish_evidence``): sonar_fusion_msgs/EvidenceTiles
on ``evidence_topic`` at ``evidence_rate``, the tiles changed since the previous message, and the
service ``<evidence_topic>_state`` (GetEvidence) that answers with all of it. At least every
``evidence_heartbeat`` seconds a message goes out, empty when nothing changed: a merger sees a lost
last message, or a restarted mapper, while the robot stands still.

Every run of the node is a session of its own (a random 63-bit id); its first message is a full
state (so a mapper that restarts from its checkpoint republishes everything it holds), and every
message has the next sequence number: a merger that sees a gap asks for the full state.
The grid is read through its public API only (``evidence_layers()``, ``count``, ``visits``,
``geometry``, ``rule``, ``lam``)."""
from __future__ import annotations

import secrets
import time

import numpy as np
from rclpy.node import Node

from ..evidence_tiles import Snapshot, TileLayout, changed_tiles
from ..merge import MergeError
from .evidence_wire import EVIDENCE_QOS, Header, message_bytes, to_message


def evidence_types():
    """(EvidenceTiles, GetEvidence); ValueError naming the package when it is not installed."""
    try:
        from sonar_fusion_msgs.msg import EvidenceTiles
        from sonar_fusion_msgs.srv import GetEvidence
    except ImportError as exc:
        raise ValueError('publish_evidence needs the sonar_fusion_msgs package (ros2_ws/interfaces, built by '
                         f'scripts/build_interfaces.sh), which this installation does not have: {exc}') from None
    return EvidenceTiles, GetEvidence


class EvidenceSender:
    """Publishes a LiveMapper's evidence as tiles; ``tick()`` on the node's timer."""

    def __init__(self, node: Node, live, topic: str, tile_size: int, frame: str, heartbeat: float = 0.0,
                 compress: bool = True):
        self.msg_type, srv_type = evidence_types()
        self.node = node
        self.live = live
        self.tile_size = tile_size
        self.frame = frame
        self.robot = node.get_namespace()
        self.session = secrets.randbits(63) or 1
        self.sequence = 0
        self.pub = node.create_publisher(self.msg_type, topic, EVIDENCE_QOS)
        node.create_service(srv_type, topic + '_state', self._on_full_state)
        self.sent: Snapshot | None = None
        self.lattice: tuple[float, float] | None = None
        self.tiles_sent = 0
        self.bytes_sent = 0
        self.full_states = 0
        self.seconds = 0.0
        self.heartbeat = heartbeat
        self.compress = compress
        self.sent_at = 0.0

    def _layout(self, snap: Snapshot) -> TileLayout:
        """The tiles over the snapshot's grid, on the lattice of the first one (a new lattice
        when a grid leaves it, which only a full state can tell a merger)."""
        g = snap.geometry
        if self.lattice is not None:
            layout = TileLayout(g, self.lattice, self.tile_size)
            try:
                layout.first()
                return layout
            except MergeError:
                self.sent = None
        self.lattice = (g.origin_x, g.origin_y)
        return TileLayout(g, self.lattice, self.tile_size)

    def tick(self) -> None:
        """Publish what changed since the previous message (nothing when nothing did)."""
        start = time.perf_counter()
        snap = Snapshot.of_grid(self.live.grid)
        layout = self._layout(snap)
        sent = self.sent
        full = sent is None or sent.rule != snap.rule or sent.dombi_lambda != snap.dombi_lambda
        old = Snapshot.empty(snap.rule, snap.dombi_lambda, snap.geometry) if full or sent is None \
            else sent.embedded(snap.geometry)
        rows, cols = changed_tiles(layout, snap, old)
        beat = self.heartbeat > 0 and start - self.sent_at >= self.heartbeat
        if len(rows) or full or beat:
            self.sequence += 1
            self._publish(layout, snap, rows, cols, full)
            self.sent = snap
        self.seconds += time.perf_counter() - start

    def _message(self, layout: TileLayout, snap: Snapshot, rows: np.ndarray, cols: np.ndarray, full: bool):
        msg = to_message(self.msg_type(), layout, snap, rows, cols,
                         Header(self.robot, self.session, self.sequence, full), self.compress)
        msg.header.frame_id = self.frame
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return msg

    def _publish(self, layout: TileLayout, snap: Snapshot, rows: np.ndarray, cols: np.ndarray, full: bool) -> None:
        msg = self._message(layout, snap, rows, cols, full)
        self.pub.publish(msg)
        self.sent_at = time.perf_counter()
        self.tiles_sent += len(rows)
        self.bytes_sent += message_bytes(msg)
        self.full_states += int(full)

    def _on_full_state(self, request, response):
        """All the evidence now, numbered as the last message published (later messages hold
        what changed after it)."""
        snap = Snapshot.of_grid(self.live.grid)
        layout = self._layout(snap)
        empty = Snapshot.empty(snap.rule, snap.dombi_lambda, snap.geometry)
        rows, cols = changed_tiles(layout, snap, empty)
        response.evidence = self._message(layout, snap, rows, cols, True)
        response.success = True
        response.message = f'{len(rows)} tiles of {self.robot}, as of message {self.sequence}'
        self.full_states += 1
        return response

    def counters(self) -> dict[str, str]:
        """For /diagnostics."""
        return {'evidence/messages': str(self.sequence), 'evidence/tiles_sent': str(self.tiles_sent),
                'evidence/bytes_sent': str(self.bytes_sent), 'evidence/full_states': str(self.full_states),
                'evidence/seconds': f'{self.seconds:.3f}'}
