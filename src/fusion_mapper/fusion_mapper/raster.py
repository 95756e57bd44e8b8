"""Rasterising cones, compiled: which cells of the grid a beam can cover.

Per beam, a box of local rows and columns (:func:`beam_geometry`, from sums of angles: two
trigonometric calls a reading); per line of the box (a row, or a column for a box taller than
wide), the span of cells the cone can cover (:func:`line_bounds`, a superset: every listed cell is
tested exactly afterwards), widened by a margin far beyond the rounding and clipped to the box
(:func:`columns`). The lattice (``ox``, ``oy``, ``res``, ``col0``, ``row0``, ``rows``, ``cols``:
kernel.Lattice) puts cell (row, col) at (col0 + col + 0.5) res + ox, (row0 + row + 0.5) res + oy.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sonar_fusion_common.beam_bounds import edge_bounds

from .evidence import LANES, SMALL_ATAN_LIMIT, free_limits
from .tiles import along_index

SPAN_LIMIT = math.radians(80.0)     # cones up to 160 degrees get per-row spans, wider ones whole rows
_SPAN_MARGIN = 1e-3                 # cells added each side of a span: far beyond its rounding error
_BOX_MARGIN = 1e-3                  # the same for a beam's box (its corners from sums of angles)


@njit(cache=True, inline='always')
def _index_range(lo, hi, origin, inv_res, first, size):
    """Local indices (k0, k1) of the cells (global first + k, centres origin + (index + 0.5) res)
    whose centres may lie in [lo, hi]: widened by _BOX_MARGIN cells, clipped to the grid in
    floating point first (no integer overflow), k1 < k0 when none."""
    f0 = min(max((lo - origin) * inv_res - 0.5 - _BOX_MARGIN, first - 1.0), first + float(size))
    f1 = min(max((hi - origin) * inv_res - 0.5 + _BOX_MARGIN, first - 1.0), first + float(size))
    return max(int(math.ceil(f0)) - first, 0), min(int(math.floor(f1)) - first, size - 1)


@njit(cache=True, inline='always')
def edge_directions(c, s, ch, sh):
    """(cos, sin) of yaw - hf and of yaw + hf from those of the yaw (c, s) and of hf (ch, sh)."""
    return c * ch + s * sh, s * ch - c * sh, c * ch - s * sh, s * ch + c * sh


@njit(cache=True, inline='always')
def _cone_boxes(lattice, sx, sy, yaw, c, s, ch, sh, half_fov, inner, reach, boxes, j):
    """Local (r0, r1, c0, c1) of the cells whose centres may lie in the whole beam into
    boxes[j, 0:4] and, when ``inner`` >= 0, of its part beyond ``inner`` into boxes[j, 4:8], from
    the cosine and sine of the yaw (c, s) and of the half-angle (ch, sh): the edges' directions by
    sums of angles (no trigonometric call; the margins cover their rounding), the box itself by
    :func:`~sonar_fusion_common.beam_bounds.edge_bounds`."""
    ca0, sa0, ca1, sa1 = edge_directions(c, s, ch, sh)
    a0 = yaw - half_fov
    a1 = yaw + half_fov
    inv_res = 1.0 / lattice.res
    for part in range(2):
        r_in = 0.0 if part == 0 else inner
        if r_in < 0.0:
            break
        xmin, xmax, ymin, ymax = edge_bounds(sx, sy, ca0, sa0, ca1, sa1, a0, a1, r_in, reach)
        for axis in range(2):       # rows (y), then columns (x)
            b = 4 * part + 2 * axis
            boxes[j, b], boxes[j, b + 1] = _index_range(
                ymin if axis == 0 else xmin, ymax if axis == 0 else xmax, lattice.oy if axis == 0 else lattice.ox,
                inv_res, lattice.row0 if axis == 0 else lattice.col0, lattice.rows if axis == 0 else lattice.cols)


@njit(cache=True, nogil=True)
def beam_geometry(batch, lattice, dr, geom, boxes, j0, j1):
    """For beams j0 <= j < j1 of ``batch`` (kernel.Batch): ``geom[j, 0:4]`` (cos and sin of the
    yaw, tan of the half-angle for the series and for the spans) and ``boxes[j]`` (local r0, r1,
    c0, c1 of the beam's box, then of its occupied band's; -1 where there is none)."""
    half_fov = batch.half_fov
    # the half-angle's functions, computed once for the batch's first (usually the only) half-angle
    hf_first = half_fov[0] if half_fov.shape[0] else 0.0
    tan_small, tan_first = math.tan(min(hf_first, SMALL_ATAN_LIMIT)), math.tan(hf_first)
    cos_first, sin_first = math.cos(hf_first), math.sin(hf_first)
    for j in range(j0, j1):
        hf = half_fov[j]
        same = hf == hf_first
        tan_hf = tan_small if same else math.tan(min(hf, SMALL_ATAN_LIMIT))
        yaw = batch.yaw[j]
        c = math.cos(yaw)
        s = math.sin(yaw)
        geom[j, 0] = c
        geom[j, 1] = s
        geom[j, 2] = tan_hf
        geom[j, 3] = tan_hf if hf <= SMALL_ATAN_LIMIT else \
            ((tan_first if same else math.tan(hf)) if hf < SPAN_LIMIT else -1.0)
        rj = batch.r[j]
        reach = rj + dr if batch.echo[j] else rj
        inner = (rj - dr if rj - dr > 0.0 else 0.0) if batch.echo[j] else -1.0
        _cone_boxes(lattice, batch.x[j], batch.y[j], yaw, c, s, cos_first if same else math.cos(hf),
                    sin_first if same else math.sin(hf), hf, inner, reach, boxes, j)


@njit(cache=True, inline='always')
def line_coefficients(c, s, t):
    """Per-beam constants of :func:`line_bounds` for a cone along (c, s) of half-angle atan(t):
    the ratios that turn a line's offset into its bounds (NaN where a denominator is 0)."""
    k1 = s + t * c
    k2 = s - t * c
    return (-s / c if c != 0.0 else math.nan, (c - t * s) / k1 if k1 != 0.0 else math.nan,
            (c + t * s) / k2 if k2 != 0.0 else math.nan)


