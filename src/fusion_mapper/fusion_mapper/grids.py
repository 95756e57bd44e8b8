"""Evidence grids, one per fusion rule: they fuse batches of readings and return the map.

All four rules are commutative and associative, so each grid keeps its evidence in a form
that composes by a simple per-cell reduction (applied by the compiled :mod:`.kernel`):

- fuzzy_max:       mu_E, mu_O                         E <- max(E, m_E)       (eq. 5, u = max)
- fuzzy_dombi:     T = sum (mu/(1-mu))^lam            mu = T^(1/lam) / (1 + T^(1/lam))  (eq. 6 iterated)
- bayes:           L = sum logit(P2) (as L + log of a pending product of odds ratios)
                                                       P = sigmoid(L)        (eq. 11-12 iterated)
- dempster_shafer: log commonalities a = sum log(1 - m_E'), b = sum log(1 - m_O'),
                   c = sum log m_I' (each as a sum of logarithms plus the log of a pending
                   product of its factors), from which m_O = (e^a - e^c)/(e^a + e^b - e^c),
                   m_E = (e^b - e^c)/(...)                                   (eq. 16-17 iterated)

These are the equations rearranged, not approximations: each equals applying the pairwise rule
reading by reading (tests check it against :mod:`fusion_mapper.rules`), but no state saturates
at 0 or 1 in floating point and nothing drifts out of bounds over thousands of updates.
One guard: a single reading's value of exactly 0 or 1 (possible only with k = 1) is taken as the
nearest double whose logarithm is finite, since eq. 12 and eq. 16 are 0/0 for a contradiction
between two certainties.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import get_num_threads

from sonar_fusion_common.extent import lattice, offset_in
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Kind, Readings

from .footprint import FOOTPRINT_M_E
from .grid_store import MAP_ROWS, GridStore
from .kernel import Batch, Lattice, Marks, Model, fuse_kernel
from .ray_kernel import fuse_rays
from .rules import RULES, ds_map, fuzzy_map, sigmoid
from .sensor_model import SonarModel
from .tiles import tile_counts
from .updates import BAYES, DEMPSTER_SHAFER, FUZZY_DOMBI, FUZZY_MAX

LAYERS = (2, 2, 2, 6)
_VISIT_LOG_ODDS = math.log((1.0 - FOOTPRINT_M_E) / (1.0 + FOOTPRINT_M_E))
_VISIT_LOG_FREE = math.log1p(-FOOTPRINT_M_E)
MAX_GRID_LAMBDA = 64.0
DEFAULT_DOMBI_LAMBDA = 4.0     # the best of a lambda sweep on the lab world (README)


@dataclass
class FuseStats:
    """How many readings of a batch were fused and why the others were not."""

    fused: int = 0
    echo: int = 0
    no_echo: int = 0
    too_close: int = 0
    invalid: int = 0
    no_echo_skipped: int = 0

    def add(self, other: FuseStats) -> None:
        """Accumulate another batch's counts."""
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))


