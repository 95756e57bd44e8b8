"""A robot's evidence as tiles, for sending over DDS (no ROS here: :mod:`.nodes.evidence_out` and
:mod:`.nodes.merger_node` put these into sonar_fusion_msgs/EvidenceTiles).

The evidence is what :func:`.merge.fold` makes of ``grid.evidence_layers()``, without the
products that folding sets to 1 (:func:`wire_layers`: fuzzy E, O; Dombi T_E, T_O; Bayes L + log Q;
Dempster-Shafer the three log commonalities), plus the readings' count and the footprint visits.
A tile is ``size`` x ``size`` cells of a lattice whose origin stays put while the grid grows in
chunks, so a tile keeps its indices. Tiles carry absolute values: a receiver that applies a tile
holds the sender's state of those cells, whatever it missed before (a full state repairs a gap).

Changed tiles are found by comparing the grid with the copy last sent, one vectorised pass per
layer (:func:`changed_tiles`); a full state is every tile that differs from the untouched state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sonar_fusion_common.geometry import GridGeometry

from .merge import Evidence, MergeError, fold, initial_state
from .rules import RULES

_ALIGN = 1e-6


def wire_layers(rule: str) -> int:
    """How many evidence layers a cell of ``rule`` sends (the folded sums, not the products)."""
    return {'fuzzy_max': 2, 'fuzzy_dombi': 2, 'bayes': 1, 'dempster_shafer': 3}[rule]


@dataclass
class Snapshot:
    """A grid's evidence as sent: ``state`` (wire layers, row, col), ``count``, ``visits``."""

    rule: str
    dombi_lambda: float
    geometry: GridGeometry
    state: np.ndarray
    count: np.ndarray
    visits: np.ndarray

    @classmethod
    def of_grid(cls, grid) -> Snapshot:
        """A copy of a FusionGrid's evidence through its public API (the grid is not changed)."""
        rule = grid.rule
        state = fold(rule, grid.evidence_layers(copy=False))[:wire_layers(rule)]
        lam = float(grid.lam) if rule == 'fuzzy_dombi' else 0.0
        return cls(rule, lam, grid.geometry, state, np.array(grid.count, dtype=np.int32),
                   np.array(grid.visits, dtype=np.int32))

    @classmethod
    def empty(cls, rule: str, dombi_lambda: float, geometry: GridGeometry) -> Snapshot:
        """The evidence of a grid no reading has touched."""
        state = initial_state(rule, geometry.shape)[:wire_layers(rule)]
        zeros = np.zeros(geometry.shape, dtype=np.int32)
        return cls(rule, dombi_lambda, geometry, state, zeros, zeros.copy())

    def embedded(self, geometry: GridGeometry) -> Snapshot:
        """This evidence on another grid of the same lattice (cells outside it dropped, new cells
        untouched); MergeError if the cells do not line up."""
        if geometry == self.geometry:
            return self
        out = Snapshot.empty(self.rule, self.dombi_lambda, geometry)
        dr, dc = cell_offset(self.geometry, geometry.origin_x, geometry.origin_y, 'a grown grid')
        # self's cell (r, c) is the new grid's cell (r - dr, c - dc)
        h, w = self.geometry.shape
        r0, r1 = max(0, -dr), min(geometry.height, h - dr)
        c0, c1 = max(0, -dc), min(geometry.width, w - dc)
        if r1 > r0 and c1 > c0:
            src = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            out.state[:, r0:r1, c0:c1] = self.state[(slice(None), *src)]
            out.count[r0:r1, c0:c1] = self.count[src]
            out.visits[r0:r1, c0:c1] = self.visits[src]
        return out

    def evidence(self, source: str) -> Evidence:
        """As merge.py's Evidence (the products of 1 put back)."""
        state = fold(self.rule, self.state) if self.rule == 'dempster_shafer' else self.state
        if self.rule == 'bayes':
            state = np.concatenate([self.state, np.ones_like(self.state)])
        return Evidence(self.rule, self.geometry, state, self.count, self.visits,
                        self.dombi_lambda if self.rule == 'fuzzy_dombi' else 1.0, source)


def cell_offset(geometry: GridGeometry, x: float, y: float, what: str) -> tuple[int, int]:
    """(row, col) of the point (x, y) in cells from the grid's origin; MergeError unless it lies
    on the grid's lattice."""
    res = geometry.resolution
    fx, fy = (x - geometry.origin_x) / res, (y - geometry.origin_y) / res
    dc, dr = round(fx), round(fy)
    if abs(fx - dc) > _ALIGN or abs(fy - dr) > _ALIGN:
        raise MergeError(f'{what}: ({x:.9g}, {y:.9g}) is not on the lattice of the grid at '
                         f'({geometry.origin_x:.9g}, {geometry.origin_y:.9g}) with {res} m cells')
    return dr, dc


