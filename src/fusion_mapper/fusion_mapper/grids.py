"""Evidence grids, one per fusion rule: they fuse batches of readings and return the map.

All four rules are commutative and associative, so each grid keeps its evidence in a form
that composes by a simple per-cell reduction, compiled with numba (cached on disk):

- fuzzy_max:       mu_E, mu_O                         E <- max(E, m_E)       (eq. 5, u = max)
- fuzzy_dombi:     T = sum (mu/(1-mu))^lam            mu = T^(1/lam) / (1 + T^(1/lam))  (eq. 6 iterated)
- bayes:           L = sum logit(P2) (as L + log of a pending product of odds ratios)
                                                       P = sigmoid(L)        (eq. 11-12 iterated)
- dempster_shafer: log commonalities a = sum log(1 - m_E'), b = sum log(1 - m_O'),
                   c = sum log m_I', from which m_O = (e^a - e^c)/(e^a + e^b - e^c),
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
from numba import get_num_threads, njit, prange

from sonar_sim.geometry import GridGeometry
from sonar_sim.raytrace import annulus_bounds

from .extent import lattice, offset_in
from .readings import Kind, Readings
from .rules import RULES, fuzzy_map, sigmoid
from .sensor_model import SonarModel

FUZZY_MAX, FUZZY_DOMBI, BAYES, DEMPSTER_SHAFER = range(4)
LAYERS = (2, 2, 2, 3)
_EPS = 2.0 ** -53          # 1 - _EPS is the largest double below 1
_LOGIT_MAX = 36.7368005696771   # logit(1 - 2^-53)
_TINY = 1e-300
_RATIO_MAX = math.exp(_LOGIT_MAX)
_RATIO_MIN = 1.0 / _RATIO_MAX
MAX_GRID_LAMBDA = 64.0
DEFAULT_DOMBI_LAMBDA = 4.0     # the best of a lambda sweep on the lab world (README)


@njit(cache=True, inline='always')
def _beam_box(ox, oy, res, col0, row0, rows, cols, sx, sy, yaw, half_fov, inner, reach):
    """Local (r0, r1, c0, c1) of the cells whose centres may lie in the beam, clipped to the grid
    in floating point first (no integer overflow whatever the beam)."""
    xmin, xmax, ymin, ymax = annulus_bounds(sx, sy, yaw, half_fov, inner, reach)
    # global lattice indices, clamped in floating point to one cell beyond the grid
    c0 = int(math.ceil(min(max((xmin - ox) / res - 0.5, col0 - 1.0), col0 + float(cols)))) - col0
    c1 = int(math.floor(min(max((xmax - ox) / res - 0.5, col0 - 1.0), col0 + float(cols)))) - col0
    r0 = int(math.ceil(min(max((ymin - oy) / res - 0.5, row0 - 1.0), row0 + float(rows)))) - row0
    r1 = int(math.floor(min(max((ymax - oy) / res - 0.5, row0 - 1.0), row0 + float(rows)))) - row0
    return max(r0, 0), min(r1, rows - 1), max(c0, 0), min(c1, cols - 1)


_FAST = {'contract', 'arcp'}   # fused multiply-add and reciprocals; IEEE infinities are kept


@njit(cache=True, inline='always', fastmath=_FAST)
def _small_atan(z):
    """atan(z) for |z| <= tan(20 deg): Taylor series to z^23, Estrin's scheme (error < 1e-12 rad)."""
    x = z * z
    x2 = x * x
    x4 = x2 * x2
    x8 = x4 * x4
    b0 = (1.0 - x * (1.0 / 3.0)) + x2 * (1.0 / 5.0 - x * (1.0 / 7.0))
    b1 = (1.0 / 9.0 - x * (1.0 / 11.0)) + x2 * (1.0 / 13.0 - x * (1.0 / 15.0))
    b2 = (1.0 / 17.0 - x * (1.0 / 19.0)) + x2 * (1.0 / 21.0 - x * (1.0 / 23.0))
    return z * (b0 + x4 * b1 + x8 * b2)