@dataclass
class FusionGrid(GridStore):
    """Base of the four evidence grids; use :func:`make_grid` or a subclass.

    ``neighbour_safe``: within one scan (readings with the same scan id), a cell that one
    reading marks occupied gets no emptiness from the other readings, so a sonar's free cone
    cannot erase an obstacle its neighbour sees where their cones overlap.
    """

    geometry: GridGeometry
    model: SonarModel = field(default_factory=SonarModel)
    neighbour_safe: bool = True
    rule: str = field(init=False, default='')
    stats: FuseStats = field(init=False, default_factory=FuseStats)

    _RULE_ID = -1
    _INITIAL = 0.0

    def __post_init__(self) -> None:
        self.rule = RULES[self._RULE_ID]
        self.reset()

    def reset(self) -> None:
        """Forget all evidence: back to the rule's initial state."""
        self._new_store(LAYERS[self._RULE_ID])
        self.stats = FuseStats()

    @property
    def lam(self) -> float:
        """The Dombi lambda (only meaningful for fuzzy_dombi)."""
        return 1.0

    def evidence_layers(self, copy: bool = True) -> np.ndarray:
        """The readings' evidence per cell, as README "The state each rule keeps" describes it
        (layer, row, col): what bag_to_map's .npz holds (footprint visits: :attr:`visits`);
        ``copy``: kept for callers of old; the layers are always a new array (from the tiles)."""
        return self._state

    def evidence_layers_count(self) -> int:
        """How many layers :meth:`evidence_layers` has."""
        return int(self._tstate.shape[0])

    def fuse(self, readings: Readings, model: SonarModel | None = None,
             neighbour_safe: bool | None = None) -> FuseStats:
        """Fuse a batch of readings (in order) with the grid's model, or with ``model`` (e.g. the
        laser's, :func:`fusion_mapper.laser.laser_model`); ``neighbour_safe`` overrides the grid's
        (a laser's beams tile their scan: there is no neighbour's cone to protect). Returns this
        batch's counts."""
        return _fuse([self], readings, model, neighbour_safe)

    def fuse_rays(self, readings: Readings, model: SonarModel) -> FuseStats:
        """Fuse laser beams as rays (:mod:`.ray_kernel`): each scan's cells updated once, the
        occupied ones without emptiness; ``model`` gives the constants (its cone is not used)."""
        kinds = readings.kinds()
        echo = kinds == Kind.ECHO
        no_echo = kinds == Kind.NO_ECHO
        use = echo | (no_echo & model.clear_on_max_reading)
        stats = FuseStats(fused=int(use.sum()), echo=int(echo.sum()), no_echo=int(no_echo.sum()),
                          too_close=int((kinds == Kind.TOO_CLOSE).sum()), invalid=int((kinds == Kind.INVALID).sum()),
                          no_echo_skipped=int((no_echo & ~use).sum()))
        if stats.fused:
            sel = readings.subset(np.flatnonzero(use))
            e = echo[use]
            r = self._clamped_range(sel, e, model.delta_r)
            ax, ay, col0, row0 = lattice(self.geometry)
            scan = sel.scan - sel.scan[0]
            self._ids_for(int(scan[-1]) + 1)
            g = self.geometry
            fuse_rays(self._tstate, self._tcount, self._RULE_ID, self.lam, sel.x, sel.y, sel.yaw,
                      np.ascontiguousarray(r), np.ascontiguousarray(e), np.ascontiguousarray(scan),
                      (ax, ay, float(g.resolution), col0, row0, g.height, g.width, tile_counts(g.shape)[1]),
                      float(model.k_e), float(model.k_o), float(model.delta_r), model.profile_id, model.rho_v,
                      self._scan_base, self._mark_scan, self._mark_owner, threads=get_num_threads())
            self._scan_base += int(scan[-1]) + 1
        self.stats.add(stats)
        return stats

    def _clamped_range(self, sel: Readings, echo: np.ndarray, delta_r: float) -> np.ndarray:
        """Each beam's range (max_range for no-echo beams), cut where it cannot matter: no cell of
        the grid lies farther from the sensor than its farthest corner, so a beam reaching beyond
        that changes nothing by being shortened to it (an echo stays an echo, its band beyond
        every cell). Keeps the kernel's numbers finite and small whatever the message said."""
        g = self.geometry
        x0, y0 = g.origin_x, g.origin_y
        x1, y1 = x0 + g.width * g.resolution, y0 + g.height * g.resolution
        far = np.hypot(np.maximum(np.abs(sel.x - x0), np.abs(sel.x - x1)),
                       np.maximum(np.abs(sel.y - y0), np.abs(sel.y - y1))) + g.resolution
        r = np.where(echo, sel.range, sel.max_range)
        return np.minimum(r, far + np.where(echo, 2.0 * delta_r, 0.0))

    def move(self, geometry: GridGeometry) -> None:
        """Put a grid that holds no evidence yet somewhere else (ValueError if it holds some)."""
        if not self.empty():
            raise ValueError('only an empty grid can move')
        self.geometry = geometry
        self.reset()

    def grow(self, geometry: GridGeometry) -> None:
        """Enlarge the grid to ``geometry`` (a lattice grid holding this one): every cell keeps
        its evidence exactly, new cells start as never seen."""
        if geometry == self.geometry:
            return
        dr, dc = offset_in(self.geometry, geometry)
        h, w = self.geometry.shape
        if geometry.resolution != self.geometry.resolution or dr < 0 or dc < 0 or \
                dr + h > geometry.height or dc + w > geometry.width or lattice(geometry)[:2] != (0.0, 0.0):
            raise ValueError(f'cannot grow grid {self.geometry} to {geometry}: not a lattice grid holding it')
        self._regrid(geometry, (dr, dc))

    def _bands(self, n_readings: int) -> int:
        """Threads for a batch: one for small batches (thread start-up would dominate)."""
        return max(1, min(get_num_threads(), self.geometry.height)) if n_readings >= 256 else 1

    def _free(self, layer: np.ndarray, per_visit: float) -> np.ndarray:
        """A state layer with the footprint visits folded in: ``per_visit`` added per visit."""
        visits = self.visits
        return layer + visits * per_visit if visits.any() else layer

    def map(self) -> np.ndarray:
        """The rule's map in [0, 1] (0 free, 1 occupied), computed MAP_ROWS rows at a time."""
        return self._by_rows(lambda part: part._map())

    def _map(self) -> np.ndarray:
        raise NotImplementedError

    def _by_rows(self, compute, layers: int = 0) -> np.ndarray:
        """``compute(part)`` of views of MAP_ROWS rows at a time, into one array (``layers`` > 0:
        that many layers first): what a whole-grid expression gives, without its temporaries."""
        out = np.empty(((layers,) if layers else ()) + self.geometry.shape)
        for r0, part in self.parts():
            out[..., r0:r0 + MAP_ROWS, :] = compute(part)
        return out

