"""``fusion_mapper_node``: fuse Range readings into nav_msgs/OccupancyGrid with a selectable rule.

Subscribes ``range_topics`` (sensor_msgs/Range), ``scan_topics`` (sensor_msgs/LaserScan, each beam
a narrow cone fused with the laser's model constants) and ``odom`` (nav_msgs/Odometry, or
geometry_msgs/PoseWithCovarianceStamped with ``pose_source: pose``). Publishes ``map``
(0..100, -1 never seen; KeepLast(1), reliable, transient_local) at ``publish_rate``, for
dempster_shafer also ``map_ignorance`` (m_I as 0..100), and counters on ``/diagnostics`` once a
second. Services ``~/reset`` and ``~/save_map`` (std_srvs/Trigger). ``fusion_rule`` and
``dombi_lambda`` can be changed at run time: an invalid value is refused with a reason; a valid
change re-fuses every reading kept so far with the new rule (nothing is lost).
"""
from __future__ import annotations

import array
import math
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan, PointCloud, PointCloud2, PointField, Range
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS
from sonar_fusion_common.geometry import GridGeometry, pose_2d, quaternion_to_yaw
from sonar_fusion_common.mapio import save_map
from sonar_fusion_common.params import Param, declare_all, refusal
from sonar_fusion_common.readings import Kind
from sonar_fusion_common.ring import load_ring
from sonar_fusion_common.ros_messages import MAP_QOS, ns_to_stamp, occupancy_grid, sensor_qos, stamp_to_ns
from sonar_fusion_common.runner import run_node

from ..cdr import parse_pose, parse_range
from ..checkpoint import load_checkpoint, save_checkpoint
from ..cone_view import beam_segments, cone_outlines, newest_scan
from ..gaps import GapCounter
from ..grids import MAX_GRID_LAMBDA, warm_up
from ..laser import LASER_DELTA_R, LASER_K_E, LASER_K_O, laser_model
from ..live import EXTENTS, LiveMapper
from ..rules import RULES
from ..sensor_model import PROFILES, SonarModel
from ..tf_source import make_tf_source

REFUSE_SLICE_S = 0.05   # a rule switch re-fuses this long per fusion tick (the node keeps answering)

DEFAULT_TOPICS = [f'sonar/range_{i}' for i in range(8)]
POSE_SOURCES = ('odometry', 'pose', 'tf', 'fixed')
QOS_MODES = ('auto', 'best_effort', 'reliable')
DRAIN = 64           # rounds over the input subscriptions a callback takes while their queues hold more


def cloud2_xy(msg: PointCloud2) -> np.ndarray:
    """(n, 2) x, y of a PointCloud2 with FLOAT32 x and y fields (NaN rows if they are missing)."""
    fields = {f.name: f for f in msg.fields}
    n = msg.width * msg.height
    if not ('x' in fields and 'y' in fields) or any(fields[k].datatype != PointField.FLOAT32 for k in 'xy'):
        return np.full((n, 2), np.nan)
    order = '>' if msg.is_bigendian else '<'
    dtype = np.dtype({'names': ['x', 'y'], 'formats': [order + 'f4'] * 2,
                      'offsets': [fields['x'].offset, fields['y'].offset], 'itemsize': msg.point_step})
    pts = np.frombuffer(bytes(msg.data), dtype=dtype, count=n)
    return np.stack([pts['x'], pts['y']], axis=1).astype(np.float64)


