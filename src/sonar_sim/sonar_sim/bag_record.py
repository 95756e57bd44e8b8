"""``record_bag``: simulate straight into a rosbag2 MCAP bag, no middleware.

The bag holds exactly what ``sonar_sim_node`` publishes: ``/sonar/range_<i>`` (sensor_msgs/Range),
``/odom`` (nav_msgs/Odometry), with ``--laser`` ``/scan`` (sensor_msgs/LaserScan), and one
``/ground_truth_map`` (nav_msgs/OccupancyGrid) recorded with
transient_local offered QoS, so a player re-latches it. Sensing instant i is stamped
``start + i / rate``; same seed, same bytes.
"""
from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from sonar_fusion_common.geometry import yaw_to_quaternion
from sonar_fusion_common.readings import Scans
from sonar_fusion_common.stamps import split_ns
from sonar_fusion_common.world import DEFAULT_WORLD, World, load_world

from .bag_qos import offered_qos
from .laser import Laser, laser_rng, measure_laser
from .simulate import Noise, simulate

START_NS = 1_700_000_000_000_000_000   # a fixed start time keeps recordings byte-identical
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RANGE, ODOM, GRID = 'sensor_msgs/msg/Range', 'nav_msgs/msg/Odometry', 'nav_msgs/msg/OccupancyGrid'
SCAN = 'sensor_msgs/msg/LaserScan'


def _stamp(ns: int):
    sec, nanosec = split_ns(ns)
    return TYPESTORE.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def _header(ns: int, frame: str):
    return TYPESTORE.types['std_msgs/msg/Header'](stamp=_stamp(ns), frame_id=frame)


