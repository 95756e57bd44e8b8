"""The growing grid: how far readings reach, and growing an ``auto`` map to hold them.

``auto`` grows the grid in whole chunks whenever a reading's cone (or a footprint) reaches
beyond it, every cell's evidence kept exactly and the origin on the resolution's lattice, its box
up to ``max_extent_cells``; ``fixed`` keeps the grid. While the grid is still empty and everything
misses it, it moves to where the readings are (poses may be in any frame, UTM coordinates say).
Within the box, the cells held (the tiles reached) stay within ``max_cells`` (:mod:`.tile_budget`).
"""
from __future__ import annotations

import math

import numpy as np

from sonar_fusion_common.extent import (
    CHUNK_CELLS,
    DEFAULT_MAX_EXTENT_CELLS,
    can_grow,
    can_grow_each,
    cone_bounds,
    grown,
)
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Kind, Readings

from .counters import Counters
from .grids import FusionGrid
from .sensor_model import SonarModel
from .tile_budget import TileBudget, capsules

EXTENTS = ('auto', 'fixed')


def reach(readings: Readings, kinds: np.ndarray, model: SonarModel) -> np.ndarray:
    """How far each reading's cone reaches (0 for readings that change no cell)."""
    echo = kinds == Kind.ECHO
    clears = (kinds == Kind.NO_ECHO) & model.clear_on_max_reading
    with np.errstate(invalid='ignore'):
        return np.where(echo, readings.range + model.delta_r, np.where(clears, readings.max_range, 0.0))


def misses(g: GridGeometry, xmin, xmax, ymin, ymax) -> np.ndarray:
    """Which boxes lie wholly off the grid."""
    return (xmax < g.origin_x) | (ymax < g.origin_y) | (xmin > g.origin_x + g.width * g.resolution) | \
        (ymin > g.origin_y + g.height * g.resolution)


class Growth:
    """The extent policy of one map (``auto`` or ``fixed``, its box up to ``max_extent_cells``)
    and the budget of the cells it holds (``max_cells``)."""

    def __init__(self, extent: str, max_cells: int, max_extent_cells: int = DEFAULT_MAX_EXTENT_CELLS):
        if extent not in EXTENTS:
            raise ValueError(f'map_extent must be one of {", ".join(EXTENTS)}, got "{extent}"')
        self.extent = extent
        self.budget = TileBudget(max_cells)
        self.max_extent_cells = int(max_extent_cells)
        self.limit_reached = False          # max_extent_cells stopped the growth at least once
        self.budget_reached = False         # max_cells refused a reading at least once

    @property
    def max_cells(self) -> int:
        """The most cells the map holds (in whole tiles)."""
        return self.budget.max_cells

    def fit(self, grid: FusionGrid, readings: Readings, kinds: np.ndarray, model: SonarModel,
            counters: Counters) -> tuple[np.ndarray, np.ndarray]:
        """Grow the grid to hold the batch's cones, count the readings whose cones still reach
        off the map (``clipped``); returns which readings change evidence (a cone to fuse that
        meets the map) and which are refused: their cones need more tiles than ``max_cells``
        leaves (not to be fused, counted ``over_max_cells``)."""
        far = reach(readings, kinds, model)
        use = far > 0
        changes = use.copy()
        refused = np.zeros(len(use), dtype=bool)
        if not use.any():
            return changes, refused
        res = grid.geometry.resolution
        half = 0.0 * far[use] if model.ray else readings.fov[use] / 2.0 * model.fov_scale     # a ray: no cone
        xmin, xmax, ymin, ymax = cone_bounds(readings.x[use], readings.y[use], readings.yaw[use], half, far[use])
        # one cell of margin: the kernel's own bounds may differ from these in the last bit
        xmin, xmax, ymin, ymax = xmin - res, xmax + res, ymin - res, ymax + res
        inside = self.make_room(grid, xmin, xmax, ymin, ymax, counters)
        off = misses(grid.geometry, xmin, xmax, ymin, ymax)
        used = np.flatnonzero(use)
        fits = np.ones(len(used), dtype=bool)
        fits[~off] = self.admit(grid, readings.x[used[~off]], readings.y[used[~off]], readings.yaw[used[~off]],
                                half[~off], far[used[~off]])
        refused[used[~fits]] = True
        changes[used[off | ~fits]] = False
        counters.clipped += int((~inside & ~off & fits).sum())
        counters.over_max_cells += int((~fits).sum())
        return changes, refused

    def admit(self, grid: FusionGrid, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, half: np.ndarray,
              far: np.ndarray) -> np.ndarray:
        """Which cones (apex, direction, half-angle, reach) fit the budget of ``max_cells``,
        granted in order."""
        g = grid.geometry
        cx, cy = g.origin_x + g.width * g.resolution / 2, g.origin_y + g.height * g.resolution / 2
        limit = np.hypot(x - cx, y - cy) + math.hypot(g.width, g.height) * g.resolution
        x0, y0, x1, y1, width = capsules(x, y, yaw, half, far, limit)
        return self.admit_capsules(grid, x0, y0, x1, y1, width)

    def admit_capsules(self, grid: FusionGrid, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray,
                       width: np.ndarray | float) -> np.ndarray:
        """Which capsules (segments and half-widths, e.g. a footprint's sweeps) fit the budget of
        ``max_cells``, granted in order."""
        fits = self.budget.admit(grid, x0, y0, x1, y1, np.broadcast_to(width, np.shape(x0)))
        if not fits.all():
            self.budget_reached = True
        return fits

    def make_room(self, grid: FusionGrid, xmin: np.ndarray, xmax: np.ndarray, ymin: np.ndarray, ymax: np.ndarray,
                  counters: Counters) -> np.ndarray:
        """Grow the grid (``auto``) to hold the boxes; which boxes lie wholly on it then. A box
        that alone would need more than max_extent_cells (or is not finite) is never grown for."""
        g = grid.geometry
        res = g.resolution
        # (empty() reads every cell's count: asked only when every box misses the grid)
        if self.extent == 'auto' and misses(g, xmin, xmax, ymin, ymax).all() and grid.empty():
            finite = np.isfinite(xmin) & np.isfinite(ymin) & (np.abs(xmin) / res < 2**40) & \
                (np.abs(ymin) / res < 2**40)
            if finite.any():
                c0 = CHUNK_CELLS * math.floor(float(np.min(xmin[finite])) / res / CHUNK_CELLS)
                r0 = CHUNK_CELLS * math.floor(float(np.min(ymin[finite])) / res / CHUNK_CELLS)
                grid.move(GridGeometry(width=g.width, height=g.height, resolution=res, origin_x=c0 * res,
                                       origin_y=r0 * res))
                g = grid.geometry
        inside = (xmin >= g.origin_x) & (ymin >= g.origin_y) & (xmax <= g.origin_x + g.width * res) & \
            (ymax <= g.origin_y + g.height * res)
        if inside.all() or self.extent != 'auto':
            return inside
        out = np.flatnonzero(~inside)
        fits = out[can_grow_each(g, xmin[out], xmax[out], ymin[out], ymax[out], self.max_extent_cells)]
        if len(fits):
            box = (float(xmin[fits].min()), float(xmax[fits].max()), float(ymin[fits].min()), float(ymax[fits].max()))
            if can_grow(g, *box, self.max_extent_cells):
                grid.grow(grown(g, *box))
                counters.grown += 1
                inside[fits] = True
        if not inside.all():
            self.limit_reached = True
        return inside