_MODEL = SonarModel()
PARAMETERS = (
    Param('range_topics', DEFAULT_TOPICS, 'sensor_msgs/Range topics to fuse'),
    Param('scan_topics', [''], "sensor_msgs/LaserScan topics to fuse (mounts: the ring YAML's lasers, or TF)"),
    Param('odom_topic', 'odom', 'robot pose topic'),
    Param('pointcloud_topics', [''], 'sensor_msgs/PointCloud sonar topics (RosAria /RosAria/sonar)'),
    Param('pointcloud2_topics', [''], 'sensor_msgs/PointCloud2 sonar topics (RosAria /RosAria/sonar_pointcloud2)'),
    Param('pose_source', 'odometry',
          'odometry (nav_msgs/Odometry) | pose (PoseWithCovarianceStamped) | tf | fixed (a stationary rig at '
          'fixed_pose)', choices=POSE_SOURCES),
    Param('fixed_pose', [0.0, 0.0, 0.0], 'pose_source fixed: [x, y, yaw] of the base frame in the map frame (m, rad)'),
    Param('use_tf', True, 'ask TF for sensor mounts (where tf2_ros exists), the ring YAML as fallback'),
    Param('base_frame', 'base_link', 'robot frame of the mounts (TF)'),
    Param('tf_map_frame', 'odom', 'frame of robot poses from TF'),
    Param('fusion_rule', 'bayes', 'fuzzy_max | fuzzy_dombi | bayes | dempster_shafer', choices=RULES, read_only=False),
    Param('dombi_lambda', 4.0, "Dombi's lambda (eq. 6)", lo=1e-6, hi=MAX_GRID_LAMBDA, read_only=False),
    Param('publish_cones', True,
          'publish the latest sonar cones and laser beams (visualization_msgs/MarkerArray on ~/cones, at '
          'publish_rate)'),
    Param('publish_rate', 2.0, 'map publications per second', lo=0.01, hi=100.0),
    Param('width', 200, 'grid width (cells)', lo=1, hi=100000),
    Param('height', 150, 'grid height (cells)', lo=1, hi=100000),
    Param('resolution', 0.1, 'cell size (m)', lo=1e-4, hi=100.0),
    Param('origin_x', 0.0, 'x of the grid corner in the map frame (m)'),
    Param('origin_y', 0.0, 'y of the grid corner in the map frame (m)'),
    Param('map_extent', 'auto',
          'auto: the map grows in chunks wherever readings reach (the grid parameters give its start); fixed: '
          'it keeps the grid parameters, readings reaching off it are clipped and counted', choices=EXTENTS),
    Param('max_cells', DEFAULT_MAX_CELLS, 'largest map (cells) an auto extent grows to', lo=1, hi=2**40),
    Param('map_frame', '', "frame of the map (empty: the pose messages' frame)"),
    Param('sensor_ring', 'sim_ring8', 'ring preset (sim_ring8 | pioneer_p3dx | nomad200) or ring YAML path'),
    Param('k_e', _MODEL.k_e, 'emptiness scale k_E', lo=0.0, hi=1.0),
    Param('k_o', _MODEL.k_o, 'occupancy scale k_O', lo=0.0, hi=1.0),
    Param('delta_r', _MODEL.delta_r, 'half-width of the occupied band (m)', lo=1e-3, hi=10.0),
    Param('occupancy_profile', _MODEL.occupancy_profile, 'cusp | parabolic', choices=PROFILES),
    Param('visibility_range', 0.0, 'far-range attenuation rho_v (m); 0 = off', lo=0.0, hi=1000.0),
    Param('clear_on_max_reading', True, 'a no-echo reading clears its cone'),
    Param('fov_scale', _MODEL.fov_scale,
          "the model spreads a reading over this fraction of the sensor's field of view (1 for a real sonar; "
          "0.3 for the simulator's axis echoes)", lo=0.01, hi=1.0),
    Param('laser_k_e', LASER_K_E, 'laser model k_E', lo=0.0, hi=1.0),
    Param('laser_k_o', LASER_K_O, 'laser model k_O', lo=0.0, hi=1.0),
    Param('laser_delta_r', LASER_DELTA_R, 'laser model delta_r (m)', lo=1e-3, hi=10.0),
    Param('laser_beam_width', 0.0,
          'width of a laser beam (rad); 0: angle_increment times beam_stride (the beams tile the scan)',
          lo=0.0, hi=math.pi),
    Param('beam_stride', 1, 'fuse every n-th beam of a scan', lo=1, hi=100000),
    Param('neighbour_safe', True, 'free space of one sonar never erases an obstacle a sonar of the same scan sees'),
    Param('sensor_qos', 'auto',
          'auto (each input topic subscribed once a publisher of it is seen: reliable, KEEP_ALL, where every '
          'publisher offers reliable, else best effort, as ros2 bag record does) | best_effort (matches any '
          'driver) | reliable (KEEP_ALL: loses nothing, matches reliable publishers only)', choices=QOS_MODES),
    Param('pose_timeout', 2.0,
          'how long a reading waits for a pose at or after its stamp (s of steady time; more than the pose '
          'period)', lo=0.0, hi=600.0),
    Param('max_kept_readings', 2_000_000,
          'fused readings kept to re-fuse on a rule change (the oldest are given up beyond it: memory stays '
          'bounded on long runs; 0 keeps none)', lo=0, hi=2**40),
    Param('save_dir', 'maps', 'folder ~/save_map writes into'),
    Param('map_name', 'map', 'file name (no folders) ~/save_map writes'),
    Param('checkpoint_period', 0.0,
          'seconds between checkpoints of the evidence into save_dir/<map_name>.checkpoint.npz (written '
          'atomically); 0 = none', lo=0.0, hi=86400.0),
    Param('resume', False, 'reload save_dir/<map_name>.checkpoint.npz at start, if it exists'),
)