_SMALL_ATAN_LIMIT = math.radians(20.0)


@njit(cache=True, fastmath=_FAST)
def _row_evidence(buf_o, buf_e, buf_t, n, gx, bx, dy, res, c, s, hf, tan_hf, wide, reach2, inner2,
                  r, echo, k_e, k_o, dr, profile, rho_v):
    """m_O, m_E of n consecutive cells of one row into buf_o/buf_e (0 outside the beam).

    Cell k's centre is at x offset (gx + k) * res + bx from the sensor (gx: the first cell's
    global column + 0.5; bx: grid anchor minus sensor x), the same numbers in any grid that
    holds the cell.

    Mirrors sensor_model.cell_evidence. The main loop is branch-free so that the compiler
    vectorises it; the off-axis angle comes from a short series (cones up to 40 degrees) or,
    for wider cones, from atan2 in a separate loop.
    """
    inv_dr = 1.0 / dr
    for k in range(n):
        dx = (gx + k) * res + bx
        along = dx * c + dy * s
        across = dy * c - dx * s
        z = across / along if along > 0.0 else 0.0
        buf_t[k] = _small_atan(min(max(z, -tan_hf), tan_hf))
        buf_e[k] = 1.0 if (along > 0.0) & (abs(across) <= along * tan_hf) else 0.0
    if wide:
        for k in range(n):
            dx = (gx + k) * res + bx
            buf_t[k] = math.atan2(dy * c - dx * s, dx * c + dy * s)
            buf_e[k] = 1.0 if abs(buf_t[k]) <= hf else 0.0
    for k in range(n):
        dx = (gx + k) * res + bx
        rho2 = dx * dx + dy * dy
        inside = (buf_e[k] > 0.0) & (rho2 <= reach2) & (rho2 >= inner2)
        rho = math.sqrt(rho2)
        q = buf_t[k] / hf
        h = 1.0 - q * q
        d = abs(rho - r)
        u = (dr - d) * inv_dr
        w = d * inv_dr
        g_o = (u * u if profile == 0 else 1.0 - w * w) if d <= dr else 0.0
        v = (r - rho) * inv_dr
        g_e = 1.0 if rho < r - dr else (v * v if rho < r else 0.0)
        if not echo:
            g_o = 0.0
            g_e = 1.0 if rho < r else 0.0
        buf_o[k] = k_o * h * g_o if inside else 0.0
        buf_e[k] = k_e * h * g_e if inside else 0.0
    if rho_v > 0.0:
        for k in range(n):
            dx = (gx + k) * res + bx
            att = 0.5 * (1.0 + math.tanh(2.0 * (rho_v - math.sqrt(dx * dx + dy * dy))))
            buf_o[k] *= att
            buf_e[k] *= att


