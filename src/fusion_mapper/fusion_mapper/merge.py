"""Exact merging of evidence grids: several robots' grids of one rule become one grid.

Every rule's state is a per-cell reduction that is commutative and associative (:mod:`.grids`),
so grids that fused disjoint sets of readings combine into the grid that fused them all:

- fuzzy_max:       E, O                 max                      (bitwise)
- fuzzy_dombi:     T_E, T_O             sum                      (to rounding: the sums' order)
- bayes:           L + log Q            sum, pending product Q folded first (to rounding)
- dempster_shafer: a, b, c (+ log Q's)  sum, pending products folded first (to rounding)
- count, visits:   sum                  (bitwise)

The merged state has its pending products folded (Q = 1), which the kernel takes as any state:
a merged grid can go on fusing. Rounding is that of adding a handful of doubles per cell: the
maps agree to about 1e-15 in P (tests: 1e-12).

Where exactness needs care: within one scan the kernel's neighbour-safe pass (and the laser's
"each cell once per scan") looks at all of the scan's readings at once, so readings must be
split between grids by whole scans, as robots do (a scan is one robot's). The grids must share
the rule, the Dombi lambda, the resolution and the lattice (cells that line up); anything else
is refused with :class:`MergeError`. Grids of different extents are merged on the union of
their extents (cells a grid does not cover hold its rule's initial state).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sonar_fusion_common.errors import SonarFusionError
from sonar_fusion_common.geometry import GridGeometry

from .grids import LAYERS, FusionGrid, make_grid
from .rules import RULES
from .sensor_model import SonarModel
from .updates import BAYES, DEMPSTER_SHAFER, FUZZY_MAX

_ALIGN = 1e-6          # origins must differ by whole cells to this fraction of a cell


class MergeError(SonarFusionError, ValueError):
    """Evidence that cannot be merged exactly (another rule, lambda, resolution or lattice)."""


@dataclass
class Evidence:
    """One grid's evidence in its rule's folded form (pending products 1), on ``geometry``.

    ``state`` has the grid's layers (:data:`.grids.LAYERS`): fuzzy E, O; Dombi T_E, T_O; Bayes
    L, Q = 1; Dempster-Shafer a, b, c, and three products of 1. ``source`` names it in errors."""

    rule: str
    geometry: GridGeometry
    state: np.ndarray
    count: np.ndarray
    visits: np.ndarray
    dombi_lambda: float = 1.0
    source: str = 'grid'

    def __post_init__(self) -> None:
        """MergeError for an unknown rule or arrays that do not fit the rule and geometry."""
        if self.rule not in RULES:
            raise MergeError(f'{self.source}: unknown rule "{self.rule}" (rules: {", ".join(RULES)})')
        shape = self.geometry.shape
        layers = LAYERS[RULES.index(self.rule)]
        if self.state.shape != (layers, *shape) or self.count.shape != shape or self.visits.shape != shape:
            raise MergeError(f'{self.source}: arrays do not fit a {self.rule} grid of {shape[1]} x {shape[0]} '
                             f'cells (state {self.state.shape}, count {self.count.shape}, '
                             f'visits {self.visits.shape})')


def fold(rule: str, state: np.ndarray) -> np.ndarray:
    """A grid state with its pending products folded into their sums of logarithms (a new array;
    unchanged copy for the fuzzy rules). Accepts Dempster-Shafer's three folded layers too (what
    :meth:`.grids.FusionGrid.evidence_layers` returns) and pads them with products of 1."""
    rule_id = RULES.index(rule)
    out = np.array(state, dtype=np.float64, copy=True)
    if rule_id == BAYES:
        out[0] += np.log(out[1])
        out[1] = 1.0
    elif rule_id == DEMPSTER_SHAFER:
        if out.shape[0] == 3:
            return np.concatenate([out, np.ones_like(out)])
        with np.errstate(divide='ignore'):
            out[:3] += np.log(out[3:])
        out[3:] = 1.0
    return out


def evidence_of(grid: FusionGrid, source: str = 'grid') -> Evidence:
    """A grid's evidence, folded (the grid is not changed)."""
    return Evidence(grid.rule, grid.geometry, fold(grid.rule, grid._state), grid.count, grid.visits,
                    float(grid.lam), source)


def _offsets(items: Sequence[Evidence]) -> list[tuple[int, int]]:
    """Each item's (row, col) offset from the first one's cell (0, 0); MergeError unless the
    cells line up."""
    first = items[0].geometry
    res = first.resolution
    out = []
    for e in items:
        g = e.geometry
        if g.resolution != res:
            raise MergeError(f'{e.source}: resolution {g.resolution} m, {items[0].source} has {res} m '
                             '(only grids of one resolution merge exactly)')
        fx, fy = (g.origin_x - first.origin_x) / res, (g.origin_y - first.origin_y) / res
        dc, dr = round(fx), round(fy)
        if abs(fx - dc) > _ALIGN or abs(fy - dr) > _ALIGN:
            raise MergeError(f'{e.source}: its cells are not on the lattice of {items[0].source} (origins '
                             f'({g.origin_x:.9g}, {g.origin_y:.9g}) and ({first.origin_x:.9g}, '
                             f'{first.origin_y:.9g}) differ by a fraction of a {res} m cell)')
        out.append((dr, dc))
    return out


