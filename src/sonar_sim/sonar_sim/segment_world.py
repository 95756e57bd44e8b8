"""Worlds of wall segments and exact ray casts against them (vectorised numpy).

A world is an (M, 4) float array of segments (x0, y0, x1, y1) in metres: zero-thickness walls,
what a planar laser sees of a building's faces. Used for long synthetic laser logs, where a
grid world would be too large (a campus at 0.1 m) and a grid trace not exact.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: rays cast against the segments at a time (bounds the (rays, segments) temporaries)
CHUNK_PAIRS = 1_000_000


def wall(x0: float, y0: float, x1: float, y1: float, openings: Sequence[tuple[float, float]] = ()) -> np.ndarray:
    """(k, 4) segments of a straight wall from (x0, y0) to (x1, y1) with ``openings`` cut out:
    (start, end) distances along the wall (doorways, windows, gaps)."""
    length = float(np.hypot(x1 - x0, y1 - y0))
    if length <= 0.0:
        raise ValueError('a wall needs two distinct end points')
    cuts = sorted((max(0.0, a), min(length, b)) for a, b in openings)
    pieces, at = [], 0.0
    for a, b in cuts:
        if not a < b:
            raise ValueError(f'opening ({a}, {b}) is empty or outside the wall')
        if a > at:
            pieces.append((at, a))
        at = max(at, b)
    if at < length:
        pieces.append((at, length))
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    return np.array([(x0 + ux * a, y0 + uy * a, x0 + ux * b, y0 + uy * b) for a, b in pieces],
                    dtype=float).reshape(-1, 4)


def rectangle(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """(4, 4) the closed outline of an axis-aligned rectangle."""
    return np.array([(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)], dtype=float)


def cast(segments: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray, max_range: float) -> np.ndarray:
    """Distance along each ray (x, y, theta) to the nearest segment, +inf if none within
    ``max_range``. A ray grazing a segment's end point hits it; a ray along a segment does not."""
    return cast_index(segments, x, y, theta, max_range)[0]


def cast_index(segments: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
               max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """(distance, index of the segment hit) of each ray, as :func:`cast`; the index is -1 where
    nothing is within ``max_range``."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    x, y, theta = (np.asarray(v, dtype=float).ravel() for v in (x, y, theta))
    out = np.full(x.shape, np.inf)
    which = np.full(x.shape, -1, dtype=np.int64)
    if len(seg) == 0 or len(x) == 0:
        return out, which
    ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    lo_x, hi_x = np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2])
    lo_y, hi_y = np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])
    # rays in chunks, sorted so that a chunk's origins lie close together; each chunk only meets the
    # segments whose bounding boxes come within max_range of the chunk's origins
    order = np.lexsort((y, x))
    step = max(1, CHUNK_PAIRS // len(seg))
    for start in range(0, len(order), step):
        idx = order[start:start + step]
        px, py = x[idx], y[idx]
        near = ((lo_x <= px.max() + max_range) & (hi_x >= px.min() - max_range) &
                (lo_y <= py.max() + max_range) & (hi_y >= py.min() - max_range))
        if not near.any():
            continue
        dx, dy = np.cos(theta[idx])[:, None], np.sin(theta[idx])[:, None]
        sx, sy = ex[near][None, :], ey[near][None, :]
        ax, ay = seg[near, 0][None, :] - px[:, None], seg[near, 1][None, :] - py[:, None]
        denom = dx * sy - dy * sx
        with np.errstate(divide='ignore', invalid='ignore'):
            t = (ax * sy - ay * sx) / denom
            u = (ax * dy - ay * dx) / denom
        t = np.where((denom != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0), t, np.inf)
        arg = t.argmin(axis=1)
        best = t[np.arange(len(idx)), arg]
        hit = best <= max_range
        out[idx] = np.where(hit, best, np.inf)
        which[idx] = np.where(hit, np.flatnonzero(near)[arg], -1)
    return out, which
