"""The storage of an evidence grid: its layers, counts, footprint visits and per-batch marks in
tiles (:mod:`.tiles`), memory only where readings reached; read as dense arrays (copies).

:class:`GridStore` is the part of :class:`.grids.FusionGrid` that holds the cells; the rules'
grids say what the layers mean. Every array starts at 0: a rule's product layers (``_ONES``) read
0 as 1 (the kernel's updates and :attr:`GridStore._state` do), the marks' scan ids start at 1.
"""
from __future__ import annotations

import copy
from collections.abc import Iterator
from typing import ClassVar, Self

import numpy as np

from sonar_fusion_common.geometry import GridGeometry

from .tiles import TILE_CELLS, from_flat, regrid, tiled_size, to_dense, used_tiles, write_dense, zeros

_MARK_LIMIT = 2**31 - 1  # scan ids in the marks stay below this
MAP_ROWS = 128      # rows of a map computed at once: the temporaries stay small on a map of any size


class GridStore:
    """The cells of a grid of ``geometry`` (set by the subclass): ``_tstate`` (layers, cells),
    ``_tcount``, ``_tvisits`` and the marks, tiled; a *part* (:meth:`parts`) holds dense rows."""

    geometry: GridGeometry
    _mark_scan: np.ndarray
    _mark_owner: np.ndarray
    _ONES: ClassVar[tuple[int, ...]] = ()   # state layers that are products (start at 1, kept as 0)

    def _new_store(self, layers: int) -> None:
        """Empty storage of ``layers`` state layers for the grid's geometry."""
        size = tiled_size(self.geometry.shape)
        self._tstate = zeros((layers, size), np.float64)
        self._tcount = zeros(size, np.int32)
        self._tvisits = zeros(size, np.int32)     # footprint visits (see .footprint)
        self._band: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # per cell, the scan that last marked it occupied (0: none; scan ids start at 1) and the
        # reading that did (-1: several): a scan's marks matter only within its batch, so 32 bits do
        # (scan ids start again near 2^31)
        self._new_marks()

    def _regrid(self, geometry: GridGeometry, offset: tuple[int, int]) -> None:
        """Move every cell to ``geometry``, the old cell (r, c) at (r, c) + offset: one array at a
        time, only the tiles that hold anything (:func:`.tiles.regrid`); the marks speak only of a
        batch: new ones."""
        old = self.geometry.shape
        self.geometry = geometry
        self._mark_scan = self._mark_owner = None   # type: ignore[assignment]
        for name in ('_tcount', '_tvisits', '_tstate'):
            setattr(self, name, regrid(getattr(self, name), old, geometry.shape, offset))
        self._new_marks()

    def _new_marks(self) -> None:
        size = tiled_size(self.geometry.shape)
        self._mark_scan = zeros(size, np.int32)
        self._mark_owner = zeros(size, np.int32)
        self._scan_base = 1

    @property
    def _state(self) -> np.ndarray:
        """The state layers (layer, row, col), dense: a copy (the products' layers with 1 for 0)."""
        if self._band is not None:
            return self._band[0]
        return self._dense_state(0, self.geometry.height)

    def _dense_state(self, row0: int, row1: int) -> np.ndarray:
        state = to_dense(self._tstate, self.geometry.shape, row0, row1)
        for layer in self._ONES:
            state[layer][state[layer] == 0.0] = 1.0
        return state

    @property
    def count(self) -> np.ndarray:
        """Readings that gave each cell evidence (row, col): a copy."""
        return self._band[1] if self._band is not None else to_dense(self._tcount, self.geometry.shape)

    @property
    def visits(self) -> np.ndarray:
        """Footprint visits of each cell (row, col; :mod:`.footprint`): a copy."""
        return self._band[2] if self._band is not None else to_dense(self._tvisits, self.geometry.shape)

    def load(self, state: np.ndarray | None = None, count: np.ndarray | None = None,
             visits: np.ndarray | None = None) -> None:
        """Replace the state (layer, row, col), the counts and/or the footprint visits (row, col)
        by dense arrays of this grid's shape (a checkpoint, a merge)."""
        shape = self.geometry.shape
        if state is not None:
            state = np.array(state, dtype=np.float64)
            if state.shape != (self._tstate.shape[0], *shape):
                raise ValueError(f'a state of shape {state.shape} is not this grid\'s')
            for layer in self._ONES:
                state[layer][state[layer] == 1.0] = 0.0
            self._tstate = zeros(self._tstate.shape, np.float64)
            write_dense(self._tstate, state)
        for name, value in (('_tcount', count), ('_tvisits', visits)):
            if value is not None:
                if np.shape(value) != shape:
                    raise ValueError(f'{name[2:]} of shape {np.shape(value)} is not this grid\'s {shape}')
                fresh = zeros(getattr(self, name).shape, np.int32)
                write_dense(fresh, np.asarray(value))
                setattr(self, name, fresh)

    def allocated_cells(self) -> int:
        """Cells of the tiles that hold evidence (what the grid's memory follows, :mod:`.tiles`)."""
        return len(used_tiles(self._tcount, self._tvisits)) * TILE_CELLS

    @property
    def state_layers(self) -> int:
        """How many layers the rule's state (:attr:`_state`, a checkpoint's) has."""
        return int(self._tstate.shape[0])

    def release_scratch(self) -> None:
        """Let go of the per-batch marks (8 bytes a cell) until the next batch makes new ones:
        for a grid that is done fusing and is about to be written out."""
        self._mark_scan = self._mark_owner = None   # type: ignore[assignment]

    def _ids_for(self, scans: int) -> None:
        """Make room for ``scans`` new scan ids in the 32-bit marks: near the limit every mark is
        forgotten and ids start at 0 again (exact: a mark speaks only of its own batch)."""
        if self._mark_scan is None:
            self._new_marks()
        elif self._scan_base + scans >= _MARK_LIMIT:
            self._mark_scan = self._mark_owner = None   # type: ignore[assignment]
            self._new_marks()

    def seen(self) -> np.ndarray:
        """True for cells that got evidence from at least one reading or footprint visit."""
        return (self.count > 0) | (self.visits > 0) if self._band is not None else \
            to_dense((self._tcount > 0) | (self._tvisits > 0), self.geometry.shape)

    def empty(self) -> bool:
        """True while no cell holds any evidence."""
        return not (self._tcount.any() or self._tvisits.any())

    def visit(self, cells: np.ndarray) -> None:
        """One footprint visit for each flat cell index (repeats count again): evidence m_O = 0,
        m_E = FOOTPRINT_M_E, folded into the map by :meth:`_free` (see :mod:`.footprint`)."""
        np.add.at(self._tvisits, from_flat(cells, self.geometry.shape), 1)

    def bands(self, which: str) -> Iterator[np.ndarray]:
        """The readings' counts (``'count'``) or footprint visits (``'visits'``), dense, MAP_ROWS
        rows at a time."""
        if self._band is not None:         # a part is its own only band
            yield self._band[{'count': 1, 'visits': 2}[which]]
            return
        tiled = {'count': self._tcount, 'visits': self._tvisits}[which]
        shape = self.geometry.shape
        for r0 in range(0, shape[0], MAP_ROWS):
            yield to_dense(tiled, shape, r0, min(r0 + MAP_ROWS, shape[0]))

    def parts(self) -> Iterator[tuple[int, Self]]:
        """(first row, part) for every MAP_ROWS rows: a part is this grid's rows from there,
        dense, for reading (its map(), seen(), evidence_layers() ...: the grid's rows of them)."""
        if self._band is not None:         # a part is its own only part
            yield 0, self
            return
        shape = self.geometry.shape
        for r0 in range(0, shape[0], MAP_ROWS):
            part = copy.copy(self)
            r1 = min(r0 + MAP_ROWS, shape[0])
            part.geometry = GridGeometry(width=shape[1], height=r1 - r0, resolution=self.geometry.resolution,
                                         origin_x=self.geometry.origin_x,
                                         origin_y=self.geometry.origin_y + r0 * self.geometry.resolution)
            part._band = (self._dense_state(r0, r1), to_dense(self._tcount, shape, r0, r1),
                          to_dense(self._tvisits, shape, r0, r1))
            yield r0, part
