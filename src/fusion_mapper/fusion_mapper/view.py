"""A live view of the mapping in Foxglove, without ROS: a Foxglove WebSocket server on localhost
(``foxglove-sdk``) and/or an MCAP file, with the same channels.

Channels (the map frame is the pose topic's frame, ``odom`` when unknown):

- ``/map`` (foxglove.Grid, field ``occupancy`` int8: 0..100, -1 never seen; one per rule in a tool
  that fuses several: ``/<rule>/map``), ``/ground_truth_map`` (foxglove.Grid) where there is one;
- ``/cones`` (foxglove.SceneUpdate): the newest scan's model cones (green echo, grey no echo) and
  laser beams;
- ``/robot`` (foxglove.PoseInFrame) and ``/robot/path`` (foxglove.PosesInFrame): the newest pose
  and the poses so far;
- ``/plans`` (foxglove.SceneUpdate, where a tool plans; ``/<rule>/plans`` in a tool of several
  rules): each path blue, red where it is unsafe;
- ``/counters`` (JSON): what happened to every reading so far.

foxglove-sdk is optional: :class:`View` raises :class:`ViewUnavailableError` when it is not installed.
"""
from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Kind, Readings

from .cone_view import MAX_BEAMS_SHOWN, beam_segments, cone_outlines, newest_scan

if TYPE_CHECKING:
    from .live import LiveMapper
    from .sensor_model import SonarModel

DEFAULT_PORT = 8765
DEFAULT_HOST = '127.0.0.1'
DEFAULT_RATE = 4.0              # Hz: the most a WebSocket client is sent (an MCAP file gets every update)
MAX_PATH_POSES = 20_000         # poses in /robot/path at most (every other one is dropped beyond)
COUNTERS_NAME = 'sonar_fusion.Counters'
COUNTERS_SCHEMA = {'type': 'object', 'title': COUNTERS_NAME,
                   'description': 'What happened to every reading so far (fusion_mapper counters)',
                   'additionalProperties': {'type': 'integer'}}
INSTALL_HINT = 'pip install foxglove-sdk==0.30.3'


class Line(NamedTuple):
    """A line of ``/cones``: its points (n, 2), colour (r, g, b, a), width (m); a strip, or
    segments of point pairs (``strip=False``)."""

    points: np.ndarray
    rgba: tuple[float, float, float, float]
    thickness: float
    strip: bool = True


ECHO, NO_ECHO, BEAM = (0.1, 0.9, 0.2, 0.9), (0.6, 0.6, 0.6, 0.9), (1.0, 0.3, 0.1, 0.6)   # the cones' colours


class ViewUnavailableError(RuntimeError):
    """The live view was asked for and cannot be given (foxglove-sdk missing, port taken)."""


def map_topic(rule: str | None = None) -> str:
    """The channel of a rule's fused map: ``/map``, or ``/<rule>/map`` in a tool of several rules."""
    return '/map' if rule is None else f'/{rule}/map'


def plans_topic(rule: str | None = None) -> str:
    """The channel of the paths planned on a rule's map: ``/plans``, or ``/<rule>/plans``."""
    return '/plans' if rule is None else f'/{rule}/plans'