@njit(cache=True, fastmath=_FAST)
def _row_update(state, count, rule, lam, iy, c0, n, buf_o, buf_e):
    """Combine one row's evidence into the rule's state (branch-free per rule)."""
    if rule == 0:
        e_row = state[0, iy]
        o_row = state[1, iy]
        for k in range(n):
            e_row[c0 + k] = max(e_row[c0 + k], buf_e[k])
            o_row[c0 + k] = max(o_row[c0 + k], buf_o[k])
    elif rule == 1:
        for layer in range(2):
            row = state[layer, iy]
            buf = buf_e if layer == 0 else buf_o
            for k in range(n):
                m = buf[k]
                if m > 0.0:
                    ratio = m / (1.0 - m) if m < 1.0 else math.inf
                    if lam == 4.0:
                        sq = ratio * ratio
                        row[c0 + k] += sq * sq
                    elif lam == 2.0:
                        row[c0 + k] += ratio * ratio
                    elif lam == 1.0:
                        row[c0 + k] += ratio
                    else:
                        row[c0 + k] += math.pow(ratio, lam)
    elif rule == 2:
        # log-odds L plus a pending product Q of odds ratios: L + log Q is the cell's log-odds.
        # Multiplying saves a logarithm per update; Q is folded into L before it could overflow.
        row_l = state[0, iy]
        row_q = state[1, iy]
        for k in range(n):
            if buf_o[k] == 0.0 and buf_e[k] == 0.0:
                continue
            # odds of eq. 11's P = (1 + m_O - m_E)/2: (1 + d)/(1 - d), d = m_O - m_E
            d = buf_o[k] - buf_e[k]
            ratio = min(max((1.0 + d) / max(1.0 - d, _TINY), _RATIO_MIN), _RATIO_MAX)
            q = row_q[c0 + k] * ratio
            if q > 1e100 or q < 1e-100:
                row_l[c0 + k] += math.log(q)
                q = 1.0
            row_q[c0 + k] = q
    else:
        a_row = state[0, iy]
        b_row = state[1, iy]
        c_row = state[2, iy]
        for k in range(n):
            m_o = buf_o[k]
            m_e = buf_e[k]
            if m_o == 0.0 and m_e == 0.0:
                continue
            a = math.log1p(-min(m_e, 1.0 - _EPS))
            a_row[c0 + k] += a
            if m_o > 0.0:
                b = math.log1p(-min(m_o, 1.0 - _EPS))
                b_row[c0 + k] += b
                ign = m_o + m_e
                # log m_I' <= min(log(1 - m_E'), log(1 - m_O')) holds exactly; keep it in floats too
                c_row[c0 + k] += min(math.log1p(-ign), a, b) if ign < 1.0 else -math.inf
            else:
                c_row[c0 + k] += a       # log m_I' = log(1 - m_E') when m_O' = 0
    crow = count[iy]
    for k in range(n):
        crow[c0 + k] += 1 if (buf_o[k] > 0.0) | (buf_e[k] > 0.0) else 0


_SPAN_LIMIT = math.radians(80.0)     # cones up to 160 degrees get per-row spans, wider ones whole rows
_SPAN_MARGIN = 1e-3                  # cells added each side of a span: far beyond its rounding error


@njit(cache=True, inline='always')
def _row_span(dy, c, s, t, reach2, bx, gx, res, n):
    """Local columns (k0, k1) of a row, offset dy from the sensor, that a cone along (c, s) of
    half-angle atan(t) and squared reach reach2 can cover: the x offsets u with along > 0,
    |across| <= along t and u^2 + dy^2 <= reach2, widened by _SPAN_MARGIN cells each side
    and clipped to [0, n - 1]; k1 < k0 when none. t < 0 gives the whole row."""
    lo = -math.inf
    hi = math.inf
    if t >= 0.0:
        half2 = reach2 - dy * dy
        if half2 < 0.0:
            return 0, -1
        half = math.sqrt(half2)
        lo = -half
        hi = half
        # along = u c + dy s > 0
        if c > 0.0:
            lo = max(lo, -dy * s / c)
        elif c < 0.0:
            hi = min(hi, -dy * s / c)
        elif dy * s <= 0.0:
            return 0, -1
        # across - along t <= 0:  u (s + t c) >= dy (c - t s)
        k = s + t * c
        b = dy * (c - t * s)
        if k > 0.0:
            lo = max(lo, b / k)
        elif k < 0.0:
            hi = min(hi, b / k)
        elif b > 0.0:
            return 0, -1
        # -across - along t <= 0:  u (s - t c) <= dy (c + t s)
        k = s - t * c
        b = dy * (c + t * s)
        if k > 0.0:
            hi = min(hi, b / k)
        elif k < 0.0:
            lo = max(lo, b / k)
        elif b < 0.0:
            return 0, -1
    # u = (gx + k) res + bx  ->  k = (u - bx) / res - gx, clamped in floating point before int()
    f0 = min(max((lo - bx) / res - gx - _SPAN_MARGIN, -1.0), float(n))
    f1 = min(max((hi - bx) / res - gx + _SPAN_MARGIN, -1.0), float(n))
    return max(int(math.ceil(f0)), 0), min(int(math.floor(f1)), n - 1)