def fuse_together(grids: list[FusionGrid], readings: Readings) -> FuseStats:
    """Fuse one batch into several grids of different rules at once: every cone is listed and
    its evidence computed once, and each rule updates its own state from the list. Each grid
    ends bitwise as ``grid.fuse(readings)`` leaves it. The grids must share geometry, model,
    neighbour_safe and history (the same readings fused so far), as table1's do."""
    first = grids[0]
    for g in grids[1:]:
        if (g.geometry, g.model, g.neighbour_safe, g._scan_base) != \
                (first.geometry, first.model, first.neighbour_safe, first._scan_base) or \
                not np.array_equal(g._tcount, first._tcount):
            raise ValueError('fuse_together needs grids of one geometry, model and history')
    return _fuse(grids, readings, None, None)


def _fuse(grids: list[FusionGrid], readings: Readings, model: SonarModel | None,
          neighbour_safe: bool | None) -> FuseStats:
    """The kernel call behind :meth:`FusionGrid.fuse` and :func:`fuse_together`: the first grid's
    count and marks are the kernel's, and the others' are copied from them."""
    grid = grids[0]
    m = grid.model if model is None else model
    kinds = readings.kinds()
    echo = kinds == Kind.ECHO
    no_echo = kinds == Kind.NO_ECHO
    use = echo | (no_echo & m.clear_on_max_reading)
    stats = FuseStats(fused=int(use.sum()), echo=int(echo.sum()), no_echo=int(no_echo.sum()),
                      too_close=int((kinds == Kind.TOO_CLOSE).sum()),
                      invalid=int((kinds == Kind.INVALID).sum()),
                      no_echo_skipped=int((no_echo & ~use).sum()))
    if stats.fused:
        sel = readings if stats.fused == len(readings) else readings.subset(np.flatnonzero(use))
        g = grid.geometry
        r = grid._clamped_range(sel, echo[use], m.delta_r)
        yaw = (sel.yaw + np.pi) % (2.0 * np.pi) - np.pi
        scan = sel.scan - sel.scan[0]
        for other in grids:
            other._ids_for(int(scan[-1]) + 1)
        ax, ay, col0, row0 = lattice(g)
        layers = np.cumsum([0] + [x._state.shape[0] for x in grids]).astype(np.int64)
        state = grid._tstate if len(grids) == 1 else np.concatenate([x._tstate for x in grids])
        fuse_kernel(state, layers, grid._tcount, Marks(grid._mark_scan, grid._mark_owner),
                    Lattice(float(ax), float(ay), float(g.resolution), int(col0), int(row0), g.height, g.width,
                            tile_counts(g.shape)[1]),
                    Batch(sel.x, sel.y, np.ascontiguousarray(yaw), np.ascontiguousarray(r),
                          np.ascontiguousarray(echo[use]), np.ascontiguousarray(m.half_cone(sel.fov)),
                          np.ascontiguousarray(scan)),
                    Model(np.array([x._RULE_ID for x in grids], dtype=np.int64),
                          np.array([x.lam for x in grids], dtype=np.float64), float(m.k_e), float(m.k_o),
                          float(m.delta_r), m.profile_id, m.rho_v),
                    neighbour_safe=bool(grid.neighbour_safe if neighbour_safe is None else neighbour_safe),
                    scan_base=grid._scan_base, bands=grid._bands(stats.fused))
        if len(grids) > 1:               # the rules' layers back into their grids
            for other, lo, hi in zip(grids, layers[:-1], layers[1:], strict=True):
                other._tstate[...] = state[lo:hi]
        for other in grids:
            if other is not grid:
                other._tcount[...] = grid._tcount
                other._mark_scan[...] = grid._mark_scan
                other._mark_owner[...] = grid._mark_owner
            other._scan_base += int(scan[-1]) + 1
    for other in grids:
        other.stats.add(stats)
    return stats


