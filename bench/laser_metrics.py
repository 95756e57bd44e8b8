"""Yardsticks for laser maps (issue 22): a plain log-odds ray-casting reference mapper and the
metrics the issue uses, computed from a log's own end points.

- wall cells: cells hit by the end points of at least 3 scans;
- walls kept: the fraction of wall cells a map marks occupied (value >= 65 of 0..100);
- precision: the fraction of a map's occupied cells within 0.15 m of some end point;
- path free: the fraction of the cells within 0.12 m of the driven path that a map marks free
  (0 <= value <= 25; unknown is not free);
- map size in cells and metres.

Maps are OccupancyGrid values (int, -1 unknown) with a :class:`GridGeometry`: a saved map read by
``sonar_fusion_common.mapio.load_map`` (trinary: 100, 0, -1) keeps exactly the two thresholds.

The reference (:func:`reference_map`) is octomap's scan insertion, without clamping: per scan, a
cell holding an end point gets +0.85 once, every other cell a beam passes gets -0.4 once; beams
are cut at 30 m, and a no-return (+inf) or a return beyond 30 m clears out to 30 m (to the
scanner's range_max if nearer). Cells are
walked by an exact grid traversal (Amanatides & Woo) compiled with numba.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from sonar_fusion_common.geometry import GridGeometry

OCCUPIED, FREE = 65, 25          # OccupancyGrid thresholds (map_server's 0.65 and 0.25)
HIT, MISS, CUT = 0.85, -0.4, 30.0
WALL_SCANS = 3
NEAR_END = 0.15                  # m, precision's radius
NEAR_PATH = 0.12                 # m, the driven path's radius
MAX_GAP = 1.0                    # m, poses farther apart than this are not joined into a path


def end_points(sensor_poses: np.ndarray, angles: np.ndarray, ranges: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, scan) of every finite return of scans ``ranges`` (N, B) taken at ``sensor_poses``
    (N, 3) with beam ``angles`` (B,) in the sensor frame."""
    ranges = np.asarray(ranges, dtype=np.float64)
    scan, beam = np.nonzero(np.isfinite(ranges) & (ranges > 0))
    r = ranges[scan, beam]
    th = sensor_poses[scan, 2] + angles[beam]
    return sensor_poses[scan, 0] + r * np.cos(th), sensor_poses[scan, 1] + r * np.sin(th), scan


def wall_cells(geometry: GridGeometry, x: np.ndarray, y: np.ndarray, scan: np.ndarray,
               min_scans: int = WALL_SCANS) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) on ``geometry``'s lattice (they may lie outside the grid) of the cells that
    end points of at least ``min_scans`` different scans fall in."""
    row, col = geometry.world_to_cell(x, y)
    cells = np.unique(np.stack([row, col, np.asarray(scan, dtype=np.int64)], axis=1), axis=0)
    rc, counts = np.unique(cells[:, :2], axis=0, return_counts=True)
    rc = rc[counts >= min_scans]
    return rc[:, 0], rc[:, 1]


def _values_at(data: np.ndarray, geometry: GridGeometry, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The map's values at (rows, cols), -1 outside it."""
    inside = geometry.contains(rows, cols)
    out = np.full(len(rows), -1, dtype=np.int16)
    out[inside] = data[rows[inside], cols[inside]]
    return out


def walls_kept(data: np.ndarray, geometry: GridGeometry, rows: np.ndarray, cols: np.ndarray) -> float:
    """Fraction of the wall cells (rows, cols) the map marks occupied (outside the map: not)."""
    if not len(rows):
        return math.nan
    return float((_values_at(data, geometry, rows, cols) >= OCCUPIED).mean())