@njit(cache=True)
def _beam(state, count, rule, lam, j, sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0,
          k_e, k_o, dr, profile, rho_v, mode, scan_id, mark_scan, mark_owner, buf_o, buf_e, buf_t,
          row_lo, row_hi):
    """Visit the cells of beam j in rows [row_lo, row_hi).

    mode 0: fuse; 1: mark occupied cells; 2: fuse, neighbour-safe.

    A cell belongs to the beam when its centre is within the cone (|t| <= fov/2) and within
    r + delta_r of the sensor (max_range for a no-echo beam).
    """
    rows, cols = count.shape
    if mode == 1 and not echo[j]:
        return
    rj = r[j]
    ej = echo[j]
    reach = rj + dr if ej else rj
    inner = 0.0
    if mode == 1 and rj - dr > 0.0:
        inner = rj - dr        # marking needs only the occupied band [r - dr, r + dr]
    inner2 = inner * inner
    x0 = sx[j]
    y0 = sy[j]
    yaw = syaw[j]
    hf = half_fov[j]
    c = math.cos(yaw)
    s = math.sin(yaw)
    wide = hf > _SMALL_ATAN_LIMIT
    tan_hf = math.tan(min(hf, _SMALL_ATAN_LIMIT))
    r0, r1, c0, c1 = _beam_box(ox, oy, res, col0, row0, rows, cols, x0, y0, yaw, hf, inner, reach)
    r0 = max(r0, row_lo)
    r1 = min(r1, row_hi - 1)
    n = c1 - c0 + 1
    if n <= 0:
        return
    # cell centres from global lattice indices: a grown grid computes bitwise what a pre-sized one does
    gx = col0 + c0 + 0.5
    bx = ox - x0
    by = oy - y0
    t_span = tan_hf if not wide else (math.tan(hf) if hf < _SPAN_LIMIT else -1.0)
    reach2 = reach * reach
    for iy in range(r0, r1 + 1):
        dy = (row0 + iy + 0.5) * res + by
        # only the columns the cone can cover in this row (a superset: the cells are tested exactly)
        k0, k1 = _row_span(dy, c, s, t_span, reach2, bx, gx, res, n)
        if k1 < k0:
            continue
        m = k1 - k0 + 1
        _row_evidence(buf_o, buf_e, buf_t, m, gx + k0, bx, dy, res, c, s, hf, tan_hf, wide, reach2, inner2,
                      rj, ej, k_e, k_o, dr, profile, rho_v)
        first = c0 + k0
        if mode == 1:
            for k in range(m):
                if buf_o[k] > 0.0:
                    ix = first + k
                    if mark_scan[iy, ix] != scan_id:
                        mark_scan[iy, ix] = scan_id
                        mark_owner[iy, ix] = j
                    elif mark_owner[iy, ix] != j:
                        mark_owner[iy, ix] = -1
            continue
        if mode == 2:
            for k in range(m):
                ix = first + k
                if mark_scan[iy, ix] == scan_id and mark_owner[iy, ix] != j:
                    buf_e[k] = 0.0
        _row_update(state, count, rule, lam, iy, first, m, buf_o, buf_e)