@njit(cache=True, inline='always')
def line_bounds(v, c, s, t, p, reach2):
    """The offsets u along a line at offset v across it (u: x, v: y for a row) that a cone along
    (c, s) of half-angle atan(t) and squared reach reach2 can cover: along = u c + v s > 0,
    |across| <= along t, u^2 + v^2 <= reach2; ``p``: line_coefficients(c, s, t). Returns
    (lo, hi), lo > hi when none; t < 0: no angular limit (cones wider than 160 degrees). A
    column is the same with (c, s) swapped. The bounds are only used widened (columns()), so
    products with the ratios serve as well as the quotients."""
    half2 = reach2 - v * v
    if half2 < 0.0:
        return 1.0, -1.0
    half = math.sqrt(half2)
    lo = -half
    hi = half
    if t < 0.0:
        return lo, hi
    # along > 0:  u c > -v s
    if c > 0.0:
        lo = max(lo, v * p[0])
    elif c < 0.0:
        hi = min(hi, v * p[0])
    elif v * s <= 0.0:
        return 1.0, -1.0
    # across - along t <= 0:  u (s + t c) >= v (c - t s)
    k = s + t * c
    if k > 0.0:
        lo = max(lo, v * p[1])
    elif k < 0.0:
        hi = min(hi, v * p[1])
    elif v * (c - t * s) > 0.0:
        return 1.0, -1.0
    # -across - along t <= 0:  u (s - t c) <= v (c + t s)
    k = s - t * c
    if k > 0.0:
        hi = min(hi, v * p[2])
    elif k < 0.0:
        lo = max(lo, v * p[2])
    elif v * (c + t * s) < 0.0:
        return 1.0, -1.0
    return lo, hi


@njit(cache=True, inline='always')
def columns(lo, hi, bx, gx, inv_res, n):
    """Local indices (k0, k1) of the cells whose centres' offsets u = (gx + k) / inv_res + bx lie in
    [lo, hi], widened by _SPAN_MARGIN cells each side (they cover the product's rounding) and
    clipped to [0, n - 1]; k1 < k0 when none."""
    if lo > hi:
        return 0, -1
    f0 = min(max((lo - bx) * inv_res - gx - _SPAN_MARGIN, -1.0), float(n))
    f1 = min(max((hi - bx) * inv_res - gx + _SPAN_MARGIN, -1.0), float(n))
    return max(int(math.ceil(f0)), 0), min(int(math.floor(f1)), n - 1)


@njit(cache=True, inline='always')
def spans(v, c, s, t, p, reach2, inner2):
    """The one or two (lo, hi) pieces of a line in the cone; the second, with an inner radius
    (MARK passes), is what lies beyond the chord nearer than it."""
    lo, hi = line_bounds(v, c, s, t, p, reach2)
    if inner2 > v * v and lo <= hi:
        cut = math.sqrt(inner2 - v * v)
        return lo, min(hi, -cut), max(lo, cut), hi
    return lo, hi, 1.0, -1.0


@njit(cache=True, inline='always')
def lane_offsets(dx, dy, cell, at, base, along, tcols, g0, res, offset, v, by_rows):
    """Offsets from the sensor (dx, dy) and tiled position of LANES cells of a line from list
    position ``at`` on: cell q at (g0 + q) res + offset along the line, v across it, at
    :func:`~.tiles.along_index` (base, along + q)."""
    for q in range(np.uint64(LANES)):
        u = (g0 + q) * res + offset
        dx[at + q] = u if by_rows else v
        dy[at + q] = v if by_rows else u
        cell[at + q] = along_index(base, along + np.int64(q), tcols, by_rows)


def new_geometry(batch, dr: float) -> tuple[np.ndarray, np.ndarray]:
    """``geom`` (n, 6) with the model's square-root-free limits in columns 4, 5
    (:func:`~.evidence.free_limits`), and ``boxes`` (n, 8, all -1), for :func:`beam_geometry` to
    fill."""
    n = batch.x.shape[0]
    geom = np.empty((n, 6))
    geom[:, 4], geom[:, 5] = free_limits(batch.r, batch.echo, dr)
    return geom, np.full((n, 8), -1, dtype=np.int64)
