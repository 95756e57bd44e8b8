"""Laser scans as readings: each beam a narrow cone fused by the same rules as a sonar's.

A beam of a scan with ``angle_increment`` da covers the wedge of width ``beam_width`` (default
|da| times the stride) around its angle, so consecutive beams tile the scanned arc and every
cell centre in it belongs to one beam. Ranges follow REP-117 as in ``sensor_msgs/LaserScan``:
NaN invalid, +inf (or >= range_max) no return (clears the beam up to range_max), -inf or below
range_min too close (not fused). The laser's own inverse-model constants are
:func:`laser_model`'s.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from sonar_fusion_common.readings import Readings

from .sensor_model import SonarModel

LASER_K_E = 0.6       # free space along a laser beam is measured, not guessed: stronger than a sonar's
LASER_K_O = 0.9
LASER_DELTA_R = 0.1   # half-width of the occupied band (m): one cell, several times a scanner's range noise
LASER_MAX_RANGE = 30.0  # m: beams are cut here (slam_toolbox's max_laser_range, octomap's sensor_model/max_range)


def laser_model(k_e: float = LASER_K_E, k_o: float = LASER_K_O, delta_r: float = LASER_DELTA_R,
                max_range: float | None = LASER_MAX_RANGE, ray: bool = True) -> SonarModel:
    """The inverse model for laser beams: the sonar's formulas with the laser's constants, on the
    beam's axis (``ray``; else over the beam's cone), beams cut at ``max_range`` (None: the
    scan's range_max), clearing on no return."""
    return SonarModel(k_e=k_e, k_o=k_o, delta_r=delta_r, clear_on_max_reading=True, fov_scale=1.0,
                      max_range=max_range, ray=ray)


def cut(beams: Readings, model: SonarModel) -> Readings:
    """The beams with their max_range cut to the model's: an echo beyond it is a beam that
    clears up to it, and a no-return clears no farther."""
    if model.max_range is None or not len(beams) or (beams.max_range <= model.max_range).all():
        return beams
    return replace(beams, max_range=np.minimum(beams.max_range, model.max_range))


def fuse_beams(grid, beams: Readings, model: SonarModel | None = None):
    """Fuse laser beams into a grid with the laser's model (default :func:`laser_model`): rays
    (:meth:`FusionGrid.fuse_rays`), or cones with no neighbour-safe marking (the beams tile their
    scan, there is no neighbour's cone to protect). Returns the grid's FuseStats."""
    model = model if model is not None else laser_model()
    beams = cut(beams, model)
    return grid.fuse_rays(beams, model) if model.ray else grid.fuse(beams, model, neighbour_safe=False)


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


def warm_up_rays(rule: str = 'bayes') -> float:
    """Load (or compile) the ray kernel for ``rule`` now, not at the first scan; seconds taken."""
    import time

    from sonar_fusion_common.geometry import GridGeometry

    from .grids import make_grid
    t0 = time.perf_counter()
    grid = make_grid(rule, GridGeometry(width=8, height=8, resolution=0.1))
    fuse_beams(grid, Readings.build([0.2, 0.2], [0.2, 0.2], [0.0, 0.5], [0.3, np.inf], 0.01, 0.05, 1.0, [0, 0]))
    return time.perf_counter() - t0