@njit(cache=True)
def _fuse_band(state, count, rule, lam, sx, sy, syaw, r, echo, half_fov, scan, ox, oy, res, col0, row0,
               k_e, k_o, dr, profile, rho_v, neighbour_safe, scan_base, mark_scan, mark_owner, row_lo, row_hi,
               beam_rows):
    """Fuse every reading, in order, into the cells of rows [row_lo, row_hi) (``beam_rows``: each
    beam's first and last row, so that a band passes over the beams that miss it at once)."""
    n = sx.shape[0]
    buf_o = np.zeros(count.shape[1])
    buf_e = np.zeros(count.shape[1])
    buf_t = np.zeros(count.shape[1])
    i = 0
    while i < n:
        end = i + 1
        while end < n and scan[end] == scan[i]:
            end += 1
        scan_id = scan_base + scan[i]
        mode = 0
        if neighbour_safe and end - i > 1:
            mode = 2
            for j in range(i, end):
                if beam_rows[j, 1] < row_lo or beam_rows[j, 0] >= row_hi:
                    continue
                _beam(state, count, rule, lam, j, sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0,
                      k_e, k_o, dr, profile, rho_v, 1, scan_id, mark_scan, mark_owner, buf_o, buf_e, buf_t,
                      row_lo, row_hi)
        for j in range(i, end):
            if beam_rows[j, 1] < row_lo or beam_rows[j, 0] >= row_hi:
                continue
            _beam(state, count, rule, lam, j, sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0,
                  k_e, k_o, dr, profile, rho_v, mode, scan_id, mark_scan, mark_owner, buf_o, buf_e, buf_t,
                  row_lo, row_hi)
        i = end


