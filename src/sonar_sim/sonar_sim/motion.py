"""Robot motion for the simulator's ``wander`` and ``teleop`` modes (no ROS)."""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from sonar_fusion_common.world import World


class Clearance:
    """Distance (m) from any point to the nearest obstacle cell centre, for collision checks."""

    def __init__(self, world: World):
        self._dist = ndimage.distance_transform_edt(world.free) * world.geometry.resolution
        self._geometry = world.geometry

    def at(self, x: float, y: float) -> float:
        """Clearance at (x, y); 0 outside the grid."""
        row, col = self._geometry.world_to_cell(x, y)
        if not self._geometry.contains(row, col):
            return 0.0
        return float(self._dist[row, col])


def integrate(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    """Unicycle step: pose (x, y, yaw) after driving v m/s, turning w rad/s for dt s."""
    x, y, yaw = pose
    yaw_mid = yaw + 0.5 * w * dt
    return np.array([x + v * dt * math.cos(yaw_mid), y + v * dt * math.sin(yaw_mid),
                     math.remainder(yaw + w * dt, 2.0 * math.pi)])


def step_safely(pose: np.ndarray, v: float, w: float, dt: float, clearance: Clearance,
                radius: float) -> np.ndarray:
    """Integrate, but refuse to move the robot's disc into an obstacle (it turns in place)."""
    new = integrate(pose, v, w, dt)
    margin = radius + 0.1 * math.sqrt(2.0)
    if clearance.at(new[0], new[1]) >= margin:
        return new
    return integrate(pose, 0.0, w, dt)


def wander_command(ranges: np.ndarray, yaws: np.ndarray, rng: np.random.Generator,
                   speed: float = 0.4, safe: float = 1.0) -> tuple[float, float]:
    """Reactive avoidance: drive ahead; turn away from the side whose sonars read closest."""
    finite = np.where(np.isfinite(ranges), ranges, 10.0)
    finite = np.where(ranges == -np.inf, 0.0, finite)
    bearing = np.remainder(yaws + math.pi, 2 * math.pi) - math.pi
    front = np.abs(bearing) <= math.radians(50)
    nearest_front = float(finite[front].min()) if front.any() else 10.0
    if nearest_front < safe:
        left = finite[(bearing > 0) & (bearing < math.pi / 2)]
        right = finite[(bearing < 0) & (bearing > -math.pi / 2)]
        turn = 1.0 if (left.min() if left.size else 10.0) > (right.min() if right.size else 10.0) else -1.0
        return 0.05, turn * 1.2
    return speed, float(rng.normal(0.0, 0.3))
