"""``sonar_sim_node``: a robot with a sonar ring in a world, publishing REP-117 Range readings.

Publishes ``sonar/range_<i>`` (sensor_msgs/Range), ``odom`` (nav_msgs/Odometry, odom -> base_link)
and ``ground_truth_map`` (nav_msgs/OccupancyGrid, reliable + transient_local); with ``laser: true``
also ``scan`` (sensor_msgs/LaserScan of a Hokuyo-like scanner in ``laser_link``, mounted at
``laser_mount``), stamped as the sonars of the same sensing instant. Modes:
``random_points`` (the paper: the ring fires at num_points random free poses), ``wander``
(drives with reactive obstacle avoidance) and ``teleop`` (follows geometry_msgs/Twist on
``cmd_vel``). ``use_start_pose``: a robot of a fleet starts at ``start_pose`` (in the world,
which is then the frame ``map`` of ground_truth_map) and its odometry is in its own odom frame,
zero at that pose. When num_points sensing instants are published it logs so and publishes their
number on ``~/done`` (std_msgs/UInt64, transient_local).
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from sensor_msgs.msg import LaserScan, Range
from std_msgs.msg import UInt64

from sonar_fusion_common.errors import SonarFusionError
from sonar_fusion_common.params import Param, declare_all
from sonar_fusion_common.ring import make_ring
from sonar_fusion_common.ros_messages import (
    MAP_QOS,
    laser_scan_message,
    occupancy_grid,
    odometry,
    publish_lossless,
    range_message,
    sensor_qos,
)
from sonar_fusion_common.runner import run_node
from sonar_fusion_common.world import load_world

from ..laser import Laser, laser_rng, measure_laser
from ..motion import Clearance, step_safely, wander_command
from ..raytrace import ECHO_MODELS
from ..simulate import Noise, free_pose_cells, measure, simulate

MODES = ('random_points', 'wander', 'teleop')


_LASER = Laser()
PARAMETERS = (
    Param('world', 'lab', 'lab | hospital | path to a map_server YAML'),
    Param('num_points', 4500, 'sensing instants to publish', lo=0),
    Param('seed', 1, 'random seed (poses, noise)', lo=0),
    Param('range_noise_std', Noise().range_std, 'std dev of range noise (m)', lo=0.0, hi=10.0),
    Param('bearing_noise_std_deg', math.degrees(Noise().bearing_std),
          'std dev of beam direction noise (deg)', lo=0.0, hi=90.0),
    Param('rate', 100.0, 'sensing instants per second', lo=0.1, hi=10000.0),
    Param('mode', 'random_points', 'random_points | wander | teleop', choices=MODES),
    Param('echo_model', 'cone',
          "cone (a real sonar: the nearest echo anywhere in the beam, the default, which the mapper's defaults "
          "model) | axis (the paper's: the echo on the beam's axis; map it with fov_scale 0.3 and "
          'clear_on_max_reading false, as the launch file does)', choices=ECHO_MODELS),
    Param('num_sonars', 8, 'sonars evenly spaced on the perimeter', lo=1, hi=64),
    Param('reliable', True, 'publish readings reliably (else best effort)'),
    Param('wait_for_subscribers', 1,
          'start sensing once every Range topic and odom have this many subscribers (1: a mapper started later '
          'misses nothing; 0: at once)', lo=0, hi=1000),
    Param('laser', False, 'also publish a laser scanner on scan (sensor_msgs/LaserScan)'),
    Param('laser_mount', [_LASER.x, _LASER.y, _LASER.yaw], 'x, y (m), yaw (rad) of laser_link in the base frame',
          size=3),
    Param('laser_range_noise_std', _LASER.range_std, 'std dev of laser range noise (m)', lo=0.0, hi=10.0),
    Param('laser_angle_increment_deg', math.degrees(_LASER.angle_increment),
          'angle between the laser\'s beams over its 270 degrees (0.36: a URG, 751 beams; 0.25: a UTM-30LX, 1,081)',
          lo=0.01, hi=90.0),
    Param('laser_range_max', _LASER.range_max, 'the laser\'s range_max (m; 5.6 a URG, 30 a UTM-30LX)', lo=0.1,
          hi=1000.0),
    Param('odom_frame', 'odom', 'frame of odom (and of the world, unless use_start_pose)'),
    Param('use_start_pose', False,
          "a robot of a fleet: start at start_pose, odometry in the robot's own odom frame, (0, 0, 0) at start_pose "
          '(false: wander and teleop start in a free cell near the middle, odometry in the world frame)'),
    Param('start_pose', [0.0, 0.0, 0.0],
          'use_start_pose: [x, y, yaw] in the world (m, rad) where the robot starts (wander, teleop) and its odom '
          "frame lies (a mapper's map_from_odom); random_points poses are world poses, sent in this odom frame",
          size=3),
    Param('base_frame', 'base_link', 'robot body frame'),
)


class SonarSimNode(Node):
    """The simulator: one timer tick = one sensing instant of the whole ring."""

    _last_ranges: np.ndarray    # the ring's ranges at the last tick (set by every wander/teleop tick)

    def __init__(self) -> None:
        super().__init__('sonar_sim_node')
        p = declare_all(self, PARAMETERS)
        self.num_points = p['num_points']
        self.rate = p['rate']
        self.mode = p['mode']                    # one of MODES: the spec refuses others
        self.echo_model = p['echo_model']
        self.wait_for = p['wait_for_subscribers']
        self.odom_frame = p['odom_frame']
        self.base_frame = p['base_frame']
        start = p['start_pose']
        if len(start) != 3 or not all(math.isfinite(v) for v in start):
            raise SonarFusionError(f'start_pose must be [x, y, yaw] of finite numbers, got {list(start)}')
        # the pose of the robot's odom frame in the world (None: odometry in the world frame)
        self.odom_origin = np.array(start, dtype=np.float64) if p['use_start_pose'] else None
        seed = p['seed']
        self.world = load_world(p['world'])
        self.ring = make_ring(int(p['num_sonars']))
        mount = p['laser_mount']
        if len(mount) != 3:
            raise SonarFusionError(f'laser_mount must be [x, y, yaw], got {list(mount)}')
        self.laser = Laser(x=float(mount[0]), y=float(mount[1]), yaw=float(mount[2]),
                           angle_increment=math.radians(p['laser_angle_increment_deg']),
                           range_max=p['laser_range_max'], range_std=p['laser_range_noise_std']) \
            if p['laser'] else None
        self.noise = Noise(range_std=p['range_noise_std'], bearing_std=math.radians(p['bearing_noise_std_deg']))
        self.rng = np.random.default_rng(seed + 1_000_003)  # wander/teleop noise; random_points uses seed
        self.scans = simulate(self.world, self.ring, self.num_points, seed, self.noise, self.echo_model) \
            if self.mode == 'random_points' else None
        self.laser_ranges = measure_laser(self.world, self.laser, self.scans.poses, laser_rng(seed)) \
            if self.laser is not None and self.scans is not None else None
        qos = sensor_qos(p['reliable'])
        self.scan_pub = self.create_publisher(LaserScan, 'scan', qos) if self.laser is not None else None
        self.range_pubs = [self.create_publisher(Range, f'sonar/range_{i}', qos) for i in range(len(self.ring))]
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos)
        self.map_pub = self.create_publisher(OccupancyGrid, 'ground_truth_map', MAP_QOS)
        self.done_pub = self.create_publisher(UInt64, '~/done', MAP_QOS)
        world_frame = self.odom_frame if self.odom_origin is None else 'map'    # the world is the fleet's map
        self.map_pub.publish(occupancy_grid(self.world.occupancy_values(), self.world.geometry, world_frame,
                                            self.get_clock().now().to_msg()))
        self.cmd = (0.0, 0.0)
        if self.mode == 'teleop':
            self.create_subscription(Twist, 'cmd_vel', self._on_cmd_vel, 10)
        self.clearance = Clearance(self.world)
        self.pose = self._start_pose()
        self.published = 0
        self.timer = self.create_timer(1.0 / self.rate, self._tick)
        self.get_logger().info(
            f'world "{self.world.name}" ({self.world.geometry.width}x{self.world.geometry.height} cells), '
            f'{len(self.ring)} sonars, mode {self.mode}, {self.num_points} points at {self.rate:g} Hz, '
            f'echo model {self.echo_model}' + (f', laser on scan ({self.laser.beams} beams)' if self.laser else ''))
        if self.wait_for > 0 and self.num_points > 0:
            self.get_logger().info(f'waiting for {self.wait_for} subscriber(s) on every Range topic and odom '
                                   '(wait_for_subscribers; 0 starts at once)')

    def _start_pose(self) -> np.ndarray:
        """Where the robot starts in the world: the first random point, start_pose (checked
        free), or a free cell near the middle."""
        if self.scans is not None and len(self.scans):
            return self.scans.poses[0].copy()
        if self.odom_origin is not None:
            x, y, _ = self.odom_origin
            if self.clearance.at(x, y) < self.ring.robot_radius + self.world.geometry.resolution * math.sqrt(2.0):
                raise SonarFusionError(f'start_pose ({x:g}, {y:g}) is not free in world "{self.world.name}" '
                                       f'(the robot, {self.ring.robot_radius:g} m in radius, would touch an obstacle)')
            return self.odom_origin.copy()
        cells = free_pose_cells(self.world, self.ring.robot_radius)    # free, with room for the robot
        row, col = cells[len(cells) // 2]
        x, y = self.world.geometry.cell_center(row, col)
        return np.array([float(x), float(y), 0.0])

    def _in_odom(self, pose: np.ndarray) -> np.ndarray:
        """A world pose in the robot's odom frame (the world frame itself without use_start_pose)."""
        if self.odom_origin is None:
            return pose
        ox, oy, oyaw = self.odom_origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        dx, dy = pose[0] - ox, pose[1] - oy
        return np.array([c * dx + s * dy, -s * dx + c * dy, math.remainder(pose[2] - oyaw, 2.0 * math.pi)])

    def _on_cmd_vel(self, msg: Twist) -> None:
        self.cmd = (float(msg.linear.x), float(msg.angular.z))

    def _ready(self) -> bool:
        if self.wait_for <= 0:
            return True
        pubs = [*self.range_pubs, self.odom_pub, *([self.scan_pub] if self.scan_pub else [])]
        if all(p.get_subscription_count() >= self.wait_for for p in pubs):
            self.get_logger().info(f'{self.wait_for} subscriber(s) on every topic: sensing starts')
            self.wait_for = 0
            return True
        return False

    def _tick(self) -> None:
        if self.published >= self.num_points:
            self._finish()                  # num_points 0: done at once
            return
        if not self._ready():
            return
        dt = 1.0 / self.rate
        beams = None
        if self.scans is not None:
            pose = self.scans.poses[self.published]
            ranges = self.scans.ranges[self.published]
            beams = self.laser_ranges[self.published] if self.laser_ranges is not None else None
        else:
            if self.published:
                if self.mode == 'teleop':
                    v, w = self.cmd
                else:
                    v, w = wander_command(self._last_ranges, self.ring.mounts[:, 2], self.rng)
                self.pose = step_safely(self.pose, v, w, dt, self.clearance, self.ring.robot_radius)
            pose = self.pose
            ranges = measure(self.world, self.ring, pose[None], self.rng, self.noise, self.echo_model)[0]
            self._last_ranges = ranges
            if self.laser is not None:
                beams = measure_laser(self.world, self.laser, pose[None], self.rng)[0]
        stamp = self.get_clock().now().to_msg()
        publish_lossless(self.odom_pub, odometry(self._in_odom(pose), stamp, self.odom_frame, self.base_frame))
        ring = self.ring
        for i, pub in enumerate(self.range_pubs):
            publish_lossless(pub, range_message(float(ranges[i]), stamp, ring.frame_ids[i], ring.fov[i],
                                                ring.min_range[i], ring.max_range[i]))
        if beams is not None:
            publish_lossless(self.scan_pub, laser_scan_message(beams, stamp, self.laser))
        self.published += 1
        if self.published >= self.num_points:
            self._finish()

    def _finish(self) -> None:
        """Latch ~/done and stop the timer (an idle simulator takes no CPU)."""
        self.timer.cancel()
        self.done_pub.publish(UInt64(data=self.published))
        self.get_logger().info(f'done: published {self.published} sensing points '
                               f'({self.published * len(self.ring)} Range messages)')


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run sonar_sim sonar_sim_node``."""
    run_node(SonarSimNode, 'sonar_sim_node', args, (SonarFusionError, ValueError))