def grid_message(world: World, ns: int, frame: str = 'odom'):
    """The world's true map as a rosbags OccupancyGrid."""
    t = TYPESTORE.types
    g = world.geometry
    pose = t['geometry_msgs/msg/Pose'](position=t['geometry_msgs/msg/Point'](x=g.origin_x, y=g.origin_y, z=0.0),
                                       orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    info = t['nav_msgs/msg/MapMetaData'](map_load_time=_stamp(ns), resolution=g.resolution, width=g.width,
                                         height=g.height, origin=pose)
    return t[GRID](header=_header(ns, frame), info=info, data=world.occupancy_values().ravel().astype(np.int8))


def odom_message(pose: np.ndarray, ns: int, frame: str = 'odom', child: str = 'base_link'):
    """Odometry at pose (x, y, yaw), zero twist and covariance."""
    t = TYPESTORE.types
    q = yaw_to_quaternion(float(pose[2]))
    p = t['geometry_msgs/msg/Pose'](position=t['geometry_msgs/msg/Point'](x=float(pose[0]), y=float(pose[1]), z=0.0),
                                    orientation=t['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3]))
    zero3 = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    return t[ODOM](header=_header(ns, frame), child_frame_id=child,
                   pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=p, covariance=np.zeros(36)),
                   twist=t['geometry_msgs/msg/TwistWithCovariance'](
                       twist=t['geometry_msgs/msg/Twist'](linear=zero3, angular=zero3), covariance=np.zeros(36)))


def scan_message(ranges: np.ndarray, ns: int, laser: Laser):
    """One laser scan as a rosbags LaserScan."""
    return TYPESTORE.types[SCAN](header=_header(ns, laser.frame_id), angle_min=float(laser.angle_min),
                                 angle_max=float(laser.angle_min + (laser.beams - 1) * laser.angle_increment),
                                 angle_increment=float(laser.angle_increment), time_increment=0.0, scan_time=0.0,
                                 range_min=float(laser.range_min), range_max=float(laser.range_max),
                                 ranges=np.asarray(ranges, dtype=np.float32), intensities=np.zeros(0, np.float32))


def write_bag(out: Path, world: World, scans: Scans, rate: float = 100.0, *, compress: bool = True,
              start_ns: int = START_NS, laser: Laser | None = None, laser_ranges: np.ndarray | None = None) -> Path:
    """Write scans as a rosbag2 MCAP directory (replaced if it exists); returns its path. With
    ``laser`` and its ``laser_ranges`` (N, beams) also ``/scan`` at each sensing instant."""
    if rate <= 0:
        raise ValueError(f'rate must be > 0, got {rate}')
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    ring = scans.ring
    t = TYPESTORE.types
    latched_qos = offered_qos(reliable=True, transient_local=True, depth=1)
    stream_qos = offered_qos(reliable=True, transient_local=False, depth=1000)
    with writer:
        latched = writer.add_connection('/ground_truth_map', GRID, typestore=TYPESTORE,
                                        offered_qos_profiles=[latched_qos])
        odom = writer.add_connection('/odom', ODOM, typestore=TYPESTORE,
                                     offered_qos_profiles=[stream_qos])
        ranges = [writer.add_connection(f'/sonar/range_{i}', RANGE, typestore=TYPESTORE,
                                        offered_qos_profiles=[stream_qos])
                  for i in range(len(ring))]
        scan = writer.add_connection('/scan', SCAN, typestore=TYPESTORE,
                                     offered_qos_profiles=[stream_qos]) \
            if laser is not None else None
        writer.write(latched, start_ns, TYPESTORE.serialize_cdr(grid_message(world, start_ns), GRID))
        for i in range(len(scans)):
            ns = start_ns + round(i * 1e9 / rate)
            writer.write(odom, ns, TYPESTORE.serialize_cdr(odom_message(scans.poses[i], ns), ODOM))
            for s, conn in enumerate(ranges):
                msg = t[RANGE](header=_header(ns, ring.frame_ids[s]), radiation_type=0,
                               field_of_view=float(ring.fov[s]), min_range=float(ring.min_range[s]),
                               max_range=float(ring.max_range[s]), range=float(scans.ranges[i, s]), variance=0.0)
                writer.write(conn, ns, TYPESTORE.serialize_cdr(msg, RANGE))
            if scan is not None:
                assert laser is not None and laser_ranges is not None  # a /scan connection only with both
                writer.write(scan, ns, TYPESTORE.serialize_cdr(scan_message(laser_ranges[i], ns, laser), SCAN))
    return out


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``ros2 run sonar_sim record_bag``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0].strip('`'))
    parser.add_argument('--world', default=DEFAULT_WORLD, help='lab | hospital | map YAML')
    parser.add_argument('--points', type=int, default=4500)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--rate', type=float, default=100.0, help='sensing instants per second of bag time')
    parser.add_argument('--echo-model', choices=('axis', 'cone'), default='axis')
    parser.add_argument('--range-noise', type=float, default=Noise().range_std)
    parser.add_argument('--bearing-noise', type=float, default=math.degrees(Noise().bearing_std), help='deg')
    parser.add_argument('--laser', action='store_true',
                        help='also record /scan, a Hokuyo-like scanner at laser_link (as sonar_sim_node laser:=true)')
    parser.add_argument('--no-compress', action='store_true', help='plain MCAP chunks (default: zstd)')
    parser.add_argument('--out', type=Path, required=True, help='bag directory to write')
    args = parser.parse_args(argv)
    try:
        world = load_world(args.world)
        scans = simulate(world, num_points=args.points, seed=args.seed, echo_model=args.echo_model,
                         noise=Noise(args.range_noise, math.radians(args.bearing_noise)))
        laser = Laser() if args.laser else None
        beams = measure_laser(world, laser, scans.poses, laser_rng(args.seed)) if laser else None
        path = write_bag(args.out, world, scans, args.rate, compress=not args.no_compress, laser=laser,
                         laser_ranges=beams)
    except (ValueError, OSError) as exc:
        parser.exit(2, f'record_bag: {exc}\n')
    print(f'wrote {path} ({len(scans)} sensing points, {scans.ranges.size} Range messages'
          + (f', {len(scans)} LaserScans of {laser.beams} beams)' if laser else ')'))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