def _check_kind(items: Sequence[Evidence]) -> None:
    """MergeError unless every item has the first one's rule (and Dombi lambda)."""
    first = items[0]
    for e in items[1:]:
        if e.rule != first.rule:
            raise MergeError(f'{e.source}: rule {e.rule}, {first.source} is {first.rule} (evidence of different '
                             'rules does not merge: map each robot with one rule)')
        if first.rule == 'fuzzy_dombi' and e.dombi_lambda != first.dombi_lambda:
            raise MergeError(f'{e.source}: dombi_lambda {e.dombi_lambda:g}, {first.source} has '
                             f'{first.dombi_lambda:g} (Dombi sums of different lambdas do not add)')


def union_geometry(items: Sequence[Evidence]) -> tuple[GridGeometry, list[tuple[int, int]]]:
    """The smallest grid holding every item's cells, and each item's (row, col) offset in it.
    Its origin is, on each axis, the origin of an item that reaches farthest down or left (the
    same double, so a lattice grid stays one)."""
    if not items:
        raise MergeError('nothing to merge')
    offsets = _offsets(items)
    r0 = min(dr for dr, _ in offsets)
    c0 = min(dc for _, dc in offsets)
    r1 = max(dr + e.geometry.height for (dr, _), e in zip(offsets, items, strict=True))
    c1 = max(dc + e.geometry.width for (_, dc), e in zip(offsets, items, strict=True))
    left = next(e for (_, dc), e in zip(offsets, items, strict=True) if dc == c0).geometry
    low = next(e for (dr, _), e in zip(offsets, items, strict=True) if dr == r0).geometry
    geometry = GridGeometry(width=c1 - c0, height=r1 - r0, resolution=items[0].geometry.resolution,
                            origin_x=left.origin_x, origin_y=low.origin_y)
    return geometry, [(dr - r0, dc - c0) for dr, dc in offsets]


def initial_state(rule: str, shape: tuple[int, int]) -> np.ndarray:
    """The state of a cell no reading has touched (sums 0, products 1)."""
    rule_id = RULES.index(rule)
    state = np.zeros((LAYERS[rule_id], *shape), dtype=np.float64)
    ones = {BAYES: slice(1, 2), DEMPSTER_SHAFER: slice(3, 6)}.get(rule_id)
    if ones is not None:
        state[ones] = 1.0
    return state


def merge(items: Sequence[Evidence]) -> Evidence:
    """The evidence of one grid that fused every reading the items' grids fused (MergeError if
    they cannot merge exactly). The items are not changed."""
    if not items:
        raise MergeError('nothing to merge')
    _check_kind(items)
    geometry, offsets = union_geometry(items)
    first = items[0]
    state = initial_state(first.rule, geometry.shape)
    count = np.zeros(geometry.shape, dtype=np.int64)
    visits = np.zeros(geometry.shape, dtype=np.int64)
    take_max = RULES.index(first.rule) == FUZZY_MAX
    for (dr, dc), e in zip(offsets, items, strict=True):
        h, w = e.geometry.shape
        rows, cols = slice(dr, dr + h), slice(dc, dc + w)
        folded = e.state if _folded(e.rule, e.state) else fold(e.rule, e.state)
        target = state[:, rows, cols]
        if take_max:
            np.maximum(target, folded, out=target)
        else:
            sums = _sum_layers(first.rule)
            target[sums] += folded[sums]
        count[rows, cols] += e.count
        visits[rows, cols] += e.visits
    return Evidence(first.rule, geometry, state, _int32(count, 'count'), _int32(visits, 'visits'),
                    first.dombi_lambda, 'merged')


def _folded(rule: str, state: np.ndarray) -> bool:
    """True if a state's pending products are all 1 already (as :class:`Evidence` holds them)."""
    rule_id = RULES.index(rule)
    products = state[1] if rule_id == BAYES else state[3:] if rule_id == DEMPSTER_SHAFER else None
    return products is None or bool((products == 1.0).all())


def _sum_layers(rule: str) -> slice:
    """The layers that add (the products, all 1 once folded, stay 1)."""
    return slice(0, 3) if rule == 'dempster_shafer' else slice(0, 1) if rule == 'bayes' else slice(0, 2)


def _int32(values: np.ndarray, name: str) -> np.ndarray:
    """Counts back to the grids' int32 (MergeError if a sum overflows it)."""
    if values.size and int(values.max()) > np.iinfo(np.int32).max:
        raise MergeError(f'merged {name} exceeds {np.iinfo(np.int32).max} in a cell')
    return values.astype(np.int32)


def to_grid(evidence: Evidence, model: SonarModel | None = None, *, neighbour_safe: bool = True) -> FusionGrid:
    """A grid of the evidence's rule holding it (it can map, checkpoint and go on fusing)."""
    lam = evidence.dombi_lambda if evidence.rule == 'fuzzy_dombi' else 4.0
    if not math.isfinite(lam):
        raise MergeError(f'{evidence.source}: dombi_lambda {lam} is not finite')
    grid = make_grid(evidence.rule, evidence.geometry, model, dombi_lambda=lam, neighbour_safe=neighbour_safe)
    grid.load(evidence.state, evidence.count, evidence.visits)
    return grid


def merge_grids(grids: Sequence[FusionGrid], model: SonarModel | None = None) -> FusionGrid:
    """:func:`merge` of grids, as a grid (the first one's model and neighbour_safe)."""
    if not grids:
        raise MergeError('nothing to merge')
    merged = merge([evidence_of(g, f'grid {i}') for i, g in enumerate(grids)])
    return to_grid(merged, model or grids[0].model, neighbour_safe=grids[0].neighbour_safe)
