"""Laser scans as readings: each beam a narrow cone fused by the same rules as a sonar's.

A beam of a scan with ``angle_increment`` da covers the wedge of width ``beam_width`` (default
|da| times the stride) around its angle, so consecutive beams tile the scanned arc and every
cell centre in it belongs to one beam. Ranges follow REP-117 as in ``sensor_msgs/LaserScan``:
NaN invalid, +inf (or >= range_max) no return (clears the beam up to range_max), -inf or below
range_min too close (not fused). The laser's own inverse-model constants are
:func:`laser_model`'s.
"""
from __future__ import annotations

import numpy as np

from sonar_fusion_common.readings import Readings

from .sensor_model import SonarModel

LASER_K_E = 0.6       # free space along a laser beam is measured, not guessed: stronger than a sonar's
LASER_K_O = 0.9
LASER_DELTA_R = 0.1   # half-width of the occupied band (m): one cell, several times a scanner's range noise


def laser_model(k_e: float = LASER_K_E, k_o: float = LASER_K_O, delta_r: float = LASER_DELTA_R) -> SonarModel:
    """The inverse model for laser beams: the sonar's formulas with the laser's constants, the
    whole beam (fov_scale 1) and clearing on no return."""
    return SonarModel(k_e=k_e, k_o=k_o, delta_r=delta_r, clear_on_max_reading=True, fov_scale=1.0)


def fuse_beams(grid, beams: Readings, model: SonarModel | None = None):
    """Fuse laser beams into a grid with the laser's model (default :func:`laser_model`) and no
    neighbour-safe marking: a laser's beams tile their scan, there is no neighbour's cone to
    protect. Returns the grid's FuseStats."""
    return grid.fuse(beams, model if model is not None else laser_model(), neighbour_safe=False)


def beam_angles(angle_min: float, angle_increment: float, beams: int, stride: int = 1) -> np.ndarray:
    """Angles of the beams kept with ``stride`` (every stride-th, from the first)."""
    return angle_min + np.arange(0, beams, stride) * angle_increment


def scan_readings(sensor_poses: np.ndarray, angle_min: float, angle_increment: float, ranges: np.ndarray,
                  range_min: float, range_max: float, *, beam_width: float | None = None, stride: int = 1,
                  first_scan: int = 0) -> Readings:
    """Readings of scans: ``sensor_poses`` (N, 3) the scanner's pose in the map frame at each
    scan, ``ranges`` (N, B) the beams (every ``stride``-th is used); one scan id per scan."""
    if stride < 1:
        raise ValueError(f'beam_stride must be >= 1, got {stride}')
    poses = np.asarray(sensor_poses, dtype=np.float64).reshape(-1, 3)
    ranges = np.asarray(ranges).reshape(len(poses), -1)[:, ::stride]
    n, b = ranges.shape
    width = abs(angle_increment) * stride if beam_width is None else beam_width
    yaw = poses[:, 2:3] + beam_angles(angle_min, angle_increment, ranges.shape[1] * stride, stride)[None, :b]
    return Readings.build(np.repeat(poses[:, 0], b), np.repeat(poses[:, 1], b), yaw.ravel(), ranges.ravel(),
                          width, range_min, range_max, np.repeat(np.arange(first_scan, first_scan + n), b))
