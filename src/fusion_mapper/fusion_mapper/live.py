"""The mapper's fusion state without ROS: poses, the grid and its evidence, the counters.

``fusion_mapper_node`` and bag_to_map feed it (through :mod:`.intake`); tests and tools drive it
directly. Its rooms: :mod:`.reading_queue` (readings and scans waiting for their pose, scan
assembly, time jumps), :mod:`.sensors` (the ring), :mod:`.growth` (the growing grid),
:mod:`.rule_switch` (kept readings re-fused on a rule change), :mod:`.counters`. Offline
(``scan_hold_ns=None``) the newest stamp's readings wait for the next batch or the end.
"""
from __future__ import annotations

import math

import numpy as np

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS, DEFAULT_MAX_EXTENT_CELLS, cells, snap_to_lattice
from sonar_fusion_common.geometry import GridGeometry, compose_pairs
from sonar_fusion_common.mapio import UNKNOWN, probability_to_occupancy
from sonar_fusion_common.readings import Kind, Readings
from sonar_fusion_common.ring import Mount, SensorRing

from .counters import Counters, add_by_topic
from .footprint import FootprintTrail, capsule_cells
from .grids import FusionGrid, make_grid
from .growth import Growth, misses
from .laser import cut, fuse_beams, laser_model, scan_readings
from .pose_buffer import OK, TOO_OLD, WAIT, FixedPose, PoseBuffer
from .reading_queue import ReadingQueue
from .rule_switch import KeptReadings
from .sensor_model import SonarModel
from .sensors import Sensors

POSE_HORIZON_NS = 60_000_000_000   # poses kept behind the newest: readings of a backlog this long still get theirs
JUMP_BACK_NS = 10_000_000_000      # stamps stepping back more than this: time jumped back (a loop, a restart)


