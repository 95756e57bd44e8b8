"""``max_cells`` as the cells a map holds: the tiles (:mod:`.tiles`) readings may write.

A grid takes memory only in the tiles its readings reach, so its box may be far larger than what
it holds (a campus log's map is a third empty). The budget keeps the tiles held at most
``max_cells`` (rounded up to whole tiles of TILE_CELLS): before a batch is fused, each reading's
cone, or a footprint's capsule, is laid on the tiles (every tile within the cone's half-width plus
two cells of its axis: a superset of the cells the kernels write), and the tiles not yet held are
granted in reading order; a reading whose new tiles would pass the budget is refused whole. So
the order of readings alone decides, never the threads, and the tiles written are always among
those granted.

While the grid's whole box fits the budget nothing is laid (every reading fits); the tiles held
are read from the grid itself when it first does not, and again after every change of the grid's
arrays (a growth, a reset, a checkpoint, a rule switch), so tiles granted but never written are
given back to the budget then.
"""
from __future__ import annotations

import math
import weakref

import numpy as np
from numba import njit

from .tiles import TILE, TILE_CELLS, tile_counts, used_tiles

MARGIN_CELLS = 2.0      # cells added to each cone's half-width: the kernels' own bounds, rounding


@njit(cache=True)
def _clip(x0, y0, x1, y1, lo_x, lo_y, hi_x, hi_y):
    """The part (t0, t1) of the segment inside the box (Liang-Barsky); t0 > t1 if none."""
    t0, t1 = 0.0, 1.0
    dx, dy = x1 - x0, y1 - y0
    for p, q in ((-dx, x0 - lo_x), (dx, hi_x - x0), (-dy, y0 - lo_y), (dy, hi_y - y0)):
        if p == 0.0:
            if q < 0.0:
                return 1.0, 0.0
        else:
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
    return t0, t1


@njit(cache=True)
def grant(x0, y0, x1, y1, width, origin_x, origin_y, res, rows, cols, held, n_held, max_tiles, admit):
    """Grant tiles to each capsule (segment (x0, y0)-(x1, y1), half-width ``width``) in order:
    ``admit[i]`` True if its new tiles fit (then ``held`` has them), False if it is refused.
    ``held``: a flag per tile (tile row * tile columns + tile column) of a grid of ``rows`` x
    ``cols`` cells at ``origin`` and ``res``. Returns the tiles held after."""
    tile_m = TILE * res
    trows, tcols = -(-rows // TILE), -(-cols // TILE)
    step = tile_m / 4.0
    stamp = np.full(trows * tcols, -1, np.int64)
    new = np.empty(trows * tcols, np.int64)
    hi_x, hi_y = origin_x + cols * res, origin_y + rows * res
    for i in range(len(x0)):
        count = 0
        if not (math.isfinite(x0[i]) and math.isfinite(y0[i]) and math.isfinite(x1[i]) and math.isfinite(y1[i])
                and math.isfinite(width[i])):
            admit[i] = False                # not laid, so not fused (LiveMapper's poses are finite)
            continue
        w = width[i] + step / 2.0
        t0, t1 = _clip(x0[i], y0[i], x1[i], y1[i], origin_x - w, origin_y - w, hi_x + w, hi_y + w)
        if t0 <= t1:
            ax, ay = x0[i] + t0 * (x1[i] - x0[i]), y0[i] + t0 * (y1[i] - y0[i])
            bx, by = x0[i] + t1 * (x1[i] - x0[i]), y0[i] + t1 * (y1[i] - y0[i])
            n = int(math.ceil(math.hypot(bx - ax, by - ay) / step)) + 1
            if w > 8.0 * tile_m:            # a wide cone: one square about the middle holds it all
                w += math.hypot(bx - ax, by - ay) / 2.0
                ax, ay = bx, by = (ax + bx) / 2.0, (ay + by) / 2.0
                n = 1
            for k in range(n):
                f = k / (n - 1) if n > 1 else 0.0
                px, py = ax + f * (bx - ax), ay + f * (by - ay)
                c0 = max(0, int(math.floor((px - w - origin_x) / tile_m)))
                c1 = min(tcols - 1, int(math.floor((px + w - origin_x) / tile_m)))
                r0 = max(0, int(math.floor((py - w - origin_y) / tile_m)))
                r1 = min(trows - 1, int(math.floor((py + w - origin_y) / tile_m)))
                for tr in range(r0, r1 + 1):
                    for tc in range(c0, c1 + 1):
                        t = tr * tcols + tc
                        if not held[t] and stamp[t] != i:
                            stamp[t] = i
                            new[count] = t
                            count += 1
        if n_held + count <= max_tiles:
            for k in range(count):
                held[new[k]] = True
            n_held += count
            admit[i] = True
        else:
            admit[i] = False
    return n_held


def tiles_for(max_cells: int) -> int:
    """The tiles ``max_cells`` cells round up to."""
    return max(1, -(-int(max_cells) // TILE_CELLS))


class TileBudget:
    """The tiles a grid may hold (``max_cells`` of cells, in whole tiles) and those it holds."""

    def __init__(self, max_cells: int):
        self.max_cells = int(max_cells)
        self.max_tiles = tiles_for(max_cells)
        self._held: np.ndarray | None = None      # a flag per tile of the grid's arrays below
        self._n_held = 0
        self._arrays: tuple[weakref.ref, ...] = ()

    def admit(self, grid, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray,
              width: np.ndarray) -> np.ndarray:
        """Which capsules (segment, half-width; m, in the map frame) ``grid`` may fuse: those whose
        tiles are held or fit the budget, granted in order."""
        g = grid.geometry
        trows, tcols = tile_counts(g.shape)
        if trows * tcols <= self.max_tiles or not len(x0):
            self._arrays = ()           # the whole box fits: nothing to count (read afresh when it does not)
            return np.ones(len(x0), dtype=bool)
        if not self._current(grid):
            used = used_tiles(grid._tcount, grid._tvisits)
            self._held = np.zeros(trows * tcols, dtype=np.bool_)
            self._held[used] = True
            self._n_held = len(used)
            self._arrays = (weakref.ref(grid._tcount), weakref.ref(grid._tvisits))
        assert self._held is not None
        admit = np.zeros(len(x0), dtype=np.bool_)
        width = np.asarray(width, dtype=np.float64) + MARGIN_CELLS * g.resolution
        self._n_held = int(grant(*(np.ascontiguousarray(a, dtype=np.float64) for a in (x0, y0, x1, y1, width)),
                                 g.origin_x, g.origin_y, g.resolution, g.height, g.width, self._held,
                                 self._n_held, self.max_tiles, admit))  # type: ignore[call-arg]
        return admit

    def _current(self, grid) -> bool:
        """True if the held flags are those of the grid's present arrays."""
        return len(self._arrays) == 2 and self._arrays[0]() is grid._tcount and self._arrays[1]() is grid._tvisits


def capsules(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, half: np.ndarray, far: np.ndarray,
             limit: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The capsules (x0, y0, x1, y1, half-width) holding cones of half-angle ``half`` reaching
    ``far`` from (x, y) along ``yaw``; reaches are cut to ``limit`` (beyond the grid anyway)."""
    far = np.minimum(np.where(np.isnan(far), 0.0, far), limit)     # inf: to the limit
    wide = half >= np.pi / 2                      # a cone wider than a half-plane: a disc
    along = np.where(wide, 0.0, far)
    width = np.where(wide, far, far * np.sin(np.minimum(half, np.pi / 2)))
    return x, y, x + along * np.cos(yaw), y + along * np.sin(yaw), width