class FuzzyMaxGrid(FusionGrid):
    """Fuzzy sets E and O grown by MAX union (eq. 5); the map is eq. 7."""

    _RULE_ID = FUZZY_MAX

    @property
    def mu_e(self) -> np.ndarray:
        """Membership of every cell in the empty set E (a footprint visit is a reading of
        m_E = FOOTPRINT_M_E: E takes at least that)."""
        e = self._state[0]              # (the state is read from the tiles once)
        return np.where(self.visits > 0, np.maximum(e, FOOTPRINT_M_E), e)

    @property
    def mu_o(self) -> np.ndarray:
        """Membership of every cell in the occupied set O."""
        return self._state[1]

    def _map(self) -> np.ndarray:
        return fuzzy_map(self.mu_o, self.mu_e)


@dataclass
class FuzzyDombiGrid(FuzzyMaxGrid):
    """Fuzzy sets E and O grown by Dombi's union (eq. 6) with parameter ``dombi_lambda``."""

    dombi_lambda: float = DEFAULT_DOMBI_LAMBDA

    _RULE_ID = FUZZY_DOMBI

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dombi_lambda) and 0 < self.dombi_lambda <= MAX_GRID_LAMBDA):
            raise ValueError(f'dombi_lambda must be in (0, {MAX_GRID_LAMBDA:g}] for a grid, got {self.dombi_lambda} '
                             '(the sum T saturates at 1e308: memberships within 10^(-308/lambda) of 1 read as 1)')
        super().__post_init__()

    @property
    def lam(self) -> float:
        return float(self.dombi_lambda)

    def _membership(self, layer: int) -> np.ndarray:
        total = self._state[layer]
        if layer == 0:       # n footprint visits add n (m_E / (1 - m_E))^lambda to T_E (eq. 6 iterated)
            total = self._free(total, (FOOTPRINT_M_E / (1.0 - FOOTPRINT_M_E)) ** self.dombi_lambda)
        root = total ** (1.0 / self.dombi_lambda)
        with np.errstate(invalid='ignore'):
            return np.where(np.isinf(root), 1.0, root / (1.0 + root))

    @property
    def mu_e(self) -> np.ndarray:
        return self._membership(0)

    @property
    def mu_o(self) -> np.ndarray:
        return self._membership(1)


class BayesGrid(FusionGrid):
    """Occupancy probability P (starting at 0.5) updated by eq. 12 with readings from eq. 11."""

    _RULE_ID = BAYES
    _ONES = (1,)

    @property
    def log_odds(self) -> np.ndarray:
        """log(P / (1 - P)) of every cell (a footprint visit adds the log odds of eq. 11's
        P = (1 - FOOTPRINT_M_E) / 2)."""
        state = self._state
        return self._free(state[0] + np.log(state[1]), _VISIT_LOG_ODDS)

    def _map(self) -> np.ndarray:
        return sigmoid(self.log_odds)


