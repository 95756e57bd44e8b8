"""Where beams reach and how large the grid must be: cone bounds, the cell lattice, growth.

A grid whose origin lies on its resolution's lattice (origin = integer * resolution) is described
by integer cell offsets; cell centres are computed from global lattice indices, so a grid grown
in chunks and a grid pre-sized to the same extent hold bitwise the same evidence.
"""
from __future__ import annotations

import math

import numpy as np

from sonar_fusion_common.geometry import GridGeometry

CHUNK_CELLS = 64               # a growing grid's edges sit on multiples of this many cells
DEFAULT_MAX_CELLS = 16_000_000  # cells a map holds (tiles reached): 400 m square at 0.1 m, 0.5-1 GB of state
DEFAULT_MAX_EXTENT_CELLS = 64_000_000  # cells of a map's box: 800 m square at 0.1 m (a 64 MB OccupancyGrid)


def cone_bounds(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, half_fov: np.ndarray,
                reach: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Axis-aligned boxes (xmin, xmax, ymin, ymax) of circular sectors (apex at x, y), vectorised."""
    a0, a1 = yaw - half_fov, yaw + half_fov
    xs = np.stack([x, x + reach * np.cos(a0), x + reach * np.cos(a1)])
    ys = np.stack([y, y + reach * np.sin(a0), y + reach * np.sin(a1)])
    xmin, xmax, ymin, ymax = xs.min(0), xs.max(0), ys.min(0), ys.max(0)
    # the arc's extreme points where it crosses the axes' directions
    for q, (arr, sign, along) in enumerate(((xmax, 1, x), (ymax, 1, y), (xmin, -1, x), (ymin, -1, y))):
        off = np.abs(np.remainder(q * np.pi / 2 - yaw + np.pi, 2 * np.pi) - np.pi)
        hit = off <= half_fov
        arr[hit] = along[hit] + sign * reach[hit]
    return xmin, xmax, ymin, ymax


def lattice(geometry: GridGeometry) -> tuple[float, float, int, int]:
    """(anchor_x, anchor_y, col0, row0): cell (row, col) has its centre at
    anchor + (global index + 0.5) * resolution, global index = local index + col0 / row0.

    A grid whose origin is on the lattice has anchor (0, 0); any other grid is its own anchor.
    """
    res = geometry.resolution
    kx, ky = round(geometry.origin_x / res), round(geometry.origin_y / res)
    if abs(kx * res - geometry.origin_x) <= 1e-9 * res and abs(ky * res - geometry.origin_y) <= 1e-9 * res \
            and abs(kx) < 2**40 and abs(ky) < 2**40:
        return 0.0, 0.0, int(kx), int(ky)
    return float(geometry.origin_x), float(geometry.origin_y), 0, 0


def snap_to_lattice(geometry: GridGeometry) -> GridGeometry:
    """The same grid with its origin moved down-left onto the lattice (width/height grown to still
    cover the old extent); unchanged if it is on the lattice already."""
    if lattice(geometry)[:2] == (0.0, 0.0):
        return geometry
    res = geometry.resolution
    kx = math.floor(geometry.origin_x / res)
    ky = math.floor(geometry.origin_y / res)
    x1 = geometry.origin_x + geometry.width * res
    y1 = geometry.origin_y + geometry.height * res
    return GridGeometry(width=math.ceil(x1 / res) - kx, height=math.ceil(y1 / res) - ky, resolution=res,
                        origin_x=kx * res, origin_y=ky * res)


def grown(geometry: GridGeometry, xmin: float, xmax: float, ymin: float, ymax: float,
          chunk: int = CHUNK_CELLS) -> GridGeometry:
    """The smallest chunk-aligned lattice grid that holds ``geometry`` and the box; ``geometry``
    itself if the box's cell centres already lie inside it (the grid must be on the lattice)."""
    _, _, col0, row0 = lattice(geometry)
    res = geometry.resolution
    # global indices of the cells whose centres the box may hold
    c_lo, c_hi = math.ceil(xmin / res - 0.5), math.floor(xmax / res - 0.5)
    r_lo, r_hi = math.ceil(ymin / res - 0.5), math.floor(ymax / res - 0.5)
    c1, r1 = col0 + geometry.width - 1, row0 + geometry.height - 1
    if c_lo >= col0 and c_hi <= c1 and r_lo >= row0 and r_hi <= r1:
        return geometry
    new_c0 = col0 if c_lo >= col0 else chunk * math.floor(c_lo / chunk)
    new_r0 = row0 if r_lo >= row0 else chunk * math.floor(r_lo / chunk)
    new_c1 = c1 if c_hi <= c1 else chunk * math.ceil((c_hi + 1) / chunk) - 1
    new_r1 = r1 if r_hi <= r1 else chunk * math.ceil((r_hi + 1) / chunk) - 1
    return GridGeometry(width=new_c1 - new_c0 + 1, height=new_r1 - new_r0 + 1, resolution=res,
                        origin_x=new_c0 * res, origin_y=new_r0 * res)


def can_grow(geometry: GridGeometry, xmin: float, xmax: float, ymin: float, ymax: float, max_cells: int) -> bool:
    """True if the grid :func:`grown` to hold the box has at most ``max_cells`` cells; a box of
    any size (1e308 m, inf, NaN) is answered without overflow (False where it cannot fit)."""
    res = geometry.resolution
    box = (xmin, xmax, ymin, ymax)
    if not all(math.isfinite(v) for v in box):
        return False
    x0, y0 = min(xmin, geometry.origin_x), min(ymin, geometry.origin_y)
    x1 = max(xmax, geometry.origin_x + geometry.width * res)
    y1 = max(ymax, geometry.origin_y + geometry.height * res)
    # a float estimate first (chunk rounding adds at most a chunk a side): no integer from a huge box
    with np.errstate(over='ignore'):
        estimate = (float(x1 - x0) / res + 2 * CHUNK_CELLS + 2) * (float(y1 - y0) / res + 2 * CHUNK_CELLS + 2)
    if not math.isfinite(estimate) or estimate > 4.0 * max_cells + 1e6 or max(abs(x0), abs(x1), abs(y0), abs(y1)) \
            / res >= 2**40:
        return False
    return cells(grown(geometry, *box)) <= max_cells


def can_grow_each(geometry: GridGeometry, xmin: np.ndarray, xmax: np.ndarray, ymin: np.ndarray, ymax: np.ndarray,
                  max_cells: int) -> np.ndarray:
    """:func:`can_grow` for many boxes at once (vectorised; the same answers)."""
    res = geometry.resolution
    _, _, col0, row0 = lattice(geometry)
    box = np.stack([np.asarray(v, dtype=np.float64) for v in (xmin, xmax, ymin, ymax)])
    ok = np.isfinite(box).all(axis=0) & (np.abs(box) / res < 2**40).all(axis=0)
    if lattice(geometry)[:2] != (0.0, 0.0):
        return np.array([can_grow(geometry, float(b[0]), float(b[1]), float(b[2]), float(b[3]), max_cells)
                         for b in box.T], dtype=bool)
    safe = np.where(ok, box, 0.0)
    c_lo, c_hi = np.ceil(safe[0] / res - 0.5), np.floor(safe[1] / res - 0.5)
    r_lo, r_hi = np.ceil(safe[2] / res - 0.5), np.floor(safe[3] / res - 0.5)
    c1, r1 = col0 + geometry.width - 1, row0 + geometry.height - 1
    chunk = CHUNK_CELLS
    new_c0 = np.where(c_lo >= col0, col0, chunk * np.floor(c_lo / chunk))
    new_r0 = np.where(r_lo >= row0, row0, chunk * np.floor(r_lo / chunk))
    new_c1 = np.where(c_hi <= c1, c1, chunk * np.ceil((c_hi + 1) / chunk) - 1)
    new_r1 = np.where(r_hi <= r1, r1, chunk * np.ceil((r_hi + 1) / chunk) - 1)
    inside = (c_lo >= col0) & (c_hi <= c1) & (r_lo >= row0) & (r_hi <= r1)
    size = np.where(inside, float(cells(geometry)), (new_c1 - new_c0 + 1) * (new_r1 - new_r0 + 1))
    return ok & (size <= max_cells)


def offset_in(inner: GridGeometry, outer: GridGeometry) -> tuple[int, int]:
    """(rows, cols) offset of lattice grid ``inner``'s cell (0, 0) inside lattice grid ``outer``."""
    _, _, ci, ri = lattice(inner)
    _, _, co, ro = lattice(outer)
    return ri - ro, ci - co


def cells(geometry: GridGeometry) -> int:
    """Number of cells."""
    return geometry.width * geometry.height


def window(values: np.ndarray, geometry: GridGeometry, target: GridGeometry, fill=-1) -> np.ndarray:
    """``values`` of ``geometry`` seen through ``target``: the cells both grids share copied,
    the rest ``fill``. Both grids must have one resolution and cells on one lattice (ValueError)."""
    res = geometry.resolution
    if abs(target.resolution - res) > 1e-12 * res:
        raise ValueError(f'resolutions differ ({geometry.resolution} m and {target.resolution} m)')
    fx, fy = (target.origin_x - geometry.origin_x) / res, (target.origin_y - geometry.origin_y) / res
    dc, dr = round(fx), round(fy)
    if abs(fx - dc) > 1e-6 or abs(fy - dr) > 1e-6:
        raise ValueError('the grids\' cells are not aligned (origins differ by a fraction of a cell)')
    out = np.full(values.shape[:-2] + target.shape, fill, dtype=values.dtype)
    r0, r1 = max(0, -dr), min(target.height, geometry.height - dr)
    c0, c1 = max(0, -dc), min(target.width, geometry.width - dc)
    if r1 > r0 and c1 > c0:
        out[..., r0:r1, c0:c1] = values[..., r0 + dr:r1 + dr, c0 + dc:c1 + dc]
    return out
