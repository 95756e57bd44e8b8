"""``fusion_mapper_node``: fuse range readings into nav_msgs/OccupancyGrid with a selectable rule.

Subscribes ``range_topics`` (sensor_msgs/Range), ``scan_topics`` (sensor_msgs/LaserScan),
``pointcloud_topics`` / ``pointcloud2_topics`` (RosAria's sonar clouds), the pose (``odom_topic``:
nav_msgs/Odometry, or PoseWithCovarianceStamped with ``pose_source: pose``; or TF; or a fixed
pose) and /tf, /tf_static (mounts, and poses with ``pose_source: tf``), all through the intake
bag_to_map uses (:mod:`fusion_mapper.intake`). Publishes ``map`` (0..100, -1 never seen;
KeepLast(1), reliable, transient_local) at ``publish_rate``, for dempster_shafer also
``map_ignorance`` (m_I as 0..100), ``~/cones`` and counters on ``/diagnostics`` once a second.
Services ``~/reset`` and ``~/save_map`` (std_srvs/Trigger). ``fusion_rule`` and ``dombi_lambda``
can be changed at run time: an invalid value is refused with a reason; a valid change re-fuses
every reading kept so far with the new rule (nothing is lost). The parameters are one spec,
:data:`fusion_mapper.config.SPEC`, which bag_to_map's flags share.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from sonar_fusion_common.mapio import save_map
from sonar_fusion_common.params import declare_all, refusal
from sonar_fusion_common.ring import load_ring
from sonar_fusion_common.ros_messages import MAP_QOS, occupancy_grid
from sonar_fusion_common.runner import run_node

from ..checkpoint import resume_at_start, save_checkpoint
from ..config import SPEC, make_mapper, topics
from ..grids import warm_up
from ..intake import Intake
from ..laser import warm_up_rays
from ..view import View, ViewUnavailableError
from .evidence_out import EvidenceSender
from .inputs import Inputs, rclpy_decode, tf_message_class
from .markers import cone_markers

REFUSE_SLICE_S = 0.05   # a rule switch re-fuses this long per fusion tick (the node keeps answering)
LASER_BEAMS_PER_TICK = 16384   # laser beams fused per fusion tick at most (a huge scan cannot block the node)
PARAMETERS = SPEC


class FusionMapperNode(Node):
    """Thin ROS shell around :class:`fusion_mapper.intake.Intake` and :class:`fusion_mapper.live.LiveMapper`."""

    def __init__(self) -> None:
        super().__init__('fusion_mapper_node')
        p = declare_all(self, PARAMETERS)
        self.p = p
        self.pose_source = p['pose_source']
        self.save_dir = Path(p['save_dir'])
        self.map_name = p['map_name']
        self.ring = load_ring(p['sensor_ring'])
        tf_kind = tf_message_class() if p['use_tf'] or self.pose_source == 'tf' else None
        if self.pose_source == 'tf' and tf_kind is None:
            raise ValueError('pose_source "tf" needs the tf2_msgs package, which this installation does not have')
        # the node's cadence runs on the steady clock: with use_sim_time a stopped /clock (a bag that
        # ended) must not stop fusing the last readings nor reporting the counters
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.live = make_mapper(p, live=True, ring=self.ring)
        self.intake = Intake(self.live, pose_source=self.pose_source, base_frame=p['base_frame'],
                             tf_map_frame=p['tf_map_frame'], use_tf=tf_kind is not None,
                             mount_wait_ns=int(p['pose_timeout'] * 1e9), decode=rclpy_decode,
                             log=self.get_logger().warning)
        self.checkpoint_path = self._file_in_save_dir('.checkpoint.npz') \
            if p['checkpoint_period'] or p['resume'] else None
        resumed = self._resume(p['resume'])
        self._rule_target = (self.live.rule, p['dombi_lambda'])
        self._change_started = 0.0
        self.add_on_set_parameters_callback(self._check_parameters)
        # the rule's kernel loads (or, with a cold numba cache, compiles) in a thread of its own while
        # the node subscribes: readings that come meanwhile wait in the intake and are fused once it is in
        self._kernel_ready = threading.Event()
        threading.Thread(target=self._load_kernel, args=(p['fusion_rule'], bool(topics(p['scan_topics']))),
                         name='kernel-load', daemon=True).start()
        self.inputs = self._subscribe_inputs(tf_kind)
        self._adopt_timer = self.create_timer(0.1, self._adopt, clock=self._steady) if self.inputs.waiting else None
        self.map_pub = self.create_publisher(OccupancyGrid, 'map', MAP_QOS)
        # latched, as the map: a view opened later still shows the newest cones
        self.cones_pub = self.create_publisher(MarkerArray, '~/cones', MAP_QOS) if p['publish_cones'] else None
        self._cones_shown: dict[bool, int] = {}
        self.ign_pub: Publisher | None = None       # map_ignorance: advertised while the rule has one (DS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/save_map', self._on_save)
        self._published_version = -1
        self._warned: set[str] = set()
        self.view = View(port=p['foxglove_port']) if p['foxglove_port'] else None
        self.create_timer(0.02, self._fuse, clock=self._steady)
        self.create_timer(1.0 / p['publish_rate'], self._publish, clock=self._steady)
        self.create_timer(1.0, self._diagnostics, clock=self._steady)
        self._checkpointed = self.live.version
        self.evidence = EvidenceSender(self, self.live, p['evidence_topic'], p['evidence_tile_size'],
                                       p['map_frame'] or 'map', p['evidence_heartbeat'],
                                       p['evidence_compression'] == 'zlib') \
            if p['publish_evidence'] else None
        if self.evidence is not None:
            self.create_timer(1.0 / p['evidence_rate'], self.evidence.tick, clock=self._steady)
        if p['checkpoint_period']:
            self.create_timer(p['checkpoint_period'], self._checkpoint, clock=self._steady)
        view = f'; Foxglove view on {self.view.url}' if self.view is not None else ''
        self.get_logger().info(self._start_line(tf_kind is not None) + resumed + view)
        self._geometry = self.live.geometry

    def _subscribe_inputs(self, tf_kind) -> Inputs:
        p = self.p
        inputs = Inputs(self, self.intake, p['sensor_qos'], self._now_ns)
        inputs.ranges(topics(p['range_topics']))
        inputs.scans(topics(p['scan_topics']))
        inputs.clouds(topics(p['pointcloud_topics']), two=False)
        inputs.clouds(topics(p['pointcloud2_topics']), two=True)
        if self.pose_source in ('odometry', 'pose'):
            inputs.poses(p['odom_topic'], odometry=self.pose_source == 'odometry')
        if tf_kind is not None:
            inputs.tf(tf_kind)
        return inputs

    def _resume(self, load: bool) -> str:
        """Temporaries of a killed checkpoint write go; with ``load`` the checkpoint is restored (a
        bad one is moved aside, the map starts empty)."""
        if self.checkpoint_path is None:
            return ''
        n = resume_at_start(self.live, self.checkpoint_path, self.get_logger(), load=load)
        return f'; resumed {n} fused readings from {self.checkpoint_path}' if n is not None else ''

    def _load_kernel(self, rule: str, laser: bool) -> None:
        seconds = warm_up(rule) + (warm_up_rays(rule) if laser else 0.0)
        self._kernel_ready.set()
        self.get_logger().info(f'ready (kernel loaded in {seconds:.1f} s): fusing')

    def _start_line(self, tf: bool) -> str:
        p = self.p
        g = self.live.geometry
        clouds = len(topics(p['pointcloud_topics'])) + len(topics(p['pointcloud2_topics']))
        poses = {'tf': f'TF ({p["tf_map_frame"]} -> {p["base_frame"]})', 'fixed': f'the fixed pose {p["fixed_pose"]}'}
        pose_text = poses.get(self.pose_source, f'{self.pose_source} on {p["odom_topic"]}')
        if self.live.map_from_odom is not None:
            pose_text += ' in an odom frame at ({:g}, {:g}, {:g}) of the map'.format(*self.live.map_from_odom)
        footprint = self.live.footprint
        return (f'rule {self.live.rule}, {len(topics(p["range_topics"]))} range topics, '
                f'{len(topics(p["scan_topics"]))} scan topics, {clouds} cloud topics, ring "{p["sensor_ring"]}" '
                f'({len(self.ring.mounts)} sensors, {len(self.ring.lasers)} lasers), mounts from '
                f'{"TF, the ring YAML as fallback" if tf else "the ring YAML (TF not in use)"}, poses from '
                f'{pose_text}, footprint clearing '
                f'{f"r = {footprint.radius:g} m" if footprint else "off"}, grid {g.width}x{g.height} at '
                f'{g.resolution} m ({p["map_extent"]} extent), input QoS {p["sensor_qos"]}; subscribed (readings wait '
                f'until the kernel is loaded)')

    def _adopt(self) -> None:
        if self.inputs.adopt() and self._adopt_timer is not None:
            self._adopt_timer.cancel()

    def _now_ns(self) -> int:
        """Arrival time on the steady clock: how long a reading has waited, whatever the ROS time."""
        return self._steady.now().nanoseconds

    # -- parameters ---------------------------------------------------------------------------
    def _check_parameters(self, params) -> SetParametersResult:
        reason = refusal(PARAMETERS, params)        # choices, ranges, finiteness: the spec's
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        rule, lam = self._rule_target
        for p in params:
            if p.name == 'fusion_rule':
                rule = p.value
            elif p.name == 'dombi_lambda':
                lam = float(p.value)                 # an integer is taken for the double
        # lambda only matters to fuzzy_dombi: changing it under another rule re-fuses nothing
        changed = rule != self._rule_target[0] or (rule == 'fuzzy_dombi' and lam != self._rule_target[1])
        self._rule_target = (rule, lam)
        if changed:
            # answer at once: the kept readings are re-fused by the fusion timer, a slice at a time
            self.live.start_rule(rule, lam)
            self._change_started = time.perf_counter()
            self.get_logger().info(f'fusion rule now {rule} (lambda {lam:g}): re-fusing {self.live.kept_readings} '
                                   'kept readings; the map switches when they are done')
        return SetParametersResult(successful=True)

    # -- outputs ------------------------------------------------------------------------------
    def _fuse(self) -> None:
        if not self._kernel_ready.is_set():
            return
        now = self._now_ns()
        if self.intake.held:
            self.intake.release(now)
        self.live.process(now, laser_budget=LASER_BEAMS_PER_TICK)
        for note in self.live.take_notes():
            self.get_logger().warning(note)
        if self.live.changing and self.live.refuse_step(REFUSE_SLICE_S):
            missing = self.live.switch_missing
            self.get_logger().info(
                f'fusion rule {self.live.rule}: re-fused {self.live.kept_readings} kept readings in '
                f'{time.perf_counter() - self._change_started:.1f} s'
                + (f'; {missing} older readings were no longer kept (max_kept_readings) and are not in the new map'
                   if missing else ''))

    def _publish(self) -> None:
        if self.view is not None:
            self.view.mapper(self.live, self.get_clock().now().nanoseconds,
                             self.p['map_frame'] or self.intake.pose_frame or 'odom')
        if self.cones_pub is not None:
            self._publish_cones()
        if self.live.version == self._published_version:
            return
        self._published_version = self.live.version
        g = self.live.geometry
        if g != self._geometry:
            self._geometry = g
            self.get_logger().info(f'map grew to {g.width}x{g.height} cells, origin ({g.origin_x:g}, {g.origin_y:g})')
        if self.live.limit_reached and 'max_extent_cells' not in self._warned:
            self._warned.add('max_extent_cells')
            self.get_logger().warning(f'the map reached max_extent_cells ({self.live.max_extent_cells}): readings '
                                      f'reaching beyond {g.width}x{g.height} cells are clipped (counted as clipped)')
        if self.live.budget_reached and 'max_cells' not in self._warned:
            self._warned.add('max_cells')
            self.get_logger().warning(f'the map holds max_cells ({self.live.max_cells}) cells of tiles: readings '
                                      'that would need more are refused (counted as over_max_cells)')
        frame = self.p['map_frame'] or self.intake.pose_frame or 'odom'
        stamp = self.get_clock().now().to_msg()
        self.map_pub.publish(occupancy_grid(self.live.occupancy(), self.live.geometry, frame, stamp))
        ign = self.live.ignorance()
        if ign is not None:
            if self.ign_pub is None:
                self.ign_pub = self.create_publisher(OccupancyGrid, 'map_ignorance', MAP_QOS)
            self.ign_pub.publish(occupancy_grid(ign, self.live.geometry, frame, stamp))
        elif self.ign_pub is not None:              # the rule changed away from dempster_shafer
            self.destroy_publisher(self.ign_pub)
            self.ign_pub = None

    def _publish_cones(self) -> None:
        """The newest scan's model cones and laser beams, in the map frame, replacing the previous ones."""
        latest = {laser: r for laser, r in self.live.latest.items() if self._cones_shown.get(laser) != id(r)}
        if not latest:
            return
        self._cones_shown.update({laser: id(r) for laser, r in latest.items()})
        frame = self.p['map_frame'] or self.intake.pose_frame or 'odom'
        assert self.cones_pub is not None  # _publish calls this only with publish_cones
        self.cones_pub.publish(cone_markers(latest, self.live.model, frame, self.get_clock().now().to_msg()))

    def _diagnostics(self) -> None:
        status = DiagnosticStatus(name=f'{self.get_fully_qualified_name()}: fusion', hardware_id='fusion_mapper')
        c = self.live.counters
        summary = self._totals()
        dropped = sum(v for k, v in summary.items() if k.startswith('dropped_'))
        status.level = DiagnosticStatus.WARN if dropped else DiagnosticStatus.OK
        status.message = f'{summary["fused"]} fused, {dropped} dropped, rule {self.live.rule}'
        values = [KeyValue(key=k, value=str(v)) for k, v in summary.items()]
        values.append(KeyValue(key='rule', value=self.live.rule))
        values.append(KeyValue(key='kept_readings', value=str(self.live.kept_readings)))
        values.append(KeyValue(key='forgotten_readings', value=str(self.live.forgotten_readings)))
        g = self.live.geometry
        values.append(KeyValue(key='map_cells', value=str(g.width * g.height)))
        values.append(KeyValue(key='allocated_cells', value=str(self.live.grid.allocated_cells())))
        for topic in sorted(c.received):
            values.append(KeyValue(key=f'{topic}/received', value=str(c.received[topic])))
            values.append(KeyValue(key=f'{topic}/fused', value=str(c.fused[topic])))
            values.append(KeyValue(key=f'{topic}/dropped', value=str(c.dropped_by_topic[topic])))
            if topic in self.inputs.best_effort:
                values.append(KeyValue(key=f'{topic}/dropped_transport',
                                       value=str(self.inputs.gaps.missing.get(topic, 0))))
        if self.evidence is not None:
            values += [KeyValue(key=k, value=v) for k, v in self.evidence.counters().items()]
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

    def _totals(self) -> dict[str, int]:
        """The mapper's counters, the transport's estimated losses (best effort input) and the
        readings waiting for a TF mount."""
        totals = self.live.counters.summary()
        if self.inputs.best_effort:
            totals['dropped_transport'] = self.inputs.gaps.total
        totals['waiting_for_tf'] = self.intake.held
        return totals

    def destroy_node(self) -> None:
        view = getattr(self, 'view', None)      # None too when the constructor failed before it
        if view is not None:
            view.close()
        super().destroy_node()

    def summary(self) -> str:
        """The counters, for the log at shutdown (the same as /diagnostics')."""
        return 'counters: ' + ', '.join(f'{k}={v}' for k, v in self._totals().items())


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run fusion_mapper fusion_mapper_node``."""
    run_node(FusionMapperNode, 'fusion_mapper_node', args, (ValueError, OSError, ViewUnavailableError))