class FusionMapperNode(Node):
    """Thin ROS shell around :class:`fusion_mapper.live.LiveMapper`."""

    def __init__(self) -> None:
        super().__init__('fusion_mapper_node')
        p = declare_all(self, PARAMETERS)
        topics = [t for t in p['range_topics'] if t]
        scan_topics = [t for t in p['scan_topics'] if t]
        odom_topic = p['odom_topic']
        # string arrays default to [''] (none): a parameter without a value is left out of get_parameters,
        # and so ros2 param dump printed nothing at all
        clouds = [t for t in p['pointcloud_topics'] if t]
        clouds2 = [t for t in p['pointcloud2_topics'] if t]
        self.pose_source = p['pose_source']
        self.publish_rate = p['publish_rate']
        self.map_frame = p['map_frame']
        self.qos_mode = p['sensor_qos']
        self.save_dir = Path(p['save_dir'])
        self.map_name = p['map_name']
        self.ring = load_ring(p['sensor_ring'])
        self.tf = make_tf_source(self, p['base_frame'], p['tf_map_frame']) \
            if p['use_tf'] or self.pose_source == 'tf' else None
        if self.pose_source == 'tf' and self.tf is None:
            raise ValueError('pose_source "tf" needs tf2_ros, which this installation does not have')
        geometry = GridGeometry(width=p['width'], height=p['height'], resolution=p['resolution'],
                                origin_x=p['origin_x'], origin_y=p['origin_y'])
        model = SonarModel(k_e=p['k_e'], k_o=p['k_o'], delta_r=p['delta_r'], occupancy_profile=p['occupancy_profile'],
                           visibility_range=p['visibility_range'] or None,
                           clear_on_max_reading=p['clear_on_max_reading'], fov_scale=p['fov_scale'])
        self.live = LiveMapper(geometry, self.ring, rule=p['fusion_rule'], model=model, dombi_lambda=p['dombi_lambda'],
                               neighbour_safe=p['neighbour_safe'], pose_timeout_ns=int(p['pose_timeout'] * 1e9),
                               extent=p['map_extent'], max_cells=p['max_cells'],
                               fixed_pose=tuple(p['fixed_pose']) if self.pose_source == 'fixed' else None,
                               max_kept_readings=p['max_kept_readings'],
                               laser=laser_model(p['laser_k_e'], p['laser_k_o'], p['laser_delta_r']),
                               beam_stride=p['beam_stride'], laser_beam_width=p['laser_beam_width'] or None)
        checkpoint_period, resume = p['checkpoint_period'], p['resume']
        self.checkpoint_path = self._file_in_save_dir('.checkpoint.npz') if checkpoint_period or resume else None
        resumed = ''
        if resume and self.checkpoint_path is not None and self.checkpoint_path.exists():
            n = load_checkpoint(self.live, self.checkpoint_path)
            resumed = f'; resumed {n} fused readings from {self.checkpoint_path}'
        self._rule_target = (self.live.rule, self.get_parameter('dombi_lambda').value)
        self._change_started = 0.0
        self.add_on_set_parameters_callback(self._check_parameters)
        # compile the kernel before subscribing: no reading waits (or overflows a queue) meanwhile
        compile_s = warm_up(self.live.rule)
        self._range_subs: dict = {}
        self.gaps = GapCounter()                 # best effort: estimate what never arrived
        self._best_effort: set[str] = set()      # topics subscribed best effort
        self._unsubscribed: dict[str, tuple] = {}    # auto: topics waiting for their first publisher
        for topic in topics:
            # raw bytes, parsed by a fixed-layout CDR reader: about 15 times cheaper than a message object
            self._subscribe(Range, topic, lambda raw, t=topic: self._on_range(t, raw), raw=True,
                            keep=lambda sub, t=topic: self._range_subs.__setitem__(t, sub))
        for topic in scan_topics:
            self._subscribe(LaserScan, topic, lambda msg, t=topic: self._on_scan(t, msg))
        for topic in clouds:
            self._subscribe(PointCloud, topic, lambda msg, t=topic: self._on_cloud(
                t, msg.header, np.array([[q.x, q.y] for q in msg.points], dtype=np.float64).reshape(-1, 2)))
        for topic in clouds2:
            self._subscribe(PointCloud2, topic, lambda msg, t=topic: self._on_cloud(t, msg.header, cloud2_xy(msg)))
        self._pose_sub = None
        self._pose_kind = Odometry if self.pose_source == 'odometry' else PoseWithCovarianceStamped
        if self.pose_source in ('odometry', 'pose'):
            self._subscribe(self._pose_kind, odom_topic, self._on_pose_bytes, raw=True,
                            keep=lambda sub: setattr(self, '_pose_sub', sub))
        # the node's cadence runs on the steady clock: with use_sim_time a stopped /clock (a bag that
        # ended) must not stop fusing the last readings nor reporting the counters
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._adopt_timer = self.create_timer(0.1, self._adopt, clock=self._steady) if self._unsubscribed else None
        self.map_pub = self.create_publisher(OccupancyGrid, 'map', MAP_QOS)
        self.cones_pub = self.create_publisher(MarkerArray, '~/cones', 1) if p['publish_cones'] else None
        self._cones_shown: dict[bool, int] = {}
        self.ign_pub = self.create_publisher(OccupancyGrid, 'map_ignorance', MAP_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/save_map', self._on_save)
        self._published_version = -1
        self._warned: set[str] = set()
        self._tf_mounts: set[str] = set()
        self._frame = ''
        self.create_timer(0.02, self._fuse, clock=self._steady)
        self.create_timer(1.0 / self.publish_rate, self._publish, clock=self._steady)
        self.create_timer(1.0, self._diagnostics, clock=self._steady)
        self._checkpointed = self.live.version
        if checkpoint_period:
            self.create_timer(checkpoint_period, self._checkpoint, clock=self._steady)
        self.get_logger().info(
            f'rule {self.live.rule}, {len(topics)} range topics, {len(scan_topics)} scan topics, '
            f'{len(clouds) + len(clouds2)} cloud topics, ring "{p["sensor_ring"]}" ({len(self.ring.mounts)} sensors, '
            f'{len(self.ring.lasers)} lasers), '
            f'mounts from {"TF, the ring YAML as fallback" if self.tf else "the ring YAML (tf2 not in use)"}, '
            f'poses from {self._pose_text(odom_topic, p["fixed_pose"])}, grid {geometry.width}x{geometry.height} at '
            f'{geometry.resolution} m ({p["map_extent"]} extent), input QoS {self.qos_mode}; ready (kernel loaded in '
            f'{compile_s:.1f} s){resumed}')
        self._geometry = self.live.geometry

    # -- input QoS ----------------------------------------------------------------------------
    def _subscribe(self, kind, topic: str, callback, *, raw: bool = False, keep=None) -> None:
        """Subscribe now (best_effort, reliable), or once the topic's first publisher is seen (auto)."""
        def make(reliable: bool) -> None:
            warned: list[bool] = []

            def incompatible(status, topic=topic) -> None:   # a publisher this QoS cannot match
                if not warned:
                    warned.append(True)
                    self.get_logger().warning(
                        f'{topic}: a publisher offers a QoS this {"reliable" if reliable else "best effort"} '
                        f'subscription does not match ({status.total_count} so far): its messages are not '
                        f'received; set sensor_qos to match it (best_effort matches every publisher)')
            sub = self.create_subscription(kind, topic, callback, sensor_qos(reliable), raw=raw,
                                           event_callbacks=SubscriptionEventCallbacks(incompatible_qos=incompatible))
            if not reliable:
                self._best_effort.add(topic)
            if keep is not None:
                keep(sub)
        if self.qos_mode == 'auto':
            self._unsubscribed[topic] = (make, len(self._unsubscribed))
        else:
            make(self.qos_mode == 'reliable')

    def _adopt(self) -> None:
        """auto: subscribe to each topic whose publishers have appeared, with the QoS they offer."""
        for topic, (make, _) in list(self._unsubscribed.items()):
            offered = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
            if not offered:
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in offered)
            make(reliable)
            del self._unsubscribed[topic]
            self.get_logger().info(f'{topic}: {len(offered)} publisher(s), subscribed '
                                   f'{"reliable (KEEP_ALL)" if reliable else "best effort"}')
        if not self._unsubscribed and self._adopt_timer is not None:
            self._adopt_timer.cancel()

    def _pose_text(self, topic: str, fixed_pose: list[float]) -> str:
        if self.pose_source == 'tf':
            return 'TF'
        if self.pose_source == 'fixed':
            return f'the fixed pose {fixed_pose}'
        return f'{self.pose_source} on {topic}'


    # -- inputs -------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        """Arrival time on the steady clock: how long a reading has waited, whatever the ROS time."""
        return self._steady.now().nanoseconds

    def _on_range(self, topic: str, raw: bytes) -> None:
        """One Range message from the executor, then what else is queued, taken straight from the
        subscriptions: the executor's cost per message (a task per callback) dominates otherwise."""
        self._range(topic, raw)
        self._drain()

    def _drain(self) -> None:
        """Up to DRAIN rounds of one message from the pose subscription and from every Range
        subscription, in turn, as the executor takes them: a scan's readings stay together and
        no reading is taken far ahead of its pose."""
        subs = [(t, s) for t, s in self._range_subs.items()]
        for _ in range(DRAIN):
            took = False
            if self._pose_sub is not None:
                with self._pose_sub.handle:
                    taken = self._pose_sub.handle.take_message(self._pose_kind, True)
                if taken is not None:
                    self._on_pose_bytes(taken[0])
                    took = True
            for topic, sub in subs:
                with sub.handle:
                    taken = sub.handle.take_message(Range, True)
                if taken is not None:
                    self._range(topic, taken[0])
                    took = True
            if not took:
                return

    def _range(self, topic: str, raw: bytes) -> None:
        fields = parse_range(raw)
        if fields is None:                   # another layout (big endian, say): the full deserialiser
            try:
                msg = deserialize_message(raw, Range)
            except Exception:  # noqa: BLE001 -- bytes that are no Range: counted, never fatal
                self.live.reject(topic, 'invalid')
                return
            fields = (stamp_to_ns(msg.header.stamp), msg.header.frame_id, msg.field_of_view, msg.min_range,
                      msg.max_range, msg.range)
        stamp, frame, fov, lo, hi, value = fields
        if self.tf is not None:
            self._from_tf(frame, stamp, self.live.set_mount)
        if topic in self._best_effort:
            self.gaps.note(topic, stamp)
        reason = self.live.add_range(topic, frame, stamp, value, fov, lo, hi, self._now_ns())
        if reason == 'unknown_frame' and frame not in self._warned:
            self._warned.add(frame)
            hint = ' (an empty frame_id: give the sensor\'s topic in the ring YAML, topic: ...)' if not frame else ''
            self.get_logger().warning(f'{topic}: frame_id "{frame}"{hint} is not in the sensor ring '
                                      f'"{self.ring.source}"; its readings are dropped and counted')

    def _from_tf(self, frame: str, stamp: int, set_mount) -> None:
        """TF's mount of a sensor frame the first time it is seen, and with pose_source tf the
        robot pose at the reading's stamp."""
        assert self.tf is not None  # called only with TF in use
        if frame not in self._tf_mounts:
            mount = self.tf.mount(frame)
            if mount is not None:
                self._tf_mounts.add(frame)
                set_mount(frame, mount)
        if self.pose_source == 'tf':
            pose = self.tf.pose(ns_to_stamp(stamp))
            if pose is not None:
                self.live.add_pose(stamp, pose)

    def _on_scan(self, topic: str, msg: LaserScan) -> None:
        """A LaserScan: every beam_stride-th beam a reading of the scanner's mount (ring YAML or TF)."""
        stamp, frame = stamp_to_ns(msg.header.stamp), msg.header.frame_id
        if self.tf is not None:
            self._from_tf(frame, stamp, self.live.set_laser_mount)
        ranges = np.frombuffer(msg.ranges, dtype=np.float32) if isinstance(msg.ranges, array.array) else \
            np.asarray(msg.ranges, dtype=np.float32)
        reason = self.live.add_scan(topic, frame, stamp, msg.angle_min, msg.angle_increment, ranges, msg.range_min,
                                    msg.range_max, self._now_ns())
        if reason and frame not in self._warned:
            self._warned.add(frame)
            why = (f'frame_id "{frame}" is not a laser of the sensor ring "{self.ring.source}"'
                   if reason == 'unknown_frame' else f'its geometry is impossible (angle_increment '
                   f'{msg.angle_increment}, range_max {msg.range_max})')
            self.get_logger().warning(f'{topic}: {why}; its scans are dropped and counted')
        self._drain()

    def _on_cloud(self, topic: str, header, points: np.ndarray) -> None:
        self.live.add_cloud(topic, stamp_to_ns(header.stamp), points, self._now_ns())

    def _on_pose_bytes(self, raw: bytes) -> None:
        """Odometry or PoseWithCovarianceStamped as bytes: the fast parser, else the deserialiser."""
        kind = self._pose_kind
        fields = parse_pose(raw, kind is Odometry) if self._frame else None
        if fields is not None:
            self.live.add_pose(fields[0], (fields[1], fields[2], quaternion_to_yaw(*fields[3:])))
            return
        try:
            msg = deserialize_message(raw, kind)
        except Exception:  # noqa: BLE001 -- undecodable bytes: counted, never fatal
            self.live.counters.dropped['invalid_pose'] += 1
            return
        self._frame = self._frame or msg.header.frame_id     # the map's frame: the first pose's
        self.live.add_pose(stamp_to_ns(msg.header.stamp), pose_2d(msg.pose.pose))

    # -- parameters ---------------------------------------------------------------------------
    def _check_parameters(self, params) -> SetParametersResult:
        reason = refusal(PARAMETERS, params)        # choices, ranges, finiteness: the spec's
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        rule, lam = self.live.rule, self.get_parameter('dombi_lambda').value
        for p in params:
            if p.name == 'fusion_rule':
                rule = p.value
            elif p.name == 'dombi_lambda':
                lam = p.value
        touched = any(p.name in ('fusion_rule', 'dombi_lambda') for p in params)
        if touched and (rule, lam) != self._rule_target:
            # answer at once: the kept readings are re-fused by the fusion timer, a slice at a time
            self.live.start_rule(rule, lam)
            self._rule_target = (rule, lam)
            self._change_started = time.perf_counter()
            self.get_logger().info(f'fusion rule now {rule} (lambda {lam:g}): re-fusing {self.live.kept_readings} '
                                   'kept readings; the map switches when they are done')
        return SetParametersResult(successful=True)

    # -- outputs ------------------------------------------------------------------------------
    def _fuse(self) -> None:
        self.live.process(self._now_ns())
        if self.live.changing and self.live.refuse_step(REFUSE_SLICE_S):
            missing = self.live.switch_missing
            self.get_logger().info(
                f'fusion rule {self.live.rule}: re-fused {self.live.kept_readings} kept readings in '
                f'{time.perf_counter() - self._change_started:.1f} s'
                + (f'; {missing} older readings were no longer kept (max_kept_readings) and are not in the new map'
                   if missing else ''))

    def _publish(self) -> None:
        if self.cones_pub is not None:
            self._publish_cones()
        if self.live.version == self._published_version:
            return
        self._published_version = self.live.version
        g = self.live.geometry
        if g != self._geometry:
            self._geometry = g
            self.get_logger().info(f'map grew to {g.width}x{g.height} cells, origin ({g.origin_x:g}, {g.origin_y:g})')
        if self.live.limit_reached and 'max_cells' not in self._warned:
            self._warned.add('max_cells')
            self.get_logger().warning(f'the map reached max_cells ({self.live.max_cells}): readings reaching beyond '
                                      f'{g.width}x{g.height} cells are clipped (counted as clipped)')
        frame = self.map_frame or self._frame or 'odom'
        stamp = self.get_clock().now().to_msg()
        self.map_pub.publish(occupancy_grid(self.live.occupancy(), self.live.geometry, frame, stamp))
        ign = self.live.ignorance()
        if ign is not None:
            self.ign_pub.publish(occupancy_grid(ign, self.live.geometry, frame, stamp))

    def _publish_cones(self) -> None:
        """The newest scan's model cones (LINE_STRIP each: green echo, grey no echo) and laser
        beams (one LINE_LIST), in the map frame, replacing the previous ones."""
        latest = {laser: r for laser, r in self.live.latest.items() if self._cones_shown.get(laser) != id(r)}
        if not latest:
            return
        frame = self.map_frame or self._frame or 'odom'
        stamp = self.get_clock().now().to_msg()
        markers = MarkerArray()
        for laser, readings in latest.items():
            self._cones_shown[laser] = id(readings)
            scan = newest_scan(readings)
            ns = 'laser' if laser else 'sonar'
            markers.markers.append(Marker(header=Header(frame_id=frame, stamp=stamp), ns=ns, action=Marker.DELETEALL))
            if laser:
                segments = beam_segments(scan)
                m = Marker(header=Header(frame_id=frame, stamp=stamp), ns=ns, id=0, type=Marker.LINE_LIST,
                           action=Marker.ADD, color=ColorRGBA(r=1.0, g=0.3, b=0.1, a=0.6))
                m.pose.orientation.w = 1.0
                m.scale.x = 0.01
                m.points = [Point(x=float(x), y=float(y)) for x, y in segments.reshape(-1, 2).tolist()]
                markers.markers.append(m)
                continue
            outlines, kinds = cone_outlines(scan, self.live.model)
            for k, (outline, kind) in enumerate(zip(outlines, kinds.tolist(), strict=True)):
                echo = kind == Kind.ECHO
                m = Marker(header=Header(frame_id=frame, stamp=stamp), ns=ns, id=k, type=Marker.LINE_STRIP,
                           action=Marker.ADD, color=ColorRGBA(r=0.1 if echo else 0.6, g=0.9 if echo else 0.6,
                                                              b=0.2 if echo else 0.6, a=0.9))
                m.pose.orientation.w = 1.0
                m.scale.x = 0.02
                m.points = [Point(x=float(x), y=float(y)) for x, y in outline.tolist()]
                markers.markers.append(m)
        assert self.cones_pub is not None  # _publish calls this only with publish_cones
        self.cones_pub.publish(markers)

    def _diagnostics(self) -> None:
        status = DiagnosticStatus(name=f'{self.get_fully_qualified_name()}: fusion', hardware_id='fusion_mapper')
        c = self.live.counters
        summary = c.summary()
        if self._best_effort:
            summary['dropped_transport'] = self.gaps.total
        dropped = sum(v for k, v in summary.items() if k.startswith('dropped_'))
        status.level = DiagnosticStatus.WARN if dropped else DiagnosticStatus.OK
        status.message = f'{summary["fused"]} fused, {dropped} dropped, rule {self.live.rule}'
        values = [KeyValue(key=k, value=str(v)) for k, v in summary.items()]
        values.append(KeyValue(key='rule', value=self.live.rule))
        values.append(KeyValue(key='kept_readings', value=str(self.live.kept_readings)))
        values.append(KeyValue(key='forgotten_readings', value=str(self.live.forgotten_readings)))
        for topic in sorted(c.received):
            values.append(KeyValue(key=f'{topic}/received', value=str(c.received[topic])))
            values.append(KeyValue(key=f'{topic}/fused', value=str(c.fused[topic])))
            values.append(KeyValue(key=f'{topic}/dropped', value=str(c.dropped_by_topic[topic])))
            if topic in self._best_effort:
                values.append(KeyValue(key=f'{topic}/dropped_transport', value=str(self.gaps.missing.get(topic, 0))))
        status.values = values
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _on_reset(self, request, response):
        self.live.process(self._now_ns(), flush=True)
        self.live.reset()
        response.success = True
        response.message = 'map reset: all evidence forgotten'
        return response

    def _file_in_save_dir(self, suffix: str) -> Path:
        """save_dir/<map_name><suffix>; ValueError unless map_name is a plain file name."""
        name = str(self.map_name)
        base = self.save_dir.resolve()
        if not name or '/' in name or name in ('.', '..') or name.startswith('-') or (base / name).parent != base:
            raise ValueError(f'map_name "{name}" must be a plain file name inside save_dir')
        return base / f'{name}{suffix}'

    def _checkpoint(self) -> None:
        if self.live.version == self._checkpointed:
            return
        assert self.checkpoint_path is not None  # the checkpoint timer runs only with checkpoint_period
        try:
            save_checkpoint(self.live, self.checkpoint_path)
            self._checkpointed = self.live.version
        except OSError as exc:
            if 'checkpoint' not in self._warned:
                self._warned.add('checkpoint')
                self.get_logger().error(f'cannot write the checkpoint {self.checkpoint_path}: {exc.strerror}')

    def _on_save(self, request, response):
        try:
            target = self._file_in_save_dir('')
        except ValueError as exc:
            response.success = False
            response.message = str(exc)
            return response
        base = target.parent
        try:
            path = save_map(self.live.occupancy(), self.live.geometry, target.with_suffix('.yaml'))
        except OSError as exc:
            response.success = False
            response.message = f'cannot write into {base}: {exc.strerror}'
            return response
        response.success = True
        response.message = str(path)
        return response

    def summary(self) -> str:
        """The counters, for the log at shutdown."""
        return 'counters: ' + ', '.join(f'{k}={v}' for k, v in self.live.counters.summary().items())


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run fusion_mapper fusion_mapper_node``."""
    run_node(FusionMapperNode, 'fusion_mapper_node', args, (ValueError, OSError))
