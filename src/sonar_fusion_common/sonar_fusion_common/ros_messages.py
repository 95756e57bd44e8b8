"""Conversions between the core's arrays and ROS 2 messages, and the suite's QoS profiles.

Imports ROS message packages (not rclpy): the nodes and the bag tools share it.
"""
from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan, Range

from .geometry import GridGeometry, from_float32, pose_2d, yaw_to_quaternion
from .stamps import split_ns, stamp_to_ns

__all__ = ['MAP_QOS', 'grid_values', 'laser_scan_message', 'ns_to_stamp', 'occupancy_grid', 'odometry',
           'odometry_pose', 'publish_lossless', 'range_message', 'sensor_qos', 'stamp_to_ns']

#: Map topics: KeepLast(1), reliable, transient_local (as map_server, slam_toolbox, Nav2 costmaps),
#: so a subscriber that starts late still gets the last map.
MAP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def sensor_qos(reliable: bool, depth: int = 1000) -> QoSProfile:
    """Range/odometry QoS. Best effort (KEEP_LAST ``depth``) matches any driver and loses what the
    reader cannot take; reliable is KEEP_ALL, so nothing is lost: a slow reader slows the writer
    (DDS RELIABLE with KEEP_LAST overwrites unacknowledged samples and nobody counts them)."""
    if reliable:
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def publish_lossless(publisher, msg, *, stop=lambda: False) -> int:
    """Publish on a KEEP_ALL reliable publisher, waiting while a reader's queue is full.

    rmw gives up a blocked publish after its blocking time with an error (the sample is then
    lost); this publishes again until it goes through or ``stop()`` is true. Returns the number
    of retries."""
    from rclpy._rclpy_pybind11 import RCLError
    retries = 0
    while True:
        try:
            publisher.publish(msg)
            return retries
        except RCLError:
            if stop():
                raise
            retries += 1


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time."""
    sec, nanosec = split_ns(ns)
    return Time(sec=sec, nanosec=nanosec)


def occupancy_grid(values: np.ndarray, geometry: GridGeometry, frame_id: str, stamp: Time) -> OccupancyGrid:
    """nav_msgs/OccupancyGrid from int8 values (0..100, -1) in OccupancyGrid row order."""
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.info.map_load_time = stamp
    msg.info.resolution = float(geometry.resolution)
    msg.info.width = geometry.width
    msg.info.height = geometry.height
    msg.info.origin.position.x = float(geometry.origin_x)
    msg.info.origin.position.y = float(geometry.origin_y)
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array('b', np.ascontiguousarray(values, dtype=np.int8).tobytes())   # 60x faster than a list
    return msg


def grid_values(msg: OccupancyGrid) -> tuple[np.ndarray, GridGeometry]:
    """(int8 values (height, width), geometry) of an OccupancyGrid."""
    geometry = GridGeometry(width=msg.info.width, height=msg.info.height,
                            resolution=from_float32(msg.info.resolution),
                            origin_x=msg.info.origin.position.x, origin_y=msg.info.origin.position.y)
    values = np.asarray(msg.data, dtype=np.int8).reshape(geometry.shape)
    return values, geometry


def odometry(pose: np.ndarray, stamp: Time, frame_id: str = 'odom', child_frame_id: str = 'base_link') -> Odometry:
    """nav_msgs/Odometry at pose (x, y, yaw)."""
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    q = yaw_to_quaternion(float(pose[2]))
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = q
    return msg


def odometry_pose(msg: Odometry) -> tuple[float, float, float]:
    """(x, y, yaw) of an Odometry message."""
    return pose_2d(msg.pose.pose)


def range_message(value: float, stamp: Time, frame_id: str, fov: float, min_range: float,
                  max_range: float) -> Range:
    """sensor_msgs/Range (ULTRASOUND) with REP-117 infinities kept."""
    msg = Range()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.radiation_type = Range.ULTRASOUND
    msg.field_of_view = float(fov)
    msg.min_range = float(min_range)
    msg.max_range = float(max_range)
    msg.range = float(value) if not math.isnan(value) else math.nan
    return msg


def laser_scan_message(ranges: np.ndarray, stamp: Time, laser) -> LaserScan:
    """sensor_msgs/LaserScan of one scan of a ``laser`` (frame_id, angle_min, angle_increment,
    beams, range_min, range_max: a :class:`sonar_sim.laser.Laser`; REP-117 infinities kept)."""
    msg = LaserScan()
    msg.header.frame_id = laser.frame_id
    msg.header.stamp = stamp
    msg.angle_min = float(laser.angle_min)
    msg.angle_max = float(laser.angle_min + (laser.beams - 1) * laser.angle_increment)
    msg.angle_increment = float(laser.angle_increment)
    msg.range_min = float(laser.range_min)
    msg.range_max = float(laser.range_max)
    msg.ranges = array.array('f', np.asarray(ranges, dtype=np.float32).tobytes())
    return msg
