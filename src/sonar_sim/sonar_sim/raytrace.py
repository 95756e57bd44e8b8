"""Sonar echoes by ray tracing on an occupancy grid (compiled with numba, cached on disk).

Two echo models:
- ``axis`` (the paper's): the distance along the beam's central axis to the first occupied cell,
  by exact grid traversal (Amanatides & Woo), i.e. to the point where the ray enters that cell.
- ``cone``: the nearest return anywhere within the beam, like a real sonar's first echo: the
  smallest distance from the sensor to an occupied cell that overlaps the cone (cell-accurate: a
  cell overlaps when its circumscribed circle meets the cone's angular span).
No echo within ``max_range`` gives +inf (REP-117). Cells outside the grid are free space.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sonar_fusion_common.beam_bounds import annulus_bounds
from sonar_fusion_common.geometry import GridGeometry

ECHO_MODELS = ('axis', 'cone')


@njit(cache=True)
def _trace_axis(occ, ox, oy, res, x0, y0, theta, max_range):
    rows, cols = occ.shape
    dx = math.cos(theta)
    dy = math.sin(theta)
    gx = (x0 - ox) / res
    gy = (y0 - oy) / res
    ix = int(math.floor(gx))
    iy = int(math.floor(gy))
    if 0 <= ix < cols and 0 <= iy < rows and occ[iy, ix]:
        return 0.0
    if dx > 0.0:
        step_x = 1
        t_max_x = (ix + 1 - gx) / dx * res
        t_delta_x = res / dx
    elif dx < 0.0:
        step_x = -1
        t_max_x = (gx - ix) / -dx * res
        t_delta_x = res / -dx
    else:
        step_x = 0
        t_max_x = math.inf
        t_delta_x = math.inf
    if dy > 0.0:
        step_y = 1
        t_max_y = (iy + 1 - gy) / dy * res
        t_delta_y = res / dy
    elif dy < 0.0:
        step_y = -1
        t_max_y = (gy - iy) / -dy * res
        t_delta_y = res / -dy
    else:
        step_y = 0
        t_max_y = math.inf
        t_delta_y = math.inf
    while True:
        if t_max_x < t_max_y:
            t = t_max_x
            ix += step_x
            t_max_x += t_delta_x
        else:
            t = t_max_y
            iy += step_y
            t_max_y += t_delta_y
        if t > max_range:
            return math.inf
        if ix < 0 or ix >= cols or iy < 0 or iy >= rows:
            # outside the grid there is nothing to echo; stop once the ray cannot come back
            if (ix < 0 and step_x <= 0) or (ix >= cols and step_x >= 0) or \
               (iy < 0 and step_y <= 0) or (iy >= rows and step_y >= 0):
                return math.inf
            continue
        if occ[iy, ix]:
            return t



@njit(cache=True)
def sector_bounds(x0, y0, theta, half_fov, reach):
    """Axis-aligned bounding box (xmin, xmax, ymin, ymax) of a circular sector (apex included)."""
    return annulus_bounds(x0, y0, theta, half_fov, 0.0, reach)


@njit(cache=True)
def _trace_cone(occ, ox, oy, res, x0, y0, theta, half_fov, max_range):
    best = _trace_axis(occ, ox, oy, res, x0, y0, theta, max_range)
    if best == 0.0:
        return 0.0
    reach = best if best < max_range else max_range
    rows, cols = occ.shape
    half_diag = res * 0.7071067811865476
    xmin, xmax, ymin, ymax = sector_bounds(x0, y0, theta, half_fov, reach)
    c0 = max(0, int(math.floor((xmin - res - ox) / res)))
    c1 = min(cols - 1, int(math.floor((xmax + res - ox) / res)))
    r0 = max(0, int(math.floor((ymin - res - oy) / res)))
    r1 = min(rows - 1, int(math.floor((ymax + res - oy) / res)))
    for iy in range(r0, r1 + 1):
        cy0 = oy + iy * res
        for ix in range(c0, c1 + 1):
            if not occ[iy, ix]:
                continue
            cx0 = ox + ix * res
            # nearest point of the cell square to the sensor
            nx = min(max(x0, cx0), cx0 + res)
            ny = min(max(y0, cy0), cy0 + res)
            d = math.hypot(nx - x0, ny - y0)
            if d >= best or d > max_range:
                continue
            ccx = cx0 + 0.5 * res - x0
            ccy = cy0 + 0.5 * res - y0
            dc = math.hypot(ccx, ccy)
            if dc <= half_diag:
                best = d
                continue
            off = math.atan2(ccy, ccx) - theta
            off = (off + math.pi) % (2.0 * math.pi) - math.pi
            if abs(off) <= half_fov + math.asin(half_diag / dc):
                best = d
    return best


@njit(cache=True)
def _trace_many(occ, ox, oy, res, x, y, theta, half_fov, max_range, cone):
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        if cone:
            out[i] = _trace_cone(occ, ox, oy, res, x[i], y[i], theta[i], half_fov[i], max_range[i])
        else:
            out[i] = _trace_axis(occ, ox, oy, res, x[i], y[i], theta[i], max_range[i])
    return out


def trace(occupied: np.ndarray, geometry: GridGeometry, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
          max_range: np.ndarray | float, fov: np.ndarray | float = math.pi / 6.0,
          echo_model: str = 'axis') -> np.ndarray:
    """Echo distance (m) of each beam from (x, y) along ``theta``; +inf when nothing within max_range."""
    if echo_model not in ECHO_MODELS:
        raise ValueError(f'echo_model must be one of {", ".join(ECHO_MODELS)}, got "{echo_model}"')
    x = np.ascontiguousarray(x, dtype=np.float64).ravel()
    n = x.shape[0]
    y = np.ascontiguousarray(y, dtype=np.float64).ravel()
    theta = np.ascontiguousarray(theta, dtype=np.float64).ravel()
    max_range = np.ascontiguousarray(np.broadcast_to(max_range, (n,)), dtype=np.float64)
    half_fov = np.ascontiguousarray(np.broadcast_to(fov, (n,)), dtype=np.float64) / 2.0
    occ = np.ascontiguousarray(occupied, dtype=np.bool_)
    return _trace_many(occ, float(geometry.origin_x), float(geometry.origin_y), float(geometry.resolution),
                       x, y, theta, half_fov, max_range, echo_model == 'cone')
