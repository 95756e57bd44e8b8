"""Outlines of the latest readings' cones for a viewer (no ROS import: the node turns them into a
visualization_msgs/MarkerArray)."""
from __future__ import annotations

import numpy as np

from sonar_fusion_common.readings import Kind, Readings

from .sensor_model import SonarModel

ARC_POINTS = 9          # points on a cone's far arc
MAX_BEAMS_SHOWN = 2048  # laser beams drawn at most (every n-th of a larger scan)


def newest_scan(readings: Readings) -> Readings:
    """The readings of the batch's last scan (one firing of the ring)."""
    if not len(readings):
        return readings
    return readings.subset(np.flatnonzero(readings.scan == readings.scan[-1]))


def cone_outlines(readings: Readings, model: SonarModel) -> tuple[np.ndarray, np.ndarray]:
    """Closed outlines (n, ARC_POINTS + 2, 2) of each reading's cone in ``model``: apex, the arc at its
    range (max_range for no echo), apex again; and each reading's Kind. Readings without a
    finite reach (invalid, too close) get an outline of zero length at the sensor."""
    n = len(readings)
    kinds = readings.kinds()
    reach = np.where(kinds == Kind.ECHO, readings.range, readings.max_range)
    reach = np.where(np.isfinite(reach) & ((kinds == Kind.ECHO) | (kinds == Kind.NO_ECHO)), reach, 0.0)
    half = model.half_cone(readings.fov)
    angles = readings.yaw[:, None] + half[:, None] * np.linspace(-1.0, 1.0, ARC_POINTS)[None, :]
    out = np.empty((n, ARC_POINTS + 2, 2))
    out[:, 0, 0], out[:, 0, 1] = readings.x, readings.y
    out[:, 1:-1, 0] = readings.x[:, None] + reach[:, None] * np.cos(angles)
    out[:, 1:-1, 1] = readings.y[:, None] + reach[:, None] * np.sin(angles)
    out[:, -1] = out[:, 0]
    return out, kinds


def beam_segments(readings: Readings) -> np.ndarray:
    """Line segments (n, 2, 2) from each laser beam's origin to its end (max_range for no echo;
    none for invalid or too-close beams)."""
    kinds = readings.kinds()
    use = (kinds == Kind.ECHO) | (kinds == Kind.NO_ECHO)
    r = np.where(kinds == Kind.ECHO, readings.range, readings.max_range)[use]
    x, y, yaw = readings.x[use], readings.y[use], readings.yaw[use]
    return np.stack([np.stack([x, y], axis=1), np.stack([x + r * np.cos(yaw), y + r * np.sin(yaw)], axis=1)], axis=1)