def precision(data: np.ndarray, geometry: GridGeometry, x: np.ndarray, y: np.ndarray,
              radius: float = NEAR_END) -> float:
    """Fraction of the map's occupied cells whose centre lies within ``radius`` of an end point."""
    rows, cols = np.nonzero(np.asarray(data) >= OCCUPIED)
    if not len(rows):
        return math.nan
    cx, cy = geometry.cell_center(rows, cols)
    tree = cKDTree(np.column_stack([x, y]))
    dist, _ = tree.query(np.column_stack([cx, cy]), distance_upper_bound=radius * (1 + 1e-9))
    return float(np.isfinite(dist).mean())


def path_cells(geometry: GridGeometry, path_xy: np.ndarray, radius: float = NEAR_PATH, step: float = 0.02,
               max_gap: float = MAX_GAP) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cells whose centres lie within ``radius`` of the polyline ``path_xy``
    (K, 2), on ``geometry``'s lattice (they may lie outside the grid). Consecutive poses more than
    ``max_gap`` apart are not joined (the simulator's sensing points are not a drive)."""
    path_xy = np.asarray(path_xy, dtype=float)
    seg = np.diff(path_xy, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    n = np.maximum(1, np.ceil(length / step)).astype(np.int64)
    n[length > max_gap] = 1
    k = np.repeat(np.arange(len(seg)), n)
    w = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    pts = np.vstack([path_xy[k] + w[:, None] * seg[k], path_xy[-1:]])
    reach = int(math.ceil(radius / geometry.resolution)) + 1
    r0, c0 = geometry.world_to_cell(pts[:, 0], pts[:, 1])
    found = []
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            r, c = r0 + dr, c0 + dc
            cx, cy = geometry.cell_center(r, c)
            near = (cx - pts[:, 0]) ** 2 + (cy - pts[:, 1]) ** 2 <= radius * radius
            found.append(np.stack([r[near], c[near]], axis=1))
    rc = np.unique(np.vstack(found), axis=0)
    return rc[:, 0], rc[:, 1]


def path_free(data: np.ndarray, geometry: GridGeometry, path_xy: np.ndarray, radius: float = NEAR_PATH) -> float:
    """Fraction of the cells within ``radius`` of the driven path that the map marks free."""
    rows, cols = path_cells(geometry, path_xy, radius)
    v = _values_at(data, geometry, rows, cols)
    return float(((v >= 0) & (v <= FREE)).mean())


@dataclass(frozen=True)
class Score:
    """One map measured against a log."""

    width: int
    height: int
    resolution: float
    walls_kept: float
    precision: float
    path_free: float
    occupied: int

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        return self.width * self.resolution, self.height * self.resolution


def score(data: np.ndarray, geometry: GridGeometry, sensor_poses: np.ndarray, angles: np.ndarray,
          ranges: np.ndarray, path_xy: np.ndarray) -> Score:
    """Every metric of one map against the log's end points and driven path."""
    x, y, scan = end_points(sensor_poses, angles, ranges)
    rows, cols = wall_cells(geometry, x, y, scan)
    return Score(geometry.width, geometry.height, geometry.resolution, walls_kept(data, geometry, rows, cols),
                 precision(data, geometry, x, y), path_free(data, geometry, path_xy),
                 int((np.asarray(data) >= OCCUPIED).sum()))


# -- the reference mapper ----------------------------------------------------------------------
@njit(cache=True)
def _insert(L, hit_tag, miss_tag, ox, oy, res, sx, sy, sth, angles, ranges, cut, hit, miss):
    rows, cols = L.shape
    for k in range(ranges.shape[0]):
        tag = k + 1
        for j in range(ranges.shape[1]):            # end points first: a scan's hit beats its misses
            r = ranges[k, j]
            if not (0.0 < r <= cut):
                continue
            th = sth[k] + angles[j]
            ix = int(math.floor((sx[k] + r * math.cos(th) - ox) / res))
            iy = int(math.floor((sy[k] + r * math.sin(th) - oy) / res))
            if 0 <= ix < cols and 0 <= iy < rows and hit_tag[iy, ix] != tag:
                hit_tag[iy, ix] = tag
                L[iy, ix] += hit
        for j in range(ranges.shape[1]):
            r = ranges[k, j]
            if not r > 0.0:                           # NaN, -inf, 0: nothing known along the beam
                continue
            returned = r <= cut
            length = r if returned else cut
            th = sth[k] + angles[j]
            gx0 = (sx[k] - ox) / res
            gy0 = (sy[k] - oy) / res
            gx1 = gx0 + length * math.cos(th) / res
            gy1 = gy0 + length * math.sin(th) / res
            ix, iy = int(math.floor(gx0)), int(math.floor(gy0))
            jx, jy = int(math.floor(gx1)), int(math.floor(gy1))
            dx, dy = gx1 - gx0, gy1 - gy0
            step_x = 1 if dx > 0 else -1
            step_y = 1 if dy > 0 else -1
            t_dx = abs(1.0 / dx) if dx != 0.0 else math.inf
            t_dy = abs(1.0 / dy) if dy != 0.0 else math.inf
            t_x = ((ix + 1 - gx0) if dx > 0 else (gx0 - ix)) * t_dx if dx != 0.0 else math.inf
            t_y = ((iy + 1 - gy0) if dy > 0 else (gy0 - iy)) * t_dy if dy != 0.0 else math.inf
            n = abs(jx - ix) + abs(jy - iy)
            for s in range(n + 1):
                if s == n and returned:               # the end point's cell: hit above
                    break
                if 0 <= ix < cols and 0 <= iy < rows and hit_tag[iy, ix] != tag and miss_tag[iy, ix] != tag:
                    miss_tag[iy, ix] = tag
                    L[iy, ix] += miss
                if s == n:
                    break
                if ix == jx:                              # one axis done: the other steps, so the walk
                    iy += step_y                          # ends exactly in the end point's cell
                    t_y += t_dy
                elif iy == jy or t_x < t_y:
                    ix += step_x
                    t_x += t_dx
                else:
                    iy += step_y
                    t_y += t_dy


def reference_map(sensor_poses: np.ndarray, angles: np.ndarray, ranges: np.ndarray, resolution: float = 0.1,
                  hit: float = HIT, miss: float = MISS, cut: float = CUT,
                  range_max: float = math.inf) -> tuple[np.ndarray, GridGeometry]:
    """(values int8 0..100 / -1, geometry) of the reference map of scans ``ranges`` (N, B) taken
    at ``sensor_poses`` (N, 3) by a scanner of ``range_max`` (a no-return clears to the nearer of
    it and ``cut``: it says nothing beyond the scanner's reach); the grid covers every sensor
    position +- ``cut``, on the lattice of ``resolution`` through (0, 0)."""
    cut = min(float(cut), float(range_max))
    sensor_poses = np.asarray(sensor_poses, dtype=np.float64)
    lo = np.floor((sensor_poses[:, :2].min(axis=0) - cut) / resolution) - 1
    hi = np.ceil((sensor_poses[:, :2].max(axis=0) + cut) / resolution) + 1
    geometry = GridGeometry(width=int(hi[0] - lo[0]), height=int(hi[1] - lo[1]), resolution=resolution,
                            origin_x=float(lo[0] * resolution), origin_y=float(lo[1] * resolution))
    L = np.zeros(geometry.shape, dtype=np.float32)
    hit_tag = np.zeros(geometry.shape, dtype=np.int32)
    miss_tag = np.zeros(geometry.shape, dtype=np.int32)
    _insert(L, hit_tag, miss_tag, geometry.origin_x, geometry.origin_y, resolution,
            np.ascontiguousarray(sensor_poses[:, 0]), np.ascontiguousarray(sensor_poses[:, 1]),
            np.ascontiguousarray(sensor_poses[:, 2]), np.ascontiguousarray(angles, dtype=np.float64),
            np.ascontiguousarray(ranges, dtype=np.float64), float(cut), float(hit), float(miss))
    values = np.rint(100.0 / (1.0 + np.exp(-L.astype(np.float64)))).astype(np.int8)
    values[(hit_tag == 0) & (miss_tag == 0)] = -1
    return values, geometry