class View:
    """The channels of the live view, on a WebSocket server (``port``; 0 picks a free port; None:
    no server) and/or in an MCAP file (``mcap``). ``maps``: the fused maps' channels;
    ``truth``: advertise ``/ground_truth_map``; ``plans``: advertise ``/plans`` (True) or these
    plans channels (e.g. one per rule, :func:`plans_topic`). ``rate``: the
    most updates per second a WebSocket client gets (:meth:`due`)."""

    def __init__(self, *, port: int | None = DEFAULT_PORT, host: str = DEFAULT_HOST, mcap: Path | str | None = None,
                 maps: Sequence[str] = ('/map',), truth: bool = False, plans: bool | Sequence[str] = False,
                 rate: float = DEFAULT_RATE, name: str = 'sonar-fusion') -> None:
        try:
            import foxglove
            from foxglove import channels
        except ImportError as exc:
            raise ViewUnavailableError(f'the live view needs foxglove-sdk ({INSTALL_HINT}): {exc}') from None
        if port is None and mcap is None:
            raise ValueError('a View needs a port or an MCAP file')
        _stoppable()      # before the server is up and its address shown: a Ctrl-C from then on is seen
        self._fox = foxglove
        self.context = foxglove.Context()
        ctx = self.context
        self.maps = {t: channels.GridChannel(t, context=ctx) for t in maps}
        self.truth = channels.GridChannel('/ground_truth_map', context=ctx) if truth else None
        self.cones = channels.SceneUpdateChannel('/cones', context=ctx)
        self.robot = channels.PoseInFrameChannel('/robot', context=ctx)
        self.path = channels.PosesInFrameChannel('/robot/path', context=ctx)
        plan_topics = [plans_topic()] if plans is True else list(plans or [])
        self.plans = {t: channels.SceneUpdateChannel(t, context=ctx) for t in plan_topics}
        schema = foxglove.Schema(name=COUNTERS_NAME, encoding='jsonschema',
                                 data=json.dumps(COUNTERS_SCHEMA).encode())
        self.counters = foxglove.Channel('/counters', schema=schema, message_encoding='json', context=ctx)
        self.period = 1.0 / rate if rate > 0 else 0.0
        self._last_sent = -math.inf
        self._last: dict[str, tuple[Any, Any, int]] = {}     # topic -> (channel, message, log time): re-sent
        self._subscribed: set[tuple[int, int]] = set()      # (client id, channel id)
        self._changed = threading.Condition()
        self._new_subscriber = False
        self.trail: list[tuple[int, float, float, float]] = []
        self.last_time, self.frame = 0, 'odom'       # of the last mapper update asked for
        self._sent: tuple[int, int, int] | None = None
        self.writer = foxglove.open_mcap(mcap, allow_overwrite=True, context=ctx) if mcap is not None else None
        self.server = None
        if port is not None:
            try:
                self.server = foxglove.start_server(name=name, host=host, port=port, context=ctx,
                                                    server_listener=_listener(self))
            except Exception as exc:  # the SDK raises its own error for a taken port or a bad host
                self.close()
                raise ViewUnavailableError(f'cannot serve the live view on {host}:{port}: {exc}') from None
        self.host = host

    # -- clients -------------------------------------------------------------------------------
    @property
    def port(self) -> int | None:
        """The server's port (the one picked when asked for 0); None without a server."""
        return None if self.server is None else int(self.server.port)

    @property
    def url(self) -> str | None:
        """ws://host:port for Foxglove's Open connection; None without a server."""
        return None if self.server is None else f'ws://{self.host}:{self.port}'

    def clients(self) -> int:
        """WebSocket clients subscribed to at least one channel now."""
        with self._changed:
            return len({c for c, _ in self._subscribed})

    def _subscribe(self, client: int, channel: int) -> None:
        with self._changed:
            self._subscribed.add((client, channel))
            self._new_subscriber = True
            self._changed.notify_all()

    def _unsubscribe(self, client: int, channel: int) -> None:
        with self._changed:
            self._subscribed.discard((client, channel))
            self._changed.notify_all()

    def wait_for_client(self, seconds: float) -> bool:
        """Wait up to ``seconds`` for a client to subscribe; True if one has."""
        _stoppable()
        deadline = time.monotonic() + seconds
        with self._changed:
            while not self._subscribed:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.5))     # short waits: Ctrl-C is seen between them
            return True

    def linger(self) -> None:
        """Serve the last update while a client is subscribed (a client subscribing now gets it
        again); returns when none is left. Ctrl-C (KeyboardInterrupt) ends it too."""
        _stoppable()
        while True:
            with self._changed:
                if not self._subscribed:
                    return
                if not self._new_subscriber:
                    self._changed.wait(0.5)
            self.catch_up()

    def catch_up(self) -> None:
        """If a client subscribed since the last call, :meth:`resend` (a late client gets the true
        map, which is sent once, and the rest at once)."""
        with self._changed:
            resend, self._new_subscriber = self._new_subscriber, False
        if resend:
            self.resend()

    def resend(self) -> None:
        """Log the last message of every channel again (for clients that subscribed since)."""
        for channel, msg, t in list(self._last.values()):
            channel.log(msg, log_time=t)

    # -- publishing ----------------------------------------------------------------------------
    def watched(self) -> bool:
        """True when updates go somewhere: an MCAP file, or a subscribed client."""
        return self.writer is not None or (self.server is not None and bool(self._subscribed))

    def due(self) -> bool:
        """True when an update should be built now: always for an MCAP file, else when a client
        is subscribed and the last update went out at least 1 / rate seconds ago."""
        if self.writer is not None:
            return True
        if self.server is None or not self._subscribed:
            return False
        return time.monotonic() - self._last_sent >= self.period

    def sent(self) -> None:
        """Note that an update went out now (:meth:`due` counts from it)."""
        self._last_sent = time.monotonic()

    def _log(self, channel, msg, t_ns: int) -> None:
        channel.log(msg, log_time=t_ns)
        self._last[channel.topic()] = (channel, msg, t_ns)

    def grid(self, topic: str, occupancy: np.ndarray, geometry: GridGeometry, t_ns: int, frame: str) -> None:
        """A map (OccupancyGrid values, rows from the origin's) on ``topic`` (a map channel or
        ``/ground_truth_map``)."""
        m = self._fox.messages
        channel = self.truth if topic == '/ground_truth_map' else self.maps[topic]
        if channel is None:
            raise ValueError('this View has no /ground_truth_map channel (truth=False)')
        cells = np.ascontiguousarray(occupancy, dtype=np.int8)
        msg = m.Grid(timestamp=_stamp(m, t_ns), frame_id=frame,
                     pose=m.Pose(position=m.Vector3(x=geometry.origin_x, y=geometry.origin_y, z=0.0),
                                 orientation=m.Quaternion(w=1.0)),
                     column_count=geometry.width,
                     cell_size=m.Vector2(x=geometry.resolution, y=geometry.resolution),
                     row_stride=geometry.width, cell_stride=1,
                     fields=[m.PackedElementField(name='occupancy', offset=0,
                                                  type=m.PackedElementFieldNumericType.Int8)],
                     data=cells.tobytes())
        self._log(channel, msg, t_ns)

    def pose(self, pose: tuple[float, float, float], t_ns: int, frame: str) -> None:
        """The robot's newest pose (x, y, yaw), and the path of the poses given so far."""
        m = self._fox.messages
        self.trail.append((t_ns, *pose))
        if len(self.trail) > MAX_PATH_POSES:
            self.trail = self.trail[::2]
        self._log(self.robot, m.PoseInFrame(timestamp=_stamp(m, t_ns), frame_id=frame, pose=_pose(m, *pose)), t_ns)
        self._log(self.path, m.PosesInFrame(timestamp=_stamp(m, t_ns), frame_id=frame,
                                            poses=[_pose(m, x, y, yaw) for _, x, y, yaw in self.trail]), t_ns)

    def newest_cones(self, latest: Mapping[bool, Readings], model: SonarModel, t_ns: int, frame: str) -> None:
        """The newest scan's cones (sonar, ``latest[False]``) and beams (laser, ``latest[True]``)."""
        lines: list[Line] = []
        for laser, readings in latest.items():
            scan = newest_scan(readings)
            if laser:
                segments = beam_segments(scan)
                shown = segments[::max(1, -(-len(segments) // MAX_BEAMS_SHOWN))].reshape(-1, 2)
                lines.append(Line(shown, BEAM, 0.01, strip=False))
                continue
            outlines, kinds = cone_outlines(scan, model)
            lines += [Line(outline, ECHO if kind == Kind.ECHO else NO_ECHO, 0.02)
                      for outline, kind in zip(outlines, kinds.tolist(), strict=True)]
        self.cone_lines(lines, t_ns, frame)

    def cone_lines(self, lines: Sequence[Line], t_ns: int, frame: str) -> None:
        """``/cones``: these lines (the newest cones, e.g. as a mapper node drew them), replacing the last."""
        m = self._fox.messages
        kind = m.LinePrimitiveLineType
        prims = [m.LinePrimitive(type=kind.LineStrip if ln.strip else kind.LineList, thickness=ln.thickness,
                                 color=m.Color(r=ln.rgba[0], g=ln.rgba[1], b=ln.rgba[2], a=ln.rgba[3]),
                                 points=_points(m, ln.points))
                 for ln in lines]
        entity = m.SceneEntity(timestamp=_stamp(m, t_ns), frame_id=frame, id='newest', lines=prims)
        self._log(self.cones, m.SceneUpdate(entities=[entity]), t_ns)

    def planned(self, paths: Sequence[tuple[np.ndarray, np.ndarray]], t_ns: int, frame: str, *,
                topic: str = '/plans', metadata: Mapping[str, str] | None = None) -> None:
        """Planned paths on ``topic``: each ``(points (n, 2), unsafe (n,) bool)``, blue, red at its
        unsafe points; ``metadata``: the entity's key/value pairs (Foxglove shows them)."""
        if topic not in self.plans:
            raise ValueError(f'this View has no {topic} channel (plans: {", ".join(self.plans) or "none"})')
        m = self._fox.messages
        blue, red = m.Color(r=0.1, g=0.43, b=1.0, a=1.0), m.Color(r=1.0, g=0.1, b=0.1, a=1.0)
        lines = [m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.05, points=_points(m, pts),
                                 colors=[red if u else blue for u in np.asarray(unsafe, dtype=bool).tolist()])
                 for pts, unsafe in paths]
        entity = m.SceneEntity(timestamp=_stamp(m, t_ns), frame_id=frame, id='plans', lines=lines,
                               metadata=[m.KeyValuePair(key=k, value=str(v)) for k, v in (metadata or {}).items()])
        self._log(self.plans[topic], m.SceneUpdate(entities=[entity]), t_ns)

    def counts(self, counters: Mapping[str, int], t_ns: int) -> None:
        """The counters (name -> count)."""
        self._log(self.counters, json.dumps({k: int(v) for k, v in counters.items()}).encode(), t_ns)

    def mapper(self, live: LiveMapper, t_ns: int, frame: str = 'odom', *, topic: str = '/map',
               force: bool = False) -> bool:
        """One update from a LiveMapper: its map on ``topic``, the newest cones, the robot's
        newest pose, the counters; only when :meth:`due` (or ``force``: unless this very state was
        sent). True if it was sent."""
        self.last_time, self.frame = t_ns, frame
        self.catch_up()
        key = (id(live), live.version, t_ns)
        if not (self.due() or force) or (force and key == self._sent):
            return False
        self._sent = key
        self.grid(topic, live.occupancy(), live.geometry, t_ns, frame)
        self.newest_cones(live.latest, live.model, t_ns, frame)
        pose = newest_pose(live)
        if pose is not None:
            self.pose(pose, t_ns, frame)
        self.counts(live.counters.summary(), t_ns)
        self.sent()
        return True

    def close(self) -> None:
        """Stop the server and finish the MCAP file."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        if self.server is not None:
            self.server.stop()
            self.server = None


def _stoppable() -> None:
    """Ctrl-C and SIGTERM raise KeyboardInterrupt while the tool waits, even if it was started
    with SIGINT ignored (a background job of a script inherits that, and Python then keeps it)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.default_int_handler)


def newest_pose(live: LiveMapper) -> tuple[float, float, float] | None:
    """The newest pose a LiveMapper holds (x, y, yaw), None before the first."""
    poses = live.poses
    if hasattr(poses, 'pose'):               # a fixed pose
        return poses.pose
    newest = poses.newest_ns
    if newest is None:
        return None
    codes, found = poses.lookup_many(np.array([newest], dtype=np.int64))
    x, y, yaw = found[0].tolist()
    return None if not all(math.isfinite(v) for v in (x, y, yaw)) else (x, y, yaw)


def _listener(view: View):
    """A foxglove ServerListener telling ``view`` who is subscribed to what."""
    from foxglove import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            view._subscribe(client.id, channel.id)

        def on_unsubscribe(self, client, channel) -> None:
            view._unsubscribe(client.id, channel.id)
    return Listener()


def _stamp(m, t_ns: int):
    return m.Timestamp(int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000))


def _pose(m, x: float, y: float, yaw: float):
    return m.Pose(position=m.Vector3(x=float(x), y=float(y), z=0.0),
                  orientation=m.Quaternion(z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


def _points(m, xy: np.ndarray) -> list:
    return [m.Point3(x=x, y=y, z=0.02) for x, y in np.asarray(xy, dtype=float).tolist()]


__all__ = ['DEFAULT_PORT', 'DEFAULT_RATE', 'Line', 'View', 'ViewUnavailableError', 'map_topic', 'newest_pose',
           'plans_topic']
