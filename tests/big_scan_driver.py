"""A laser driver of its own process for the tests: publishes a pose, one LaserScan of ``beams``
beams (4 m everywhere, frame laser_link) and a second pose, reliable, then stays up until ended.

A separate process, as on a robot: a participant that both writes megabytes and asks services
sees its own requests wait behind its own burst (DDS, not the node under test)."""
from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import LaserScan

from sonar_fusion_common.ros_messages import ns_to_stamp, odometry, sensor_qos

S = 1_000_000_000


def main(beams: int) -> None:
    rclpy.init()
    node = rclpy.create_node('big_scan_driver')
    scans = node.create_publisher(LaserScan, '/scan', sensor_qos(True))
    odom = node.create_publisher(Odometry, '/odom', sensor_qos(True))
    while not (scans.get_subscription_count() and odom.get_subscription_count()):
        rclpy.spin_once(node, timeout_sec=0.05)
    odom.publish(odometry(np.array([5.0, 5.0, 0.0]), ns_to_stamp(10 * S)))
    scan = LaserScan()
    scan.header.stamp, scan.header.frame_id = ns_to_stamp(10 * S + S // 2), 'laser_link'
    scan.angle_min, scan.angle_increment = -math.pi, 2 * math.pi / beams
    scan.angle_max = scan.angle_min + (beams - 1) * scan.angle_increment
    scan.range_min, scan.range_max = 0.05, 30.0
    scan.ranges = np.full(beams, 4.0, dtype=np.float32).tolist()
    scans.publish(scan)
    odom.publish(odometry(np.array([5.0, 5.0, 0.0]), ns_to_stamp(11 * S)))
    print('published', flush=True)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass


if __name__ == '__main__':
    main(int(sys.argv[1]))