@dataclass(frozen=True)
class TileLayout:
    """Tiles of ``size`` cells over ``geometry``, on the lattice whose origin is ``lattice``."""

    geometry: GridGeometry
    lattice: tuple[float, float]
    size: int

    def first(self) -> tuple[int, int]:
        """(row, col) lattice offset, in cells, of the grid's cell (0, 0)."""
        g = self.geometry
        dr, dc = cell_offset(g, *self.lattice, 'the tile lattice')
        return -dr, -dc

    def tile_range(self) -> tuple[int, int, int, int]:
        """(first tile row, first tile col, tile rows, tile cols) covering the grid."""
        r0, c0 = self.first()
        t = self.size
        tr0, tc0 = r0 // t, c0 // t
        tr1, tc1 = (r0 + self.geometry.height - 1) // t, (c0 + self.geometry.width - 1) // t
        return tr0, tc0, tr1 - tr0 + 1, tc1 - tc0 + 1

    def block(self, tr: int, tc: int) -> tuple[slice, slice]:
        """The grid's rows and columns of tile (tr, tc), clipped to the grid."""
        r0, c0 = self.first()
        t = self.size
        g = self.geometry
        rows = slice(max(0, tr * t - r0), min(g.height, (tr + 1) * t - r0))
        cols = slice(max(0, tc * t - c0), min(g.width, (tc + 1) * t - c0))
        return rows, cols

    def tiles_where(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tile rows, tile cols) of every tile holding a true cell of the (row, col) mask."""
        tr0, tc0, nr, nc = self.tile_range()
        r0, c0 = self.first()
        t = self.size
        padded = np.zeros((nr * t, nc * t), dtype=bool)
        pr, pc = r0 - tr0 * t, c0 - tc0 * t
        padded[pr:pr + cells.shape[0], pc:pc + cells.shape[1]] = cells
        hit = padded.reshape(nr, t, nc, t).any(axis=(1, 3))
        rows, cols = np.nonzero(hit)
        return (rows + tr0).astype(np.int32), (cols + tc0).astype(np.int32)


def differs(new: Snapshot, old: Snapshot) -> np.ndarray:
    """The cells (row, col) where two snapshots of one geometry differ in any layer (bitwise: -0.0
    and 0.0 differ, NaNs compare by their bits)."""
    mask = (new.count != old.count) | (new.visits != old.visits)
    for k in range(new.state.shape[0]):
        mask |= new.state[k].view(np.int64) != old.state[k].view(np.int64)
    return mask


def changed_tiles(layout: TileLayout, new: Snapshot, old: Snapshot) -> tuple[np.ndarray, np.ndarray]:
    """The tiles where ``new`` differs from ``old`` (both on ``layout.geometry``)."""
    return layout.tiles_where(differs(new, old))


def pack(layout: TileLayout, snap: Snapshot, rows: np.ndarray, cols: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(state, count, visits) of the tiles, flat: per tile its layers' blocks, then the next tile."""
    states, counts, visits = [], [], []
    for tr, tc in zip(rows.tolist(), cols.tolist(), strict=True):
        r, c = layout.block(tr, tc)
        states.append(snap.state[:, r, c].ravel())
        counts.append(snap.count[r, c].ravel())
        visits.append(snap.visits[r, c].ravel())
    if not states:
        return np.zeros(0), np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int32)
    return np.concatenate(states), np.concatenate(counts), np.concatenate(visits)


def cells_of(layout: TileLayout, rows: np.ndarray, cols: np.ndarray) -> int:
    """How many of the grid's cells the tiles cover (a tile off the grid covers none)."""
    total = 0
    for tr, tc in zip(rows.tolist(), cols.tolist(), strict=True):
        r, c = layout.block(tr, tc)
        total += max(0, r.stop - r.start) * max(0, c.stop - c.start)
    return total


def unpack_into(layout: TileLayout, snap: Snapshot, rows: np.ndarray, cols: np.ndarray, state: np.ndarray,
                count: np.ndarray, visits: np.ndarray) -> int:
    """Write packed tiles into ``snap`` (on ``layout.geometry``); the number of cells written.
    MergeError if the arrays do not hold exactly those tiles."""
    layers = snap.state.shape[0]
    if len(rows) != len(cols):
        raise MergeError(f'{len(rows)} tile rows but {len(cols)} tile columns')
    sizes = []
    for tr, tc in zip(rows.tolist(), cols.tolist(), strict=True):
        r, c = layout.block(tr, tc)
        if r.stop <= r.start or c.stop <= c.start:
            raise MergeError(f'tile ({tr}, {tc}) lies outside the grid')
        sizes.append((r, c, (r.stop - r.start) * (c.stop - c.start)))
    cells = sum(n for _, _, n in sizes)
    if state.size != cells * layers or count.size != cells or visits.size != cells:
        raise MergeError(f'the tiles hold {cells} cells of {layers} layers, the message {state.size} state values, '
                         f'{count.size} counts and {visits.size} visits')
    at = 0
    for r, c, n in sizes:
        h, w = r.stop - r.start, c.stop - c.start
        snap.state[:, r, c] = state[at * layers:(at + n) * layers].reshape(layers, h, w)
        snap.count[r, c] = count[at:at + n].reshape(h, w)
        snap.visits[r, c] = visits[at:at + n].reshape(h, w)
        at += n
    return cells


def check_rule(rule: str, layers: int) -> None:
    """MergeError unless ``rule`` is a rule and ``layers`` its wire layers."""
    if rule not in RULES:
        raise MergeError(f'unknown rule "{rule}" (rules: {", ".join(RULES)})')
    if layers != wire_layers(rule):
        raise MergeError(f'{layers} evidence layers for {rule}, which has {wire_layers(rule)}')