class LiveMapper:
    """Readings in, map out.

    ``extent``: ``auto`` grows the grid in whole chunks whenever a reading's cone reaches beyond
    it (evidence kept exactly, origin on the resolution's lattice), its box up to
    ``max_extent_cells``; ``fixed`` keeps ``geometry``. Beams reaching off the map are clipped and
    counted. ``max_cells``: the most cells the map holds (the tiles its readings reach, rounded up
    to whole tiles); a reading that would need more is refused and counted (``over_max_cells``).
    ``pose_timeout_ns``: how long (by ``now_ns``) a reading waits for a pose at or after its
    stamp; None waits until the end of the stream (``process(flush=True)``), as offline replay
    does. ``fixed_pose``: a stationary rig's (x, y, yaw); pose messages are then ignored.
    """

    def __init__(self, geometry: GridGeometry, ring: SensorRing, *, rule: str = 'bayes',
                 model: SonarModel | None = None, dombi_lambda: float = 4.0, neighbour_safe: bool = True,
                 pose_timeout_ns: int | None = 500_000_000, scan_hold_ns: int | None = 500_000_000,
                 pose_horizon_ns: int = POSE_HORIZON_NS, keep_evidence: bool = True, extent: str = 'auto',
                 max_cells: int = DEFAULT_MAX_CELLS, max_extent_cells: int = DEFAULT_MAX_EXTENT_CELLS,
                 fixed_pose: tuple[float, float, float] | None = None,
                 max_kept_readings: int | None = None, laser: SonarModel | None = None,
                 beam_stride: int = 1, laser_beam_width: float | None = None,
                 footprint_radius: float | None = None):
        self.growth = Growth(extent, max_cells, max_extent_cells)
        if extent == 'auto':
            geometry = snap_to_lattice(geometry)
        if cells(geometry) > max_extent_cells:
            raise ValueError(f'a {geometry.width} x {geometry.height} grid has more than max_extent_cells = '
                             f'{max_extent_cells} cells')
        self.sensors = Sensors(ring)
        self.model = model if model is not None else SonarModel()
        self.laser_model = laser if laser is not None else laser_model()
        if beam_stride < 1:
            raise ValueError(f'beam_stride must be >= 1, got {beam_stride}')
        if laser_beam_width is not None and not (math.isfinite(laser_beam_width) and 0 < laser_beam_width <= math.pi):
            raise ValueError(f'laser_beam_width must be in (0, pi] rad, got {laser_beam_width}')
        self.beam_stride = int(beam_stride)
        self.laser_beam_width = laser_beam_width
        self.neighbour_safe = neighbour_safe
        self.pose_timeout_ns = pose_timeout_ns
        self.scan_hold_ns = scan_hold_ns
        self.pose_horizon_ns = int(pose_horizon_ns)     # poses kept this far behind the newest
        self.jump_back_ns = min(JUMP_BACK_NS, self.pose_horizon_ns)   # stamps going back more: time jumped back
        # footprint clearing (None: off): capsules swept by the poses, fused by process()
        self.footprint = None if footprint_radius is None else FootprintTrail(footprint_radius, geometry.resolution / 2)
        self._sweeps: list[np.ndarray] = []
        self.notes: list[str] = []              # lines for the owner's log (time jumps), taken by take_notes()
        self.keep_evidence = keep_evidence
        self.poses: PoseBuffer | FixedPose = PoseBuffer(pose_horizon_ns) if fixed_pose is None else FixedPose(
            fixed_pose)
        self.counters = Counters()
        self.queue = ReadingQueue(self.sensors, self.counters, beam_stride=self.beam_stride,
                                  laser_beam_width=laser_beam_width, jump_back_ns=self.jump_back_ns,
                                  on_jump=self._time_jump, hold=self._hold_for, rehold=self._hold)
        self.kept = KeptReadings(max_kept_readings)      # fused batches kept to re-fuse on a rule change
        self.latest: dict[bool, Readings] = {}           # the last fused batch, sonar (False) and laser (True)
        self.grid: FusionGrid = make_grid(rule, geometry, self.model, dombi_lambda=dombi_lambda,
                                          neighbour_safe=neighbour_safe)
        self.version = 0
        # the pose of the robot's odom frame in the map (x, y, yaw): poses come in its odom frame (a
        # robot of a fleet, started somewhere); None: they are map poses already
        self.map_from_odom: tuple[float, float, float] | None = None

    @property
    def extent(self) -> str:
        """``auto`` (the map grows) or ``fixed``."""
        return self.growth.extent

    @property
    def max_cells(self) -> int:
        """The most cells the map holds (its tiles reached)."""
        return self.growth.max_cells

    @property
    def max_extent_cells(self) -> int:
        """The largest box an ``auto`` extent grows to."""
        return self.growth.max_extent_cells

    @property
    def limit_reached(self) -> bool:
        """True once max_extent_cells stopped the map's growth."""
        return self.growth.limit_reached

    @property
    def budget_reached(self) -> bool:
        """True once max_cells refused a reading (or a footprint's sweep)."""
        return self.growth.budget_reached

    @property
    def geometry(self) -> GridGeometry:
        """The grid's current geometry (it changes as an ``auto`` map grows)."""
        return self.grid.geometry

    @property
    def ring(self) -> SensorRing:
        """The sensors as the mapper knows them now (the ring YAML, and mounts learnt since)."""
        return self.sensors.ring

    def set_mount(self, frame_id: str, mount: Mount) -> None:
        """Add or move a sensor (e.g. from TF); readings still queued are composed with the new mount."""
        self.sensors.set_mount(frame_id, mount)
        self.unknown_frames.discard(frame_id)

    def set_laser_mount(self, frame_id: str, mount: Mount) -> None:
        """Add or move a laser scanner (e.g. from TF)."""
        self.sensors.set_laser_mount(frame_id, mount)
        self.unknown_frames.discard(frame_id)

    @property
    def rule(self) -> str:
        """The fusion rule in use."""
        return self.grid.rule

    def add_pose(self, stamp_ns: int, pose: tuple[float, float, float]) -> bool:
        """Store a robot pose; a non-finite (e.g. a zero quaternion's) or out-of-order pose is
        counted and ignored. Poses that jumped far ahead of the stream and are contradicted by the
        next pose are taken out again (``dropped_future_pose``, see :meth:`PoseBuffer.add`)."""
        if isinstance(self.poses, FixedPose):
            return False                    # a stationary rig: pose messages are not used
        if self.map_from_odom is not None:
            x, y, yaw = self._in_map(np.array([pose], dtype=np.float64))[0].tolist()
            pose = (x, y, yaw)
        return self._store_pose(stamp_ns, pose)

    def _in_map(self, poses: np.ndarray) -> np.ndarray:
        """Odom-frame poses (n, 3) in the map (:attr:`map_from_odom` composed with them)."""
        if self.map_from_odom is None:
            return poses
        frame = np.broadcast_to(np.asarray(self.map_from_odom, dtype=np.float64), poses.shape)
        return compose_pairs(frame, poses)

    def _store_pose(self, stamp_ns: int, pose: tuple[float, float, float]) -> bool:
        """:meth:`add_pose` of a pose in the map frame."""
        if not all(math.isfinite(v) for v in pose):
            self.counters.dropped['invalid_pose'] += 1
            return False
        if self.queue.straggler(np.array([stamp_ns])).any():
            self.counters.dropped['out_of_order_pose'] += 1     # of the timeline a jump back left
            return False
        newest = self.poses.newest_ns
        if newest is not None and stamp_ns < newest - self.jump_back_ns and not self.poses.inside_jump(stamp_ns):
            self._time_jump(int(stamp_ns), newest, 'the poses')
        ok, withdrawn = self.poses.add(stamp_ns, pose)
        if withdrawn:
            self.counters.dropped['future_pose'] += withdrawn
            self.counters.poses -= withdrawn
        if ok:
            self.counters.poses += 1
            self._sweep(np.array([pose[0]]), np.array([pose[1]]))
            return True
        self.counters.dropped['out_of_order_pose'] += 1
        return False

    def _sweep(self, x: np.ndarray, y: np.ndarray) -> None:
        """Footprint clearing: the capsules these poses (in order) sweep, fused by process()."""
        if self.footprint is not None:
            segments = self.footprint.segments(x, y)
            if len(segments):
                self._sweeps.append(segments)

    def _time_jump(self, stamp: int, newest: int, stream: str) -> None:
        """Time went back beyond the pose horizon (a looped bag, a restarted driver, a reset
        simulator) on one stream: it is the first message of the new timeline (any other stream's
        first new message would have been found first), so every pose and waiting reading is of
        the old one. Waiting readings are fused where their pose came, else given up
        (dropped_no_pose); the poses are forgotten; the map is kept, and fusing goes on."""
        # what still comes of the old timeline shortly after (the mapper takes its streams in turn, so
        # some of their last messages come after another stream's first new ones) is given up
        before = self.counters.dropped['no_pose']
        self._process_ranges(0, flush=True)
        self._process_scans(0, flush=True)
        dropped = self.counters.dropped['no_pose'] - before
        cleared = self.poses.drop_after(np.iinfo(np.int64).min)
        self.queue.forget_timeline(stamp)
        if self.footprint is not None:
            self.footprint.reset()
        self._hold()
        if cleared or (dropped and isinstance(self.poses, FixedPose)):
            self.counters.time_jumps_back += 1
            self.notes.append(f'time went back {(newest - stamp) / 1e9:.1f} s on {stream} (a looped bag or a '
                              f'restarted driver?): {cleared} poses of the old timeline forgotten, {dropped} '
                              'readings still waiting for one given up (dropped_no_pose); the map is kept')

    def add_range(self, topic: str, frame_id: str, stamp_ns: int, value: float, fov: float, min_range: float,
                  max_range: float, now_ns: int) -> str | None:
        """Queue one reading; returns a drop reason if it is rejected at once (else None)."""
        return self.queue.add_range(topic, frame_id, stamp_ns, value, fov, min_range, max_range, now_ns)

    def add_ranges(self, topics: list[str], topic: np.ndarray, frames: list[str], frame: np.ndarray,
                   stamp: np.ndarray, value: np.ndarray, fov: np.ndarray, min_range: np.ndarray,
                   max_range: np.ndarray, arrival: np.ndarray) -> None:
        """Queue many readings at once (see :meth:`ReadingQueue.add_ranges`)."""
        self.queue.add_ranges(topics, topic, frames, frame, stamp, value, fov, min_range, max_range, arrival)

    def add_scan(self, topic: str, frame_id: str, stamp_ns: int, angle_min: float, angle_increment: float,
                 ranges: np.ndarray, range_min: float, range_max: float, now_ns: int,
                 angle_max: float | None = None) -> str | None:
        """Queue a laser scan (see :meth:`ReadingQueue.add_scan`); a drop reason if it is rejected."""
        return self.queue.add_scan(topic, frame_id, stamp_ns, angle_min, angle_increment, ranges, range_min,
                                   range_max, now_ns, angle_max)

    def add_cloud(self, topic: str, stamp_ns: int, points: np.ndarray, now_ns: int) -> int:
        """Queue a RosAria-style sonar cloud (see :meth:`ReadingQueue.add_cloud`)."""
        return self.queue.add_cloud(topic, stamp_ns, points, now_ns)

    def reject(self, topic: str, reason: str) -> None:
        """Count a message of ``topic`` that could not be used at all (e.g. undecodable bytes)."""
        self.queue.reject(topic, reason)

    def limit_pending(self, most: int) -> int:
        """Give up the oldest readings still waiting for a pose beyond ``most`` (no_pose)."""
        return self.queue.limit_pending(most)

    @property
    def unknown_frames(self) -> set[str]:
        """The first frame ids no mount was found for."""
        return self.queue.unknown_frames

    @property
    def surplus_beams(self) -> int:
        """Scan ranges beyond what angle_max implies (dropped as invalid)."""
        return self.queue.surplus_beams

    def take_notes(self) -> list[str]:
        """The lines noted for the owner's log since the last call."""
        notes, self.notes = self.notes, []
        return notes

    def add_poses(self, stamps: np.ndarray, poses: np.ndarray) -> None:
        """Store many poses (n, 3) in order, each exactly as :meth:`add_pose` would."""
        if isinstance(self.poses, FixedPose):
            return
        poses = self._in_map(poses)
        if isinstance(self.poses, PoseBuffer) and self.poses.extend(stamps, poses):
            self.counters.poses += len(stamps)
            self._sweep(poses[:, 0], poses[:, 1])
            return
        for stamp, pose in zip(stamps.tolist(), poses.tolist(), strict=True):
            self._store_pose(stamp, tuple(pose))

    def process(self, now_ns: int, flush: bool = False, laser_budget: int | None = None) -> int:
        """Fuse every pending reading (and laser scan) whose pose is known; drop those that waited
        too long.

        ``flush`` fuses held-back scans at once and gives up on readings still without a pose
        (end of a stream). ``laser_budget``: fuse at most about this many laser beams now (the
        oldest scans first), the rest at the next call (a node stays responsive under huge scans).
        Returns the number of readings (laser beams included) fused.
        """
        self.queue.note_clock(now_ns)
        done = self._process_ranges(now_ns, flush) + self._process_scans(now_ns, flush, laser_budget)
        self._process_sweeps()
        self._hold()
        return done

    def _process_sweeps(self, chunk: int = 4096) -> None:
        """Footprint clearing: one visit for every cell of every capsule the poses swept."""
        if not self._sweeps:
            return
        assert self.footprint is not None  # sweeps come only with a footprint
        segments = np.concatenate(self._sweeps)
        self._sweeps = []
        xmin, xmax, ymin, ymax = self.footprint.boxes(segments)
        self.growth.make_room(self.grid, xmin, xmax, ymin, ymax, self.counters)
        on = np.flatnonzero(~misses(self.geometry, xmin, xmax, ymin, ymax))
        swept = segments[on]
        on = on[self.growth.admit_capsules(self.grid, swept[:, 0], swept[:, 1], swept[:, 2], swept[:, 3],
                                           self.footprint.radius)]
        for k in range(0, len(on), chunk):
            self.grid.visit(capsule_cells(self.geometry, segments[on[k:k + chunk]], self.footprint.radius))
        self.version += 1

    def _process_ranges(self, now_ns: int, flush: bool) -> int:
        if not len(self.queue.pending):
            return 0
        q = self.queue.pending.arrays()
        codes, poses = self.poses.lookup_many(q['stamp'])
        ok = codes == OK
        waited = now_ns - q['arrival']
        held = np.zeros_like(ok)
        hold_ns = self.scan_hold_ns
        if not flush:
            if hold_ns is None:
                held = ok & (q['stamp'] == q['stamp'].max())      # offline: its scan may go on in the next batch
            elif hold_ns > 0:
                held = ok & (q['stamp'] > self.queue.complete_through(now_ns, hold_ns)) & (waited < hold_ns)
        ready = ok & ~held
        wait = codes == WAIT
        expired = wait & (flush or (self.pose_timeout_ns is not None and waited >= self.pose_timeout_ns))
        self.queue.drop_many(q['topic'][codes == TOO_OLD], 'stale_pose')
        self.queue.drop_many(q['topic'][expired], 'no_pose')
        self.queue.pending.retain(q, held | (wait & ~expired))
        if not ready.any():
            return 0
        idx = np.flatnonzero(ready)
        idx = idx[np.lexsort((q['sensor'][idx], q['stamp'][idx]))]
        self._fuse_batch(self._to_readings(q, poses, idx), q['topic'][idx], laser=False)
        return len(idx)

    def _process_scans(self, now_ns: int, flush: bool, budget: int | None = None) -> int:
        """Fuse the laser scans whose pose is known in one call of the kernel: all of them, or the
        oldest up to ``budget`` beams (at least one scan; the others wait for the next call)."""
        if not self.queue.scans:
            return 0
        stamps = np.array([sc.stamp for sc in self.queue.scans], dtype=np.int64)
        codes, poses = self.poses.lookup_many(stamps)
        waited = now_ns - np.array([sc.arrival for sc in self.queue.scans], dtype=np.int64)
        expired = (codes == WAIT) & (flush or (self.pose_timeout_ns is not None and waited >= self.pose_timeout_ns))
        ready, keep = [], []
        for sc, code, gone in zip(self.queue.scans, codes.tolist(), expired.tolist(), strict=True):
            if code == TOO_OLD or gone:
                self.queue.drop(self.queue.topics[sc.topic], 'stale_pose' if code == TOO_OLD else 'no_pose', sc.beams)
            elif code == OK:
                ready.append(sc)
            else:
                keep.append(sc)
        ok = np.flatnonzero(codes == OK)
        self.queue.scans = keep
        if not ready:
            return 0
        order = np.argsort(stamps[ok], kind='stable')
        ready = [ready[i] for i in order]
        if budget is not None and not flush:
            beams = np.cumsum([sc.beams for sc in ready])
            take = max(1, int(np.searchsorted(beams, budget, side='right')))
            self.queue.scans = ready[take:] + self.queue.scans          # ready, fused by a later call
            ready, order = ready[:take], order[:take]
        sensor = compose_pairs(poses[ok][order], self.sensors.laser_mounts[[sc.laser for sc in ready]])
        batches = [scan_readings(sensor[i], sc.angle_min, sc.angle_increment, sc.ranges[None, :], sc.range_min,
                                 sc.range_max, beam_width=sc.width, stride=sc.stride) for i, sc in enumerate(ready)]
        readings = Readings.concatenate(batches)
        topics = np.concatenate([np.full(sc.beams, sc.topic, dtype=np.int64) for sc in ready])
        self._fuse_batch(cut(readings, self.laser_model), topics, laser=True)
        return len(readings)

    def _fuse_batch(self, readings: Readings, topic_ids: np.ndarray, laser: bool) -> None:
        """Grow the map for, fuse and count one batch of readings (sonar or laser)."""
        self.latest[laser] = readings            # for views of the latest cones and beams
        kinds = readings.kinds()
        changes, refused = self.growth.fit(self.grid, readings, kinds, self.laser_model if laser else self.model,
                                           self.counters)
        if refused.any():                # over max_cells: not fused
            keep = np.flatnonzero(~refused)
            readings, kinds, topic_ids, changes = readings.subset(keep), kinds[keep], topic_ids[keep], changes[keep]
        stats = self._fuse_into(self.grid, readings, laser)
        c = self.counters
        c.no_echo += int((changes & (kinds == Kind.NO_ECHO)).sum())
        c.too_close += stats.too_close
        c.no_echo_ignored += stats.no_echo_skipped
        c.off_map += int(((kinds == Kind.ECHO) | (kinds == Kind.NO_ECHO)).sum()) - stats.no_echo_skipped - \
            int(changes.sum())
        self.queue.drop_many(topic_ids[kinds == Kind.INVALID], 'invalid')
        add_by_topic(c.fused, self.queue.topics, topic_ids[changes])
        if self.keep_evidence:
            self.kept.keep(readings, laser)
        self.version += 1

    def _fuse_into(self, grid: FusionGrid, readings: Readings, laser: bool):
        """Fuse a batch into ``grid`` with its sensor's model."""
        return fuse_beams(grid, readings, self.laser_model) if laser else grid.fuse(readings)

    def _hold(self) -> None:
        """The pose buffer keeps every pose that a waiting reading or scan may still need."""
        self.poses.hold_ns = self.queue.oldest_stamp()

    def _hold_for(self, stamp: int) -> None:
        """The pose buffer keeps the poses a reading (or scan) queued at ``stamp`` needs."""
        hold = self.poses.hold_ns
        if hold is None or stamp < hold:
            self.poses.hold_ns = stamp

    def _to_readings(self, q: dict[str, np.ndarray], poses: np.ndarray, idx: np.ndarray) -> Readings:
        """The readings at ``idx`` (sorted by stamp, then sensor) in the map frame."""
        world = compose_pairs(poses[idx], self.sensors.mounts[q['sensor'][idx]])   # the simulator's own composition
        # readings with one stamp are one scan; idx is sorted by stamp, so ids never decrease
        _, scans = np.unique(q['stamp'][idx], return_inverse=True)
        return Readings.build(world[:, 0], world[:, 1], world[:, 2], q['value'][idx], q['fov'][idx],
                              q['min_range'][idx], q['max_range'][idx], scans)

    def start_rule(self, rule: str, dombi_lambda: float) -> None:
        """Begin a switch of rule (or lambda): the kept evidence is re-fused into a new grid by
        :meth:`refuse_step`, a little at a time, while the current grid goes on serving and
        fusing; ValueError if the rule or lambda is invalid. A second call restarts the switch."""
        self.kept.start(make_grid(rule, self.geometry, self.model, dombi_lambda=dombi_lambda,
                                  neighbour_safe=self.neighbour_safe))

    @property
    def changing(self) -> bool:
        """True while a rule switch is being re-fused."""
        return self.kept.change is not None

    def refuse_step(self, seconds: float = math.inf) -> bool:
        """Re-fuse kept batches into the pending rule's grid for about ``seconds`` (at least one
        batch); when every kept batch is in it, it becomes the grid (version bumped): True then."""
        grid = self.kept.step(seconds, self.geometry, self._fuse_into)
        if grid is None:
            return False
        grid.load(visits=self.grid.visits)       # footprint visits are the same for every rule
        self.grid = grid
        self.version += 1
        return True

    def reset(self) -> None:
        """Forget every reading fused so far (poses and counters stay); a pending rule switch
        starts from nothing too."""
        self.grid.reset()
        self.kept.reset()
        self.version += 1

    @property
    def kept_readings(self) -> int:
        """Fused readings kept to re-fuse on a rule change."""
        return self.kept.readings

    @property
    def forgotten_readings(self) -> int:
        """Fused readings no longer kept (max_kept_readings, or restored from a checkpoint)."""
        return self.kept.forgotten

    @property
    def switch_missing(self) -> int:
        """Fused readings the last rule switch's grid lacks (they were no longer kept)."""
        return self.kept.switch_missing

    def occupancy(self) -> np.ndarray:
        """The map as OccupancyGrid values: 0..100, -1 for cells no reading has touched."""
        return probability_to_occupancy(self.grid.map(), ~self.grid.seen())

    def ignorance(self) -> np.ndarray | None:
        """Dempster-Shafer's m_I as 0..100 (-1 unseen), None for the other rules."""
        if not hasattr(self.grid, 'ignorance'):
            return None
        values = probability_to_occupancy(self.grid.ignorance())
        values[~self.grid.seen()] = UNKNOWN
        return values

    def kept_sonar(self) -> list[Readings]:
        """The sonar batches fused so far (kept for re-fusion), oldest first."""
        return [b for b, laser in self.kept.batches if not laser]
