"""The mapper's configuration, declared once: fusion_mapper_node's parameters, bag_to_map's flags
and the offline options of :func:`fusion_mapper.bag_to_map.replay` all come from :data:`SPEC`.

Every parameter that means something offline (:data:`OFFLINE`) is a bag_to_map flag of the same
name (``k_e`` -> ``--k-e``) with the same choices and range; the rest (QoS, publishing, services,
checkpoints, waiting on the live clock) are the node's alone. No ROS is imported here.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS, DEFAULT_MAX_EXTENT_CELLS
from sonar_fusion_common.geometry import MIN_RESOLUTION, GridGeometry, grid_problem
from sonar_fusion_common.params import Param, ParameterValueError
from sonar_fusion_common.ring import SensorRing, load_ring

from .grids import MAX_GRID_LAMBDA
from .growth import EXTENTS
from .laser import LASER_DELTA_R, LASER_K_E, LASER_K_O, LASER_MAX_RANGE, laser_model
from .live import LiveMapper
from .rules import RULES
from .sensor_model import PROFILES, SonarModel

DEFAULT_TOPICS = [f'sonar/range_{i}' for i in range(8)]
POSE_SOURCES = ('odometry', 'pose', 'tf', 'fixed')
QOS_MODES = ('auto', 'best_effort', 'reliable')
_MODEL = SonarModel()

SPEC = (
    Param('range_topics', DEFAULT_TOPICS, 'sensor_msgs/Range topics to fuse', topic=True),
    Param('scan_topics', [''], "sensor_msgs/LaserScan topics to fuse (mounts: the ring YAML's lasers, or TF)",
          topic=True),
    Param('pointcloud_topics', [''], 'sensor_msgs/PointCloud sonar topics (RosAria /RosAria/sonar)', topic=True),
    Param('pointcloud2_topics', [''], 'sensor_msgs/PointCloud2 sonar topics (RosAria /RosAria/sonar_pointcloud2)',
          topic=True),
    Param('odom_topic', 'odom', 'robot pose topic (pose_source odometry or pose)', topic=True),
    Param('pose_source', 'odometry',
          'odometry (nav_msgs/Odometry) | pose (PoseWithCovarianceStamped) | tf | fixed (a stationary rig at '
          'fixed_pose)', choices=POSE_SOURCES),
    Param('fixed_pose', [0.0, 0.0, 0.0], 'pose_source fixed: [x, y, yaw] of the base frame in the map frame (m, rad)',
          size=3),
    Param('map_from_odom', [0.0, 0.0, 0.0],
          "a robot of a fleet: [x, y, yaw] of its odom frame in the map (m, rad), which its poses are composed with "
          '(odometry, pose or tf); [0, 0, 0]: poses are map poses (bag_to_map: --map-from-odom, one per --bag)',
          size=3),
    Param('use_tf', True, 'read /tf and /tf_static: sensor mounts from TF first, the ring YAML as fallback'),
    Param('base_frame', 'base_link', 'robot frame of the mounts (TF)'),
    Param('tf_map_frame', 'odom', 'frame of robot poses from TF (pose_source tf)'),
    Param('fusion_rule', 'bayes', 'fuzzy_max | fuzzy_dombi | bayes | dempster_shafer', choices=RULES, read_only=False),
    Param('dombi_lambda', 4.0, "Dombi's lambda (eq. 6)", lo=1e-6, hi=MAX_GRID_LAMBDA, read_only=False),
    Param('publish_cones', True,
          'publish the latest sonar cones and laser beams (visualization_msgs/MarkerArray on ~/cones, at '
          'publish_rate)'),
    Param('publish_rate', 2.0, 'map publications per second', lo=0.01, hi=100.0),
    Param('foxglove_port', 0,
          'serve the live view (the map, the newest cones, the robot, the counters) to Foxglove on '
          'ws://127.0.0.1:<port>, without foxglove_bridge (needs foxglove-sdk); 0 = off', lo=0, hi=65535),
    Param('width', 200, 'grid width (cells)', lo=1, hi=100000),
    Param('height', 150, 'grid height (cells)', lo=1, hi=100000),
    Param('resolution', 0.1, 'cell size (m)', lo=MIN_RESOLUTION, hi=100.0),
    Param('origin_x', 0.0, 'x of the grid corner in the map frame (m)'),
    Param('origin_y', 0.0, 'y of the grid corner in the map frame (m)'),
    Param('map_extent', 'auto',
          'auto: the map grows in chunks wherever readings reach (the grid parameters give its start); fixed: '
          'it keeps the grid parameters, readings reaching off it are clipped and counted', choices=EXTENTS),
    Param('max_cells', DEFAULT_MAX_CELLS,
          'the most cells the map holds: those of the 32 x 32 tiles its readings reach (its memory, about 32 bytes '
          'a cell, 64 for dempster_shafer); a reading that would need more is refused and counted (over_max_cells)',
          lo=1, hi=2**40),
    Param('max_extent_cells', DEFAULT_MAX_EXTENT_CELLS,
          'the largest box (width x height cells) an auto extent grows to: the published OccupancyGrid and the '
          'saved map have this many cells at most; readings reaching beyond are clipped and counted (clipped)',
          lo=1, hi=2**40),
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
          "a laser beam's width (rad): 0, a ray (the cells it passes, each scan's cells updated once, occupied "
          "before free); > 0, a cone that wide (no wider than the beam's real divergence)", lo=0.0, hi=math.pi),
    Param('laser_max_range', LASER_MAX_RANGE,
          'laser beams are cut here (m): an echo beyond clears up to it, a no return clears no farther (as '
          "slam_toolbox's max_laser_range); 0: the scan's range_max", lo=0.0, hi=1e4),
    Param('beam_stride', 1, 'fuse every n-th beam of a scan', lo=1, hi=100000),
    Param('neighbour_safe', True, 'free space of one sonar never erases an obstacle a sonar of the same scan sees'),
    Param('clear_footprint', True,
          'the cells under the robot at each pose are free (one visit per cell per pose the robot moved to; '
          'see footprint_radius)'),
    Param('footprint_radius', 0.0, "radius of the robot's footprint (m); 0: the ring's robot_radius", lo=0.0,
          hi=100.0),
    Param('sensor_qos', 'auto',
          'auto (each input topic subscribed once a publisher of it is seen: reliable, KEEP_ALL, where every '
          'publisher offers reliable, else best effort, as ros2 bag record does) | best_effort (matches any '
          'driver) | reliable (KEEP_ALL: loses nothing, matches reliable publishers only)', choices=QOS_MODES),
    Param('pose_timeout', 5.0,
          'how long a reading waits for a pose at or after its stamp, or a sensor for its TF mount (s of '
          'steady time; more than the pose period, and more than the 3 s a reliable DDS stream may take to '
          'repair a lost message)', lo=0.0, hi=600.0),
    Param('max_kept_readings', 2_000_000,
          'fused readings kept to re-fuse on a rule change (the oldest are given up beyond it: memory stays '
          'bounded on long runs; 0 keeps none)', lo=0, hi=2**40),
    Param('save_dir', 'maps', 'folder ~/save_map writes into'),
    Param('map_name', 'map', 'file name (no folders) ~/save_map writes'),
    Param('checkpoint_period', 0.0,
          'seconds between checkpoints of the evidence into save_dir/<map_name>.checkpoint.npz (written '
          'atomically); 0 = none', lo=0.0, hi=86400.0),
    Param('resume', False, 'reload save_dir/<map_name>.checkpoint.npz at start, if it exists'),
    Param('publish_evidence', False,
          "a robot of a fleet: publish the evidence (sonar_fusion_msgs/EvidenceTiles on evidence_topic, the tiles "
          "changed since the last message; reliable) and serve all of it (<evidence_topic>_state) for "
          'evidence_merger'),
    Param('evidence_topic', 'evidence', 'topic of the evidence tiles (publish_evidence)', topic=True),
    Param('evidence_rate', 2.0, 'evidence messages per second at most (publish_evidence)', lo=0.01, hi=100.0),
    Param('evidence_tile_size', 16, 'cells on a side of an evidence tile (publish_evidence)', lo=1, hi=4096),
    Param('evidence_heartbeat', 5.0,
          'an evidence message (empty when nothing changed) at least this often (s), so that a merger notices a '
          'lost last message or a restarted mapper while the robot is idle; 0 = only when something changed',
          lo=0.0, hi=3600.0),
    Param('evidence_compression', 'zlib',
          "zlib (the tiles' values deflated at level 1: about 2.4 times fewer bytes for some ms a message) | none",
          choices=('zlib', 'none')),
)

#: The parameters that mean something offline: bag_to_map's flags (``--`` + name with dashes).
OFFLINE = ('range_topics', 'scan_topics', 'pointcloud_topics', 'pointcloud2_topics', 'odom_topic', 'pose_source',
           'fixed_pose', 'use_tf', 'base_frame', 'tf_map_frame', 'fusion_rule', 'dombi_lambda', 'width', 'height',
           'resolution', 'origin_x', 'origin_y', 'map_extent', 'max_cells', 'max_extent_cells',
           'sensor_ring', 'k_e', 'k_o', 'delta_r',
           'occupancy_profile', 'visibility_range', 'clear_on_max_reading', 'fov_scale', 'laser_k_e', 'laser_k_o',
           'laser_delta_r', 'laser_beam_width', 'laser_max_range', 'beam_stride', 'neighbour_safe', 'clear_footprint',
           'footprint_radius')
#: The node's alone: input QoS, what it publishes and serves, checkpoints, and waiting on its clock
#: (offline, readings wait for their pose until the bag ends) and re-fusion on a rule change; and the
#: odom frame's pose (bag_to_map has its own --map-from-odom, one per --bag).
NODE_ONLY = ('publish_cones', 'publish_rate', 'foxglove_port', 'map_frame', 'sensor_qos', 'pose_timeout',
             'max_kept_readings', 'save_dir', 'map_name', 'checkpoint_period', 'resume', 'map_from_odom',
             'publish_evidence', 'evidence_topic', 'evidence_rate', 'evidence_tile_size',
             'evidence_heartbeat', 'evidence_compression')
BY_NAME = {p.name: p for p in SPEC}


def flag(name: str) -> str:
    """bag_to_map's flag of a parameter: ``k_e`` -> ``--k-e``."""
    return '--' + name.replace('_', '-')


