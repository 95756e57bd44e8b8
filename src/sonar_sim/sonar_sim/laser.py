"""A planar laser scanner: beams traced exactly along their axes by the sonar's ray tracer.

Defaults are a Hokuyo URG's: 0.02-5.6 m, 270 degrees, 0.36 degree steps (751 beams), mounted
in ``laser_link``. Each beam's range is the distance along its axis to the first occupied cell
(the ``axis`` echo model, exact grid traversal) plus Gaussian range noise; no return within
range_max is +inf and a return closer than range_min is -inf (REP-117).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sonar_fusion_common.geometry import compose
from sonar_fusion_common.world import World

from .raytrace import trace

LASER_FRAME = 'laser_link'
NOISE_STREAM = 7          # the laser's noise of seed s: default_rng([s, NOISE_STREAM]), apart from the sonar's


@dataclass(frozen=True)
class Laser:
    """One scanner: its mount on the robot (x, y, yaw in the base frame) and its beams."""

    x: float = 0.1
    y: float = 0.0
    yaw: float = 0.0
    angle_min: float = math.radians(-135.0)
    angle_max: float = math.radians(135.0)
    angle_increment: float = math.radians(0.36)
    range_min: float = 0.02
    range_max: float = 5.6
    range_std: float = 0.01
    frame_id: str = LASER_FRAME

    def __post_init__(self) -> None:
        for name in ('x', 'y', 'yaw', 'angle_min', 'angle_max', 'angle_increment', 'range_min', 'range_max',
                     'range_std'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f'laser {name} must be finite, got {getattr(self, name)}')
        if self.angle_increment == 0.0 or (self.angle_max - self.angle_min) / self.angle_increment < 0:
            raise ValueError(f'laser angle_increment {self.angle_increment} does not step from angle_min '
                             f'{self.angle_min} to angle_max {self.angle_max}')
        if not 0.0 <= self.range_min < self.range_max:
            raise ValueError(f'laser needs 0 <= range_min < range_max, got {self.range_min}, {self.range_max}')
        if self.range_std < 0.0:
            raise ValueError(f'laser range_std must be >= 0, got {self.range_std}')

    @property
    def beams(self) -> int:
        """Number of beams (angle_min, angle_min + increment, ... up to angle_max)."""
        return int(math.floor((self.angle_max - self.angle_min) / self.angle_increment + 1e-9)) + 1

    @property
    def angles(self) -> np.ndarray:
        """Each beam's angle in the laser frame (rad)."""
        return self.angle_min + np.arange(self.beams) * self.angle_increment

    @property
    def mount(self) -> np.ndarray:
        """(1, 3) the mount as the ring's mounts are given."""
        return np.array([[self.x, self.y, self.yaw]])


def measure_laser(world: World, laser: Laser, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Ranges (N, beams) float32 of the scanner at robot ``poses`` (N, 3), REP-117 infinities."""
    sensor = compose(np.asarray(poses, dtype=np.float64).reshape(-1, 3), laser.mount)[:, 0]
    n, b = len(sensor), laser.beams
    theta = sensor[:, 2:3] + laser.angles[None, :]
    x = np.repeat(sensor[:, 0], b)
    y = np.repeat(sensor[:, 1], b)
    dist = trace(world.occupied, world.geometry, x, y, theta.ravel(), laser.range_max, echo_model='axis')
    dist = dist.reshape(n, b)
    if laser.range_std:
        dist = dist + rng.normal(0.0, laser.range_std, size=dist.shape)
    out = dist.astype(np.float32)
    out[dist >= laser.range_max] = np.inf
    out[dist < laser.range_min] = -np.inf
    return out


def laser_rng(seed: int) -> np.random.Generator:
    """The laser noise's random stream of ``seed`` (the sonar readings of a seed never change)."""
    return np.random.default_rng([seed, NOISE_STREAM])
