"""Sensing at random free poses: the paper's SIMULATION section, reproducible from a seed."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sonar_fusion_common.geometry import compose
from sonar_fusion_common.readings import Scans
from sonar_fusion_common.ring import Ring, make_ring
from sonar_fusion_common.world import World

from .raytrace import ECHO_MODELS, trace

DEFAULT_POINTS = 4500


@dataclass(frozen=True)
class Noise:
    """Gaussian white noise on the beam direction (rad) and on the traced distance (m)."""

    range_std: float = 0.05
    bearing_std: float = math.radians(2.0)

    def __post_init__(self) -> None:
        for name in ('range_std', 'bearing_std'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be a finite standard deviation >= 0, got {value}')


def free_pose_cells(world: World, clearance: float) -> np.ndarray:
    """(row, col) of cells where a disc of radius ``clearance`` centred anywhere in the cell
    overlaps no obstacle cell (centre distance >= clearance + one cell diagonal)."""
    dist = ndimage.distance_transform_edt(world.free) * world.geometry.resolution
    need = clearance + world.geometry.resolution * math.sqrt(2.0)
    return np.argwhere(world.free & (dist >= need))


def sample_poses(world: World, n: int, rng: np.random.Generator, clearance: float) -> np.ndarray:
    """``n`` uniform random poses (x, y, yaw) in free space at least ``clearance`` from obstacles."""
    if n < 0:
        raise ValueError(f'num_points must be >= 0, got {n}')
    cells = free_pose_cells(world, clearance)
    if len(cells) == 0:
        raise ValueError(f'world "{world.name}" has no free cell with {clearance} m clearance')
    pick = cells[rng.integers(0, len(cells), size=n)]
    x, y = world.geometry.cell_center(pick[:, 0], pick[:, 1])
    res = world.geometry.resolution
    x = x + rng.uniform(-0.5, 0.5, size=n) * res
    y = y + rng.uniform(-0.5, 0.5, size=n) * res
    yaw = rng.uniform(-math.pi, math.pi, size=n)
    return np.stack([x, y, yaw], axis=1)


def measure(world: World, ring: Ring, poses: np.ndarray, rng: np.random.Generator, noise: Noise,
            echo_model: str = 'axis') -> np.ndarray:
    """Noisy ranges (N, S) float32 of the ring at ``poses``.

    The beam direction is corrupted by N(0, bearing_std), the traced distance by N(0, range_std);
    a noisy distance at or beyond max_range is +inf, one below min_range is -inf (REP-117).
    """
    if echo_model not in ECHO_MODELS:
        raise ValueError(f'echo_model must be one of {", ".join(ECHO_MODELS)}, got "{echo_model}"')
    sensors = compose(poses, ring.mounts)
    shape = sensors.shape[:2]
    theta = sensors[..., 2] + rng.normal(0.0, noise.bearing_std, size=shape) if noise.bearing_std else sensors[..., 2]
    max_range = np.broadcast_to(ring.max_range, shape)
    fov = np.broadcast_to(ring.fov, shape)
    dist = trace(world.occupied, world.geometry, sensors[..., 0], sensors[..., 1], theta,
                 max_range.ravel(), fov.ravel(), echo_model).reshape(shape)
    if noise.range_std:
        dist = dist + rng.normal(0.0, noise.range_std, size=shape)
    out = dist.astype(np.float32)
    out[dist >= max_range] = np.inf
    out[dist < np.broadcast_to(ring.min_range, shape)] = -np.inf
    return out


def simulate(world: World, ring: Ring | None = None, num_points: int = DEFAULT_POINTS, seed: int = 0,
             noise: Noise | None = None, echo_model: str = 'axis') -> Scans:
    """Fire the ring at ``num_points`` random free poses (random heading); same seed, same scans."""
    ring = ring if ring is not None else make_ring()
    noise = noise if noise is not None else Noise()
    rng = np.random.default_rng(seed)
    poses = sample_poses(world, num_points, rng, ring.robot_radius)
    return Scans(poses=poses, ranges=measure(world, ring, poses, rng, noise, echo_model), ring=ring)