def defaults() -> dict[str, Any]:
    """Every parameter at its spec default."""
    return {p.name: p.default for p in SPEC}


def settings(values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The spec's defaults with ``values`` over them, each checked by the spec (ValueError naming
    the parameter); integers are taken for float parameters."""
    out = defaults()
    for name, value in (values or {}).items():
        param = BY_NAME.get(name)
        if param is None:
            raise ValueError(f'unknown mapper setting "{name}"')
        if isinstance(param.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        reason = param.refusal(value)
        if reason:
            raise ValueError(reason)
        out[name] = value
    return out


def topics(values: list[str]) -> list[str]:
    """A topic-list parameter without its empty entries ([''] is "none")."""
    return [t for t in values if t]


def sonar_model(s: Mapping[str, Any]) -> SonarModel:
    """The sonar's inverse model of the settings."""
    return SonarModel(k_e=s['k_e'], k_o=s['k_o'], delta_r=s['delta_r'], occupancy_profile=s['occupancy_profile'],
                      visibility_range=s['visibility_range'] or None,
                      clear_on_max_reading=s['clear_on_max_reading'], fov_scale=s['fov_scale'])


def start_geometry(s: Mapping[str, Any]) -> GridGeometry:
    """The grid the map starts from; ParameterValueError (naming the parameters) if no grid can be
    so (an origin + size that overflows, or whose coordinates cannot tell its cells apart)."""
    problem = grid_problem(s['width'], s['height'], s['resolution'], s['origin_x'], s['origin_y'])
    if problem is not None:
        raise ParameterValueError(f'parameters origin_x, origin_y, width, height, resolution: {problem[1]}')
    return GridGeometry(width=s['width'], height=s['height'], resolution=s['resolution'], origin_x=s['origin_x'],
                        origin_y=s['origin_y'])


