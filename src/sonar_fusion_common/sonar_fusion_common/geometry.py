"""Grid geometry (REP-103 metres, OccupancyGrid cell convention) and 2-D pose helpers."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_RESOLUTION = 1e-4      # m: no grid is finer (a tenth of a millimetre)
MAX_CELL_REACH = 2**40     # cells from the frame's origin a grid may reach: float64 keeps 12 bits within a cell


@dataclass(frozen=True)
class GridGeometry:
    """A rectangular grid like nav_msgs/OccupancyGrid.

    Cell (row, col) = (iy, ix) covers [ox + ix*res, ox + (ix+1)*res) x [oy + iy*res, ...);
    row 0 is at the origin (the bottom of the map, +y up), as in OccupancyGrid.data.
    The origin's yaw must be 0 (rotated grids are not supported).
    """

    width: int
    height: int
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f'grid width and height must be positive, got {self.width}x{self.height}')
        if not (self.resolution > 0 and np.isfinite(self.resolution)):
            raise ValueError(f'grid resolution must be a positive number of metres, got {self.resolution}')

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (height, width)."""
        return (self.height, self.width)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        return (self.width * self.resolution, self.height * self.resolution)

    def world_to_cell(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (row, col) of world points; may lie outside the grid."""
        col = np.floor((np.asarray(x, dtype=float) - self.origin_x) / self.resolution).astype(np.int64)
        row = np.floor((np.asarray(y, dtype=float) - self.origin_y) / self.resolution).astype(np.int64)
        return row, col

    def cell_center(self, row: np.ndarray | int, col: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of cell centres."""
        x = self.origin_x + (np.asarray(col, dtype=float) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(row, dtype=float) + 0.5) * self.resolution
        return x, y

    def contains(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        """True where (row, col) is inside the grid."""
        row = np.asarray(row)
        col = np.asarray(col)
        return (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)


def grid_problem(width: int, height: int, resolution: float, origin_x: float, origin_y: float
                 ) -> tuple[str, str] | None:
    """Why a grid of this geometry cannot be mapped or planned on, as (kind, one-line reason), or
    None. Kinds: ``size`` (no cells), ``resolution`` (not finite, or finer than MIN_RESOLUTION),
    ``origin`` (not finite), ``extent`` (a corner more than MAX_CELL_REACH cells from the frame's
    origin: its coordinates overflow, or are too coarse to tell its cells apart)."""
    if not (width >= 1 and height >= 1):
        return 'size', f'a grid needs at least one cell, got {width} x {height}'
    if not (math.isfinite(resolution) and resolution >= MIN_RESOLUTION):
        return 'resolution', f'resolution {resolution:g} m is not a finite number >= {MIN_RESOLUTION:g} m'
    if not (math.isfinite(origin_x) and math.isfinite(origin_y)):
        return 'origin', f'origin ({origin_x:g}, {origin_y:g}) is not finite'
    corners = (origin_x, origin_y, origin_x + width * resolution, origin_y + height * resolution)
    reach = max(abs(c) for c in corners) / resolution
    if not reach < MAX_CELL_REACH:
        return 'extent', (f'{width} x {height} cells of {resolution:g} m at origin ({origin_x:g}, {origin_y:g}) reach '
                          f'{reach:.3g} cells from the frame\'s origin, more than 2**40: coordinates that far '
                          'cannot tell its cells apart')
    return None


def from_float32(value: float) -> float:
    """The shortest decimal a float32 field stands for (0.10000000149 -> 0.1): messages carry
    resolutions and ranges as float32, maps and configs are written in decimals."""
    return float(str(np.float32(value)))


def compose(pose: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """World pose of sensors: robot pose(s) (..., 3) composed with every mount pose (S, 3).

    Returns (..., S, 3) of (x, y, yaw). The simulator and the mapper both go through
    :func:`compose_pairs`, so they get bitwise the same numbers.
    """
    pose = np.asarray(pose, dtype=float)[..., None, :]
    mount = np.asarray(mount, dtype=float)
    return compose_pairs(*np.broadcast_arrays(pose, mount))


def compose_pairs(pose: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """Elementwise composition of robot poses (..., 3) with mount poses of the same shape."""
    c = np.cos(pose[..., 2])
    s = np.sin(pose[..., 2])
    x = pose[..., 0] + c * mount[..., 0] - s * mount[..., 1]
    y = pose[..., 1] + s * mount[..., 0] + c * mount[..., 1]
    yaw = pose[..., 2] + mount[..., 2]
    return np.stack([x, y, yaw], axis=-1)


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw about +z."""
    return (0.0, 0.0, float(np.sin(yaw / 2.0)), float(np.cos(yaw / 2.0)))


def pose_2d(pose) -> tuple[float, float, float]:
    """(x, y, yaw) of a geometry_msgs/Pose-like object (rclpy or rosbags message)."""
    p, o = pose.position, pose.orientation
    return float(p.x), float(p.y), quaternion_to_yaw(o.x, o.y, o.z, o.w)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about +z) of a quaternion; roll and pitch are ignored.

    A quaternion that is not of unit length is normalised first; a zero or non-finite one has
    no rotation to give: NaN (callers refuse the pose)."""
    n2 = x * x + y * y + z * z + w * w
    if not (np.isfinite(n2) and n2 > 1e-12):
        return float('nan')
    if abs(n2 - 1.0) > 1e-9:
        s = 1.0 / np.sqrt(n2)
        x, y, z, w = x * s, y * s, z * s, w * s
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def quaternions_to_yaw(q: np.ndarray) -> np.ndarray:
    """:func:`quaternion_to_yaw` of each row (x, y, z, w) of ``q`` (n, 4), bitwise the same."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    n2 = x * x + y * y + z * z + w * w
    with np.errstate(invalid='ignore', divide='ignore'):
        far = np.abs(n2 - 1.0) > 1e-9            # normalised first, as one at a time
        s = 1.0 / np.sqrt(n2)
        x, y, z, w = (np.where(far, v * s, v) for v in (x, y, z, w))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.where(np.isfinite(n2) & (n2 > 1e-12), yaw, np.nan)
