"""Footprint clearing: the robot was where its poses say, so the cells under it are free.

Each pose the robot moved to (at least half a cell from the last one used) sweeps a capsule: the
disc of ``radius`` moved along the segment from the last pose used (a disc alone after a step
longer than ``MAX_STEP``, a teleport or a gap). Every cell whose centre lies in the capsule gets
one *visit*, at most one per pose. A visit is evidence m_O = 0, m_E = ``FOOTPRINT_M_E`` of every
rule, kept as a per-cell count beside the readings' evidence (the grids fold it in when they make
the map): n identical readings have a closed form in every rule, so the map does not depend on
the order in which visits and readings arrive, and a map made offline equals the live one.
"""
from __future__ import annotations

import math

import numpy as np

from sonar_fusion_common.geometry import GridGeometry

FOOTPRINT_M_E = 0.9    # a visit's emptiness: as sure as the strongest echo's occupancy (k_O's default)
MAX_STEP = 1.0         # m: a longer step between poses used is not swept (a teleport, a gap)


class FootprintTrail:
    """Which poses sweep a capsule, and from where: one owner (a mapper) per pose stream."""

    def __init__(self, radius: float, min_step: float):
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f'footprint_radius must be a finite number > 0 m, got {radius}')
        self.radius = float(radius)
        self.min_step = float(min_step)
        self._last: tuple[float, float] | None = None

    def reset(self) -> None:
        """Forget the last pose used (time went back, the trail starts again)."""
        self._last = None

    def segments(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(n, 4) x0, y0, x1, y1 of the capsules the poses (in order) sweep; a pose that moved less
        than ``min_step`` from the last one used sweeps none, a step longer than MAX_STEP sweeps
        the disc at the pose alone (x0, y0 = x1, y1)."""
        out = []
        last = self._last
        for px, py in zip(np.asarray(x, dtype=np.float64).tolist(), np.asarray(y, dtype=np.float64).tolist(),
                          strict=True):
            if not (math.isfinite(px) and math.isfinite(py)):
                continue
            if last is None:
                out.append((px, py, px, py))
            else:
                step = math.hypot(px - last[0], py - last[1])
                if step < self.min_step:
                    continue
                out.append((last[0], last[1], px, py) if step <= MAX_STEP else (px, py, px, py))
            last = (px, py)
        self._last = last
        return np.array(out, dtype=np.float64).reshape(-1, 4)

    def boxes(self, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """xmin, xmax, ymin, ymax of each capsule."""
        r = self.radius
        return (np.minimum(segments[:, 0], segments[:, 2]) - r, np.maximum(segments[:, 0], segments[:, 2]) + r,
                np.minimum(segments[:, 1], segments[:, 3]) - r, np.maximum(segments[:, 1], segments[:, 3]) + r)


def capsule_cells(geometry: GridGeometry, segments: np.ndarray, radius: float) -> np.ndarray:
    """Flat indices of the cells whose centres lie within ``radius`` of each segment (n, 4),
    each cell once per segment, cells off the grid left out; all segments at once."""
    if not len(segments):
        return np.zeros(0, dtype=np.int64)
    g = geometry
    res = g.resolution
    x0, y0, x1, y1 = (segments[:, k] for k in range(4))
    c_lo = np.floor((np.minimum(x0, x1) - radius - g.origin_x) / res).astype(np.int64)
    r_lo = np.floor((np.minimum(y0, y1) - radius - g.origin_y) / res).astype(np.int64)
    c_hi = np.floor((np.maximum(x0, x1) + radius - g.origin_x) / res).astype(np.int64)
    r_hi = np.floor((np.maximum(y0, y1) + radius - g.origin_y) / res).astype(np.int64)
    span_c = int((c_hi - c_lo).max()) + 1
    span_r = int((r_hi - r_lo).max()) + 1
    cols = c_lo[:, None, None] + np.arange(span_c)[None, None, :]
    rows = r_lo[:, None, None] + np.arange(span_r)[None, :, None]
    cx = g.origin_x + (cols + 0.5) * res
    cy = g.origin_y + (rows + 0.5) * res
    # distance of each cell centre from its segment
    dx, dy = (x1 - x0)[:, None, None], (y1 - y0)[:, None, None]
    length2 = dx * dx + dy * dy
    with np.errstate(invalid='ignore', divide='ignore'):
        t = np.where(length2 > 0, ((cx - x0[:, None, None]) * dx + (cy - y0[:, None, None]) * dy) / length2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    ex = cx - (x0[:, None, None] + t * dx)
    ey = cy - (y0[:, None, None] + t * dy)
    inside = (ex * ex + ey * ey <= radius * radius) & (rows >= 0) & (rows < g.height) & (cols >= 0) & \
        (cols < g.width) & (rows <= r_hi[:, None, None]) & (cols <= c_hi[:, None, None])
    rows, cols = np.broadcast_arrays(rows, cols)
    return rows[inside] * g.width + cols[inside]