@njit(cache=True, parallel=True)
def _fuse_kernel(state, count, rule, lam, sx, sy, syaw, r, echo, half_fov, scan, ox, oy, res, col0, row0,
                 k_e, k_o, dr, profile, rho_v, neighbour_safe, scan_base, mark_scan, mark_owner, bands):
    """Split the grid into ``bands`` bands of rows, one per thread.

    Each band sees every reading in the same order, so every cell gets exactly the updates, in
    exactly the order, of a serial run: the result is bitwise independent of the thread count.
    """
    rows, cols = count.shape
    n = sx.shape[0]
    beam_rows = np.empty((n, 2), dtype=np.int64)
    for j in prange(n):
        reach = r[j] + dr if echo[j] else r[j]
        r0, r1, _, _ = _beam_box(ox, oy, res, col0, row0, rows, cols, sx[j], sy[j], syaw[j], half_fov[j], 0.0,
                                 reach)
        beam_rows[j, 0] = r0
        beam_rows[j, 1] = r1
    for b in prange(bands):
        _fuse_band(state, count, rule, lam, sx, sy, syaw, r, echo, half_fov, scan, ox, oy, res, col0, row0,
                   k_e, k_o, dr, profile, rho_v, neighbour_safe, scan_base, mark_scan, mark_owner,
                   rows * b // bands, rows * (b + 1) // bands, beam_rows)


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
class FusionGrid:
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
    _ONES = ()                         # state layers that start at 1 (products)

    def __post_init__(self) -> None:
        self.rule = RULES[self._RULE_ID]
        self.reset()

    def reset(self) -> None:
        """Forget all evidence: back to the rule's initial state."""
        shape = (LAYERS[self._RULE_ID], *self.geometry.shape)
        self._state = np.full(shape, self._INITIAL, dtype=np.float64)
        for layer in self._ONES:
            self._state[layer] = 1.0
        self.count = np.zeros(self.geometry.shape, dtype=np.int32)
        self._mark_scan = np.full(self.geometry.shape, -1, dtype=np.int64)
        self._mark_owner = np.zeros(self.geometry.shape, dtype=np.int64)
        self._scan_base = 0
        self.stats = FuseStats()

    @property
    def lam(self) -> float:
        """The Dombi lambda (only meaningful for fuzzy_dombi)."""
        return 1.0

    def fuse(self, readings: Readings, model: SonarModel | None = None,
             neighbour_safe: bool | None = None) -> FuseStats:
        """Fuse a batch of readings (in order) with the grid's model, or with ``model`` (e.g. the
        laser's, :func:`fusion_mapper.laser.laser_model`); ``neighbour_safe`` overrides the grid's
        (a laser's beams tile their scan: there is no neighbour's cone to protect). Returns this
        batch's counts."""
        m = self.model if model is None else model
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
            g = self.geometry
            r = self._clamped_range(sel, echo[use], m.delta_r)
            yaw = (sel.yaw + np.pi) % (2.0 * np.pi) - np.pi
            scan = sel.scan - sel.scan[0]
            ax, ay, col0, row0 = lattice(g)
            _fuse_kernel(self._state, self.count, self._RULE_ID, float(self.lam), sel.x, sel.y,
                         np.ascontiguousarray(yaw), np.ascontiguousarray(r), np.ascontiguousarray(echo[use]),
                         np.ascontiguousarray(sel.fov / 2.0 * m.fov_scale), np.ascontiguousarray(scan),
                         ax, ay, float(g.resolution), col0, row0,
                         float(m.k_e), float(m.k_o), float(m.delta_r), m.profile_id, m.rho_v,
                         bool(self.neighbour_safe if neighbour_safe is None else neighbour_safe), self._scan_base,
                         self._mark_scan, self._mark_owner,
                         self._bands(stats.fused))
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
        if self.count.any():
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
        old = (self._state, self.count, self._mark_scan, self._mark_owner)
        scan_base, stats = self._scan_base, self.stats
        self.geometry = geometry
        self.reset()
        self._scan_base, self.stats = scan_base, stats
        for new, prev in zip((self._state, self.count, self._mark_scan, self._mark_owner), old, strict=True):
            new[..., dr:dr + h, dc:dc + w] = prev

    def _bands(self, n_readings: int) -> int:
        """Threads for a batch: one for small batches (thread start-up would dominate)."""
        return max(1, min(get_num_threads(), self.geometry.height)) if n_readings >= 256 else 1

    def seen(self) -> np.ndarray:
        """True for cells that got evidence from at least one reading."""
        return self.count > 0

    def map(self) -> np.ndarray:
        """The rule's map in [0, 1] (0 free, 1 occupied)."""
        raise NotImplementedError


class FuzzyMaxGrid(FusionGrid):
    """Fuzzy sets E and O grown by MAX union (eq. 5); the map is eq. 7."""

    _RULE_ID = FUZZY_MAX

    @property
    def mu_e(self) -> np.ndarray:
        """Membership of every cell in the empty set E."""
        return self._state[0]

    @property
    def mu_o(self) -> np.ndarray:
        """Membership of every cell in the occupied set O."""
        return self._state[1]

    def map(self) -> np.ndarray:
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
        root = self._state[layer] ** (1.0 / self.dombi_lambda)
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
        """log(P / (1 - P)) of every cell."""
        return self._state[0] + np.log(self._state[1])

    def map(self) -> np.ndarray:
        return sigmoid(self.log_odds)


class DempsterShaferGrid(FusionGrid):
    """Masses m_O, m_E (starting at total ignorance) combined by Dempster's rule (eq. 16-17)."""

    _RULE_ID = DEMPSTER_SHAFER

    def masses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m_O, m_E, m_I) of every cell; they are >= 0 and sum to 1."""
        a, b, c = self._state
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
        return self.masses()[2]

    def map(self) -> np.ndarray:
        m_o, m_e, _ = self.masses()
        return (1.0 + m_o - m_e) / 2.0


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


def warm_up() -> float:
    """Compile (or load from numba's on-disk cache) the fusion kernel; returns the seconds taken.

    Nodes call it before they subscribe, so no reading waits while the kernel compiles (about
    10 s with an empty cache); ``scripts/setup_env.sh`` calls it to fill the cache at install."""
    import time
    t0 = time.perf_counter()
    grid = make_grid('bayes', GridGeometry(width=8, height=8, resolution=0.1))
    # one scan of two echoes (the neighbour-safe path) and a no-echo reading
    grid.fuse(Readings.build([0.2, 0.2, 0.4], [0.2, 0.2, 0.4], [0.0, 0.5, 1.0], [0.3, 0.3, np.inf], 0.5, 0.05, 1.0,
                             [0, 0, 1]))
    return time.perf_counter() - t0