class DempsterShaferGrid(FusionGrid):
    """Masses m_O, m_E (starting at total ignorance) combined by Dempster's rule (eq. 16-17)."""

    _RULE_ID = DEMPSTER_SHAFER
    _ONES = (3, 4, 5)

    def log_commonalities(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a, b, c): the sums of log(1 - m_E'), log(1 - m_O') and log m_I' of every cell."""
        with np.errstate(divide='ignore'):
            state = self._state
            a, b, c = (state[k] + np.log(state[k + 3]) for k in range(3))
        # a footprint visit (m_O' = 0, m_E' = FOOTPRINT_M_E) multiplies 1 - m_E' and m_I' = 1 - m_E'
        return self._free(a, _VISIT_LOG_FREE), b, self._free(c, _VISIT_LOG_FREE)

    def evidence_layers(self, copy: bool = True) -> np.ndarray:
        """The readings' three log commonalities (the pending products folded in, not the
        kernel's six layers; footprint visits are a layer of their own)."""
        def layers(part: FusionGrid) -> np.ndarray:
            with np.errstate(divide='ignore'):
                return np.stack([part._state[k] + np.log(part._state[k + 3]) for k in range(3)])
        return self._by_rows(layers, layers=3)

    def evidence_layers_count(self) -> int:
        return 3

    def masses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m_O, m_E, m_I) of every cell; they are >= 0 and sum to 1."""
        a, b, c = self.log_commonalities()
        top = np.maximum(a, b)
        qa = np.exp(a - top)
        qb = np.exp(b - top)
        qc = np.exp(c - top)
        with np.errstate(invalid='ignore'):
            occ = np.where(c == -np.inf, qa, -qa * np.expm1(np.minimum(c - a, 0.0)))
            emp = np.where(c == -np.inf, qb, -qb * np.expm1(np.minimum(c - b, 0.0)))
        den = occ + emp + qc
        return occ / den, emp / den, qc / den

    def ignorance(self) -> np.ndarray:
        """m_I = 1 - m_O - m_E (eq. 3)."""
        return self._by_rows(lambda part: part.masses()[2])

    def _map(self) -> np.ndarray:
        m_o, m_e, _ = self.masses()
        return ds_map(m_o, m_e)


GRID_CLASSES = {'fuzzy_max': FuzzyMaxGrid, 'fuzzy_dombi': FuzzyDombiGrid, 'bayes': BayesGrid,
                'dempster_shafer': DempsterShaferGrid}


def make_grid(rule: str, geometry: GridGeometry, model: SonarModel | None = None, *,
              dombi_lambda: float = DEFAULT_DOMBI_LAMBDA, neighbour_safe: bool = True) -> FusionGrid:
    """The evidence grid of ``rule`` (one of fuzzy_max, fuzzy_dombi, bayes, dempster_shafer)."""
    if rule not in GRID_CLASSES:
        raise ValueError(f'fusion_rule must be one of {", ".join(RULES)}, got "{rule}"')
    model = model if model is not None else SonarModel()
    if rule == 'fuzzy_dombi':
        return FuzzyDombiGrid(geometry, model, neighbour_safe, dombi_lambda=dombi_lambda)
    return GRID_CLASSES[rule](geometry, model, neighbour_safe)


def warm_up(*rules: str, together: bool = False, any_cone: bool = False) -> float:
    """Compile (or load from numba's on-disk cache) the kernel of each of ``rules`` (default: bayes)
    and, with ``together``, of several rules fused at once (:func:`fuse_together`, as table1
    fuses) and, with ``any_cone``, their kernels for wide cones and attenuation; returns the
    seconds taken.

    Each rule's kernel compiles on its own, the first time a grid of it fuses (about 10 s with an
    empty cache): the mapper warms its own rule before it subscribes, so no reading waits
    meanwhile; ``python -m fusion_mapper.warm`` fills the cache with every rule (README, "Speed")."""
    import time
    t0 = time.perf_counter()
    geometry = GridGeometry(width=8, height=8, resolution=0.1)
    # one scan of two echoes (the neighbour-safe passes) and a no-echo reading
    batch = Readings.build([0.2, 0.2, 0.4], [0.2, 0.2, 0.4], [0.0, 0.5, 1.0], [0.3, 0.3, np.inf], 0.5, 0.05, 1.0,
                           [0, 0, 1])
    wide = Readings.build([0.2, 0.2], [0.2, 0.2], [0.0, 1.5], [0.3, 0.4], np.radians(100.0), 0.05, 1.0, [0, 0])
    batches = (batch, wide) if any_cone else (batch,)
    for b in batches:
        for rule in rules or ('bayes',):
            make_grid(rule, geometry).fuse(b)
        if together:
            fuse_together([make_grid(rule, geometry) for rule in RULES], b)
    return time.perf_counter() - t0