def footprint_radius(s: Mapping[str, Any], ring: SensorRing) -> float | None:
    """The footprint clearing radius of the settings (None: off)."""
    if not s['clear_footprint'] or s['pose_source'] == 'fixed':
        return None
    radius = s['footprint_radius'] or ring.robot_radius
    return radius if radius > 0 else None


def make_mapper(s: Mapping[str, Any], *, live: bool, geometry: GridGeometry | None = None,
                ring: SensorRing | None = None, model: SonarModel | None = None,
                laser: SonarModel | None = None, keep_evidence: bool = True) -> LiveMapper:
    """The LiveMapper of the settings: ``live`` waits pose_timeout of steady time for a pose and
    holds scans as the node does; offline readings wait for their pose until the end."""
    ring = ring if ring is not None else load_ring(s['sensor_ring'])
    mapper = LiveMapper(
        geometry if geometry is not None else start_geometry(s), ring, rule=s['fusion_rule'],
        model=model if model is not None else sonar_model(s), dombi_lambda=s['dombi_lambda'],
        neighbour_safe=s['neighbour_safe'], extent=s['map_extent'], max_cells=s['max_cells'],
        max_extent_cells=s['max_extent_cells'],
        pose_timeout_ns=int(s['pose_timeout'] * 1e9) if live else None,
        scan_hold_ns=500_000_000 if live else None, keep_evidence=keep_evidence,
        fixed_pose=tuple(s['fixed_pose']) if s['pose_source'] == 'fixed' else None,
        max_kept_readings=s['max_kept_readings'] if live else None,
        laser=laser if laser is not None else laser_model(s['laser_k_e'], s['laser_k_o'], s['laser_delta_r'],
                                                          max_range=s['laser_max_range'] or None,
                                                          ray=not s['laser_beam_width']),
        beam_stride=s['beam_stride'], laser_beam_width=s['laser_beam_width'] or None,
        footprint_radius=footprint_radius(s, ring))
    frame = s.get('map_from_odom', [0.0, 0.0, 0.0])
    mapper.map_from_odom = (float(frame[0]), float(frame[1]), float(frame[2])) if any(frame) else None
    return mapper
