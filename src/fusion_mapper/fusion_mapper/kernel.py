"""The compiled fusion kernel: every reading's cone rasterised into a list of cells, the sensor
model evaluated over the list, the rule's update applied cell by cell (numba, cached on disk).

Work per reading, in order:

1. the cone's bounding rows; for each row the columns the cone can cover (a superset: cells
   are tested exactly afterwards), appended to a list of cells;
2. m_O, m_E of every listed cell (:func:`cell_evidence` of :mod:`.sensor_model`, in loops the
   compiler vectorises: long lists, whatever the cone's direction or width);
3. the rule's update of each listed cell (:mod:`.grids` explains the state each rule keeps).

A list holds at most ``CELLS`` cells; a longer cone is done in pieces (each cell is in one).
No fast-math: every operation is IEEE, so a cell's value depends only on its reading and its
position, never on where the vectoriser puts it in a list, on list pieces or on threads.

Threads: the grid is cut into bands of rows of about equal work (from the beams' boxes), one per
thread; each band sees every reading in the same order, so every cell gets the same updates in
the same order as in a serial run (the result is bitwise independent of the thread count).

Neighbour-safe scans (readings with one scan id): first each echo's occupied band
[r - dr, r + dr] is marked, cell by cell, with the reading that marked it (-1 when two did);
then every reading of the scan is fused, with no emptiness where another reading marked. Both
passes are left out for a beam whose occupied band (or cone) cannot share a cell with another
beam of its scan: their boxes apart, or convex hulls of the cones apart (a ring of radial sonars
whose cones do not overlap needs no pass at all).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from sonar_fusion_common.beam_bounds import edge_bounds

from .sensor_model import cell_evidence

FUZZY_MAX, FUZZY_DOMBI, BAYES, DEMPSTER_SHAFER = range(4)
CELLS = 1024                    # cells listed at once (per thread)
LANES = 16                      # cells of a line listed (and evaluated) at once
_EPS = 2.0 ** -53               # 1 - _EPS is the largest double below 1
_LOGIT_MAX = 36.7368005696771   # logit(1 - 2^-53)
_TINY = 1e-300
_FOLD = 1e-30                   # a pending product below this is folded into its sum of logarithms
_RATIO_MAX = math.exp(_LOGIT_MAX)
_RATIO_MIN = 1.0 / _RATIO_MAX
SMALL_ATAN_LIMIT = math.radians(20.0)  # cones up to 40 degrees: the off-axis angle from a series
SPAN_LIMIT = math.radians(80.0)     # cones up to 160 degrees get per-row spans, wider ones whole rows
_SPAN_MARGIN = 1e-3                 # cells added each side of a span: far beyond its rounding error
_BOX_MARGIN = 1e-3                  # the same for a beam's box (its corners from sums of angles)
FUSE, MARK, FUSE_SAFE = range(3)    # what a pass over a beam does
# a chunk is surely free when its squared distances are below ((1 - _FREE_MARGIN)(r - delta_r))^2, with
# r - delta_r > 1e-3 r: so far inside r - delta_r (over 1e5 rounding errors of r) that rho < r - delta_r and
# |rho - r| > delta_r hold in doubles too
_FREE_MARGIN = 1e-7

# What the passes share, grouped (numba passes named tuples by value; fields are read at compile time)
# state: the (layers, cells) of every rule fused at once, rule q's layers offsets[q]:offsets[q + 1]; count, and
# scratch counts for the rules after the first
Grid = namedtuple('Grid', ['state', 'offsets', 'count', 'scratch', 'ox', 'oy', 'res', 'col0', 'row0', 'cols'])
Beams = namedtuple('Beams', ['sx', 'sy', 'r', 'echo', 'half_fov', 'geom', 'boxes'])      # one row per reading
Model = namedtuple('Model', ['rules', 'lams', 'k_e', 'k_o', 'dr', 'profile', 'rho_v'])     # the rules and eq. 2
Marks = namedtuple('Marks', ['scan', 'owner'])             # neighbour-safe marks: scan id and reading per cell
Lists = namedtuple('Lists', ['cell', 'dx', 'dy', 'm_o', 'm_e', 't'])   # the listed cells (scratch, per band)
Cone = namedtuple('Cone', ['c', 's', 'hf', 'tan_hf', 'wide', 'reach2', 'inner2', 'r', 'echo'])  # one beam's pass


@njit(cache=True, inline='always')
def _index_range(lo, hi, origin, inv_res, first, size):
    """Local indices (k0, k1) of the cells (global first + k, centres origin + (index + 0.5) res)
    whose centres may lie in [lo, hi]: widened by _BOX_MARGIN cells, clipped to the grid in
    floating point first (no integer overflow), k1 < k0 when none."""
    f0 = min(max((lo - origin) * inv_res - 0.5 - _BOX_MARGIN, first - 1.0), first + float(size))
    f1 = min(max((hi - origin) * inv_res - 0.5 + _BOX_MARGIN, first - 1.0), first + float(size))
    return max(int(math.ceil(f0)) - first, 0), min(int(math.floor(f1)) - first, size - 1)


@njit(cache=True, inline='always')
def _edge_directions(c, s, ch, sh):
    """(cos, sin) of yaw - hf and of yaw + hf from those of the yaw (c, s) and of hf (ch, sh)."""
    return c * ch + s * sh, s * ch - c * sh, c * ch - s * sh, s * ch + c * sh


@njit(cache=True, inline='always')
def _cone_boxes(ox, oy, inv_res, col0, row0, rows, cols, sx, sy, yaw, c, s, ch, sh, half_fov, inner, reach, boxes, j):
    """Local (r0, r1, c0, c1) of the cells whose centres may lie in the whole beam into
    boxes[j, 0:4] and, when ``inner`` >= 0, of its part
    beyond ``inner`` into boxes[j, 4:8], from the cosine and sine of the yaw (c, s) and of the half-angle
    (ch, sh): the edges' directions by sums of angles (no trigonometric call; the margins cover
    their rounding), the box itself by :func:`~sonar_fusion_common.beam_bounds.edge_bounds`."""
    ca0, sa0, ca1, sa1 = _edge_directions(c, s, ch, sh)
    a0 = yaw - half_fov
    a1 = yaw + half_fov
    for part in range(2):
        r_in = 0.0 if part == 0 else inner
        if r_in < 0.0:
            break
        xmin, xmax, ymin, ymax = edge_bounds(sx, sy, ca0, sa0, ca1, sa1, a0, a1, r_in, reach)
        b = 4 * part
        boxes[j, b], boxes[j, b + 1] = _index_range(ymin, ymax, oy, inv_res, row0, rows)
        boxes[j, b + 2], boxes[j, b + 3] = _index_range(xmin, xmax, ox, inv_res, col0, cols)


@njit(cache=True, inline='always')
def small_atan(z):
    """atan(z) for |z| <= tan(20 deg): Taylor series to z^23, Estrin's scheme (error < 1e-12 rad)."""
    x = z * z
    x2 = x * x
    x4 = x2 * x2
    x8 = x4 * x4
    b0 = (1.0 - x * (1.0 / 3.0)) + x2 * (1.0 / 5.0 - x * (1.0 / 7.0))
    b1 = (1.0 / 9.0 - x * (1.0 / 11.0)) + x2 * (1.0 / 13.0 - x * (1.0 / 15.0))
    b2 = (1.0 / 17.0 - x * (1.0 / 19.0)) + x2 * (1.0 / 21.0 - x * (1.0 / 23.0))
    return z * (b0 + x4 * b1 + x8 * b2)


@njit(cache=True, inline='always')
def _model(t, rho2, in_cone, inv_hf, reach2, inner2, r, echo, k_e, k_o, dr, inv_dr, profile):
    """(m_O, m_E) of a cell at angle t off the axis and squared distance rho2 (0 outside the beam)."""
    inside = in_cone & (rho2 <= reach2) & (rho2 >= inner2)
    m_o, m_e = cell_evidence(t, math.sqrt(rho2), r, echo, inv_hf, k_e, k_o, dr, inv_dr, profile)
    return (m_o if inside else 0.0), (m_e if inside else 0.0)


@njit(cache=True, inline='always')
def _free_model(t, rho2, in_cone, inv_hf, reach2, inner2, k_e, k_o, limit2):
    """:func:`_model`, bitwise, without the square root, where it reduces to g_O = 0 and g_E = 1
    up to rho2 <= limit2: a no-echo beam (rho < r is rho2 <= sqrt_below(r)), or an echo's cell
    known to lie nearer than r - delta_r by a margin (see _FREE_MARGIN; limit2 = inf)."""
    inside = in_cone & (rho2 <= reach2) & (rho2 >= inner2)
    q = t * inv_hf
    h = 1.0 - q * q
    g_e = 1.0 if rho2 <= limit2 else 0.0
    return (k_o * h * 0.0 if inside else 0.0), (k_e * h * g_e if inside else 0.0)


@njit(cache=True, inline='always')
def sqrt_below(r):
    """The largest double x with sqrt(x) < r (IEEE sqrt is monotonic: sqrt(x) < r exactly when
    x <= it), -1 when there is none (r <= 0)."""
    if not r > 0.0:
        return -1.0
    x = r * r
    while x > 0.0 and math.sqrt(x) >= r:
        x = np.nextafter(x, -math.inf)
    while math.sqrt(np.nextafter(x, math.inf)) < r:
        x = np.nextafter(x, math.inf)
    return x


@njit(cache=True)
def cell_list_evidence(m_o, m_e, t, n, dx, dy, c, s, hf, tan_hf, wide, reach2, inner2, r, echo,
                       k_e, k_o, dr, profile, rho_v):
    """m_O, m_E (into m_o, m_e; t is scratch) of the n listed cells at offsets (dx[k], dy[k])
    from the sensor, 0 outside the beam, for a beam along (c, s).

    The model is sensor_model.cell_evidence; the off-axis angle comes from a short series (cones up to
    40 degrees) or, for wider cones, from atan2 in a loop of its own (a call: not vectorised).
    """
    inv_dr = 1.0 / dr
    inv_hf = 1.0 / hf
    if wide:
        for k in range(n):
            t[k] = math.atan2(dy[k] * c - dx[k] * s, dx[k] * c + dy[k] * s)
        for k in range(n):
            x = dx[k]
            y = dy[k]
            m_o[k], m_e[k] = _model(t[k], x * x + y * y, abs(t[k]) <= hf, inv_hf, reach2, inner2, r, echo,
                                    k_e, k_o, dr, inv_dr, profile)
    else:
        for k in range(n):
            x = dx[k]
            y = dy[k]
            along = x * c + y * s
            across = y * c - x * s
            z = across / along if along > 0.0 else 0.0
            tk = small_atan(min(max(z, -tan_hf), tan_hf))
            in_cone = (along > 0.0) & (abs(across) <= along * tan_hf)
            m_o[k], m_e[k] = _model(tk, x * x + y * y, in_cone, inv_hf, reach2, inner2, r, echo,
                                    k_e, k_o, dr, inv_dr, profile)
    if rho_v > 0.0:
        for k in range(n):
            att = 0.5 * (1.0 + math.tanh(2.0 * (rho_v - math.sqrt(dx[k] * dx[k] + dy[k] * dy[k]))))
            m_o[k] *= att
            m_e[k] *= att


@njit(cache=True)
def list_update(state, count, rule, lam, n, cell, m_o, m_e, t):
    """Combine the evidence of the n listed cells (flat indices ``cell``) into the rule's state
    (layers of flat cells) and count the cells that got any (t is scratch)."""
    if rule == FUZZY_MAX:
        for k in range(n):
            i = cell[k]
            state[0, i] = max(state[0, i], m_e[k])
            state[1, i] = max(state[1, i], m_o[k])
            count[i] += 1 if (m_o[k] > 0.0) | (m_e[k] > 0.0) else 0
    elif rule == FUZZY_DOMBI:
        for layer in range(2):
            total = state[layer]
            m = m_e if layer == 0 else m_o
            for k in range(n):
                if m[k] > 0.0:
                    ratio = m[k] / (1.0 - m[k]) if m[k] < 1.0 else math.inf
                    if lam == 4.0:
                        sq = ratio * ratio
                        total[cell[k]] += sq * sq
                    elif lam == 2.0:
                        total[cell[k]] += ratio * ratio
                    elif lam == 1.0:
                        total[cell[k]] += ratio
                    else:
                        total[cell[k]] += math.pow(ratio, lam)
        for k in range(n):
            count[cell[k]] += 1 if (m_o[k] > 0.0) | (m_e[k] > 0.0) else 0
    elif rule == BAYES:
        # state[0]: log-odds L plus a pending product Q of odds ratios: L + log Q is the cell's log-odds.
        # Multiplying saves a logarithm per update; Q is folded into L before it could overflow.
        for k in range(n):
            # odds of eq. 11's P = (1 + m_O - m_E)/2: (1 + d)/(1 - d), d = m_O - m_E
            d = m_o[k] - m_e[k]
            t[k] = min(max((1.0 + d) / max(1.0 - d, _TINY), _RATIO_MIN), _RATIO_MAX)
        for k in range(n):
            if m_o[k] == 0.0 and m_e[k] == 0.0:
                continue
            i = cell[k]
            q = state[1, i] * t[k]
            if q > 1e100 or q < 1e-100:
                state[0, i] += math.log(q)
                q = 1.0
            state[1, i] = q
            count[i] += 1 if (m_o[k] > 0.0) | (m_e[k] > 0.0) else 0
    else:
        # state[0:3]: log commonalities a, b, c (of 1 - m_E', 1 - m_O', m_I') plus pending products
        # state[3:6] of the factors, as for bayes: a product is folded into its sum (one logarithm)
        # before it could underflow, instead of a log1p per factor
        for k in range(n):
            mo = m_o[k]
            me = m_e[k]
            if mo == 0.0 and me == 0.0:
                continue
            i = cell[k]
            fa = 1.0 - min(me, 1.0 - _EPS)
            if mo > 0.0:
                fb = 1.0 - min(mo, 1.0 - _EPS)
                ign = mo + me
                # m_I' <= min(1 - m_E', 1 - m_O') holds exactly; keep it in floats too
                fc = min(1.0 - ign, fa, fb) if ign < 1.0 else 0.0
                q = state[4, i] * fb
                if q < _FOLD:
                    state[1, i] += math.log(q)
                    q = 1.0
                state[4, i] = q
            else:
                fc = fa                # m_I' = 1 - m_E' when m_O' = 0
            q = state[3, i] * fa
            if q < _FOLD:
                state[0, i] += math.log(q)
                q = 1.0
            state[3, i] = q
            q = state[5, i] * fc
            if q < _FOLD:
                state[2, i] += math.log(q) if q > 0.0 else -math.inf
                q = 1.0
            state[5, i] = q
            count[i] += 1 if (mo > 0.0) | (me > 0.0) else 0


@njit(cache=True)
def _apply(state, offsets, count, scratch, mark_scan, mark_owner, cell, dx, dy, m_o, m_e, t, model, cone, n, j,
           mode, scan_id, evaluated):
    """Evidence of the n listed cells (unless ``evaluated``: m_o, m_e hold it), then the pass's
    work for beam j: mark the occupied ones (MARK), or update the state (FUSE; FUSE_SAFE with no
    emptiness where another reading of the scan marked). The arrays come one by one (unpacking
    them from named tuples in this hot call cost up to a third of the run)."""
    if not evaluated:
        cell_list_evidence(m_o, m_e, t, n, dx, dy, cone.c, cone.s, cone.hf, cone.tan_hf, cone.wide,
                           cone.reach2, cone.inner2, cone.r, cone.echo, model.k_e, model.k_o, model.dr,
                           model.profile, model.rho_v)
    if mode == MARK:
        for k in range(n):
            if m_o[k] > 0.0:
                i = cell[k]
                if mark_scan[i] != scan_id:
                    mark_scan[i] = scan_id
                    mark_owner[i] = j
                elif mark_owner[i] != j:
                    mark_owner[i] = -1
        return
    if mode == FUSE_SAFE:
        for k in range(n):
            i = cell[k]
            if mark_scan[i] == scan_id and mark_owner[i] != j:
                m_e[k] = 0.0
    rules = model.rules
    if rules.shape[0] == 1:
        list_update(state, count, rules[0], model.lams[0], n, cell, m_o, m_e, t)
        return
    for q in range(rules.shape[0]):    # every rule fused at once takes the same list (counted once)
        list_update(state[offsets[q]:offsets[q + 1]], count if q == 0 else scratch, rules[q], model.lams[q], n, cell,
                    m_o, m_e, t)


@njit(cache=True, inline='always')
def line_coefficients(c, s, t):
    """Per-beam constants of :func:`line_bounds` for a cone along (c, s) of half-angle atan(t):
    the ratios that turn a line's offset into its bounds (NaN where a denominator is 0)."""
    k1 = s + t * c
    k2 = s - t * c
    return (-s / c if c != 0.0 else math.nan, (c - t * s) / k1 if k1 != 0.0 else math.nan,
            (c + t * s) / k2 if k2 != 0.0 else math.nan)


@njit(cache=True, inline='always')
def line_bounds(v, c, s, t, p, reach2):
    """The offsets u along a line at offset v across it (u: x, v: y for a row) that a cone along
    (c, s) of half-angle atan(t) and squared reach reach2 can cover: along = u c + v s > 0,
    |across| <= along t, u^2 + v^2 <= reach2; ``p``: line_coefficients(c, s, t). Returns
    (lo, hi), lo > hi when none; t < 0: no angular limit (cones wider than 160 degrees). A
    column is the same with (c, s) swapped. The bounds are only used widened (columns()), so
    products with the ratios serve as well as the quotients."""
    half2 = reach2 - v * v
    if half2 < 0.0:
        return 1.0, -1.0
    half = math.sqrt(half2)
    lo = -half
    hi = half
    if t < 0.0:
        return lo, hi
    # along > 0:  u c > -v s
    if c > 0.0:
        lo = max(lo, v * p[0])
    elif c < 0.0:
        hi = min(hi, v * p[0])
    elif v * s <= 0.0:
        return 1.0, -1.0
    # across - along t <= 0:  u (s + t c) >= v (c - t s)
    k = s + t * c
    if k > 0.0:
        lo = max(lo, v * p[1])
    elif k < 0.0:
        hi = min(hi, v * p[1])
    elif v * (c - t * s) > 0.0:
        return 1.0, -1.0
    # -across - along t <= 0:  u (s - t c) <= v (c + t s)
    k = s - t * c
    if k > 0.0:
        hi = min(hi, v * p[2])
    elif k < 0.0:
        lo = max(lo, v * p[2])
    elif v * (c + t * s) < 0.0:
        return 1.0, -1.0
    return lo, hi


@njit(cache=True, inline='always')
def columns(lo, hi, bx, gx, inv_res, n):
    """Local indices (k0, k1) of the cells whose centres' offsets u = (gx + k) / inv_res + bx lie in
    [lo, hi], widened by _SPAN_MARGIN cells each side (they cover the product's rounding) and
    clipped to [0, n - 1]; k1 < k0 when none."""
    if lo > hi:
        return 0, -1
    f0 = min(max((lo - bx) * inv_res - gx - _SPAN_MARGIN, -1.0), float(n))
    f1 = min(max((hi - bx) * inv_res - gx + _SPAN_MARGIN, -1.0), float(n))
    return max(int(math.ceil(f0)), 0), min(int(math.floor(f1)), n - 1)


@njit(cache=True, inline='always')
def _spans(v, c, s, t, p, reach2, inner2):
    """The one or two (lo, hi) pieces of a line in the cone; the second, with an inner radius
    (MARK passes), is what lies beyond the chord nearer than it."""
    lo, hi = line_bounds(v, c, s, t, p, reach2)
    if inner2 > v * v and lo <= hi:
        cut = math.sqrt(inner2 - v * v)
        return lo, min(hi, -cut), max(lo, cut), hi
    return lo, hi, 1.0, -1.0


@njit(cache=True, inline='always')
def _direct_lanes(free, m_o, m_e, cell, at, base, step, g0, res, offset, v, by_rows, c, s, tan_hf, inv_hf, reach2,
                  inner2, r, echo, k_e, k_o, dr, inv_dr, profile, limit2):
    """Evidence and flat index of LANES cells of a line from list position ``at`` on (a loop of
    constant length, vectorised whole; cells past the line's end are written, not counted), with
    the whole model or, when ``free``, its square-root-free form (:func:`_free_model` up to limit2)."""
    for q in range(np.uint64(LANES)):
        u = (g0 + q) * res + offset
        x = u if by_rows else v
        y = v if by_rows else u
        along = x * c + y * s
        across = y * c - x * s
        z = across / along if along > 0.0 else 0.0
        tq = small_atan(min(max(z, -tan_hf), tan_hf))
        in_cone = (along > 0.0) & (abs(across) <= along * tan_hf)
        rho2 = x * x + y * y
        if free:
            m_o[at + q], m_e[at + q] = _free_model(tq, rho2, in_cone, inv_hf, reach2, inner2, k_e, k_o, limit2)
        else:
            m_o[at + q], m_e[at + q] = _model(tq, rho2, in_cone, inv_hf, reach2, inner2, r, echo, k_e, k_o, dr,
                                              inv_dr, profile)
        cell[at + q] = base + q * step


@njit(cache=True)
def _beam(grid, beams, model, marks, lists, j, mode, scan_id, row_lo, row_hi):
    """One pass (FUSE, MARK or FUSE_SAFE) over the cells of beam j in rows [row_lo, row_hi).

    A cell belongs to the beam when its centre is within the cone (|t| <= fov/2) and within
    r + delta_r of the sensor (max_range for a no-echo beam); MARK needs only the occupied band
    [r - delta_r, r + delta_r], so its lines are listed without the part nearer than r - delta_r.
    The cone's box is walked along its longer side: row by row, or column by column for a box
    taller than it is wide (the same cells with the same numbers, fewer and longer lines).
    ``geom[j]``: cos and sin of the yaw, tan of the half-angle (for the series, and for the
    spans); ``boxes[j]``: the beam's box and its occupied band's (see :func:`fuse_kernel`).
    A listed cell's offsets from the sensor are (global index + 0.5) res + anchor - sensor in
    each axis, so a grown grid computes bitwise what a pre-sized one does.
    """
    geom, boxes = beams.geom, beams.boxes
    ox, oy, res, col0, row0, cols = grid.ox, grid.oy, grid.res, grid.col0, grid.row0, grid.cols
    k_e, k_o, dr, profile, rho_v = model.k_e, model.k_o, model.dr, model.profile, model.rho_v
    cell, dx_list, dy_list, m_o, m_e, t_list = lists.cell, lists.dx, lists.dy, lists.m_o, lists.m_e, lists.t
    state, offsets, count, scratch = grid.state, grid.offsets, grid.count, grid.scratch
    mark_scan, mark_owner = marks.scan, marks.owner
    if mode == MARK and not beams.echo[j]:
        return
    rj = beams.r[j]
    ej = beams.echo[j]
    reach = rj + dr if ej else rj
    inner = rj - dr if mode == MARK and rj - dr > 0.0 else 0.0
    inner2 = inner * inner
    hf = beams.half_fov[j]
    c = geom[j, 0]
    s = geom[j, 1]
    tan_hf = geom[j, 2]
    t_span = geom[j, 3]
    wide = hf > SMALL_ATAN_LIMIT
    b = 4 if mode == MARK else 0
    r0 = max(boxes[j, b], row_lo)
    r1 = min(boxes[j, b + 1], row_hi - 1)
    c0 = boxes[j, b + 2]
    c1 = boxes[j, b + 3]
    if r1 < r0 or c1 < c0:
        return
    bx = ox - beams.sx[j]
    by = oy - beams.sy[j]
    inv_res = 1.0 / res
    inv_dr = 1.0 / dr
    inv_hf = 1.0 / hf
    direct = not wide and rho_v <= 0.0     # evidence computed as the cells are listed (else over the list)
    limit2 = sqrt_below(rj) if not ej else math.inf    # the free form's rho < r (no echo), or no limit
    near = (1.0 - _FREE_MARGIN) * (rj - dr)
    free2 = near * near if ej and rj - dr > 1e-3 * rj else -1.0
    reach2 = reach * reach
    cone = Cone(c, s, hf, tan_hf, wide, reach2, inner2, rj, ej)
    by_rows = r1 - r0 <= c1 - c0
    if by_rows:                      # lines are rows: u along them is x, v across is y
        p = line_coefficients(c, s, t_span)
        cu, su = c, s
        first, last = r0, r1
        v_first, v_offset = row0 + 0.5, by
        g_start, width, offset = col0 + c0 + 0.5, c1 - c0 + 1, bx
        step = np.uint64(1)
    else:                            # columns: u is y, v is x
        p = line_coefficients(s, c, t_span)
        cu, su = s, c
        first, last = c0, c1
        v_first, v_offset = col0 + 0.5, bx
        g_start, width, offset = row0 + r0 + 0.5, r1 - r0 + 1, by
        step = np.uint64(cols)
    n = 0
    for line in range(first, last + 1):
        v = (v_first + line) * res + v_offset          # the line's offset across (exact index sums)
        lo, hi, lo2, hi2 = _spans(v, cu, su, t_span, p, reach2, inner2)
        for part in range(2):
            if part == 0:
                k0, k1 = columns(lo, hi, offset, g_start, inv_res, width)
            elif lo2 <= hi2:
                k0, k1 = columns(lo2, hi2, offset, g_start, inv_res, width)
            else:
                break
            while k0 <= k1:
                if n > CELLS - LANES:
                    _apply(state, offsets, count, scratch, mark_scan, mark_owner, cell, dx_list, dy_list, m_o, m_e,
                           t_list, model, cone, n, j, mode, scan_id, direct)
                    n = 0
                # LANES cells from k0 on, whatever the line's length (a loop of constant length, vectorised
                # whole); the cells past its end are written but not counted: the next line overwrites them
                take = min(k1 - k0 + 1, LANES)
                g0 = g_start + k0
                # unsigned indices: no negative-index wrap-around, so the loops vectorise (stores in a row)
                at = np.uint64(n)
                base = np.uint64(line * cols + c0 + k0 if by_rows else (r0 + k0) * cols + line)
                if direct:
                    # no square root for a no-echo beam, nor for a chunk surely free (rho2 at its ends, a
                    # convex function's maximum, below free2); the whole model elsewhere
                    u_a = g0 * res + offset
                    u_b = (g0 + (LANES - 1)) * res + offset
                    free = not ej or max(u_a * u_a, u_b * u_b) + v * v <= free2
                    _direct_lanes(free, m_o, m_e, cell, at, base, step, g0, res, offset, v, by_rows, c, s, tan_hf,
                                  inv_hf, reach2, inner2, rj, ej, k_e, k_o, dr, inv_dr, profile, limit2)
                else:
                    for q in range(np.uint64(LANES)):
                        u = (g0 + q) * res + offset
                        dx_list[at + q] = u if by_rows else v
                        dy_list[at + q] = v if by_rows else u
                        cell[at + q] = base + q * step
                n += take
                k0 += take
    if n:
        _apply(state, offsets, count, scratch, mark_scan, mark_owner, cell, dx_list, dy_list, m_o, m_e, t_list, model,
               cone, n, j, mode, scan_id, direct)


@njit(cache=True)
def _fuse_band(grid, beams, model, marks, scan, neighbour_safe, scan_base, row_lo, row_hi, needs):
    """Fuse every reading, in order, into the cells of rows [row_lo, row_hi) (a band passes over
    the beams whose box misses it at once; ``needs``: which neighbour-safe passes each beam needs)."""
    n = beams.sx.shape[0]
    boxes = beams.boxes
    lists = Lists(np.zeros(CELLS + LANES, dtype=np.int64), np.zeros(CELLS + LANES), np.zeros(CELLS + LANES),
                  np.zeros(CELLS + LANES), np.zeros(CELLS + LANES), np.zeros(CELLS + LANES))
    i = 0
    while i < n:
        end = i + 1
        while end < n and scan[end] == scan[i]:
            end += 1
        scan_id = scan_base + scan[i]
        if neighbour_safe and end - i > 1:
            for j in range(i, end):
                if needs[j, 0] and boxes[j, 5] >= row_lo and boxes[j, 4] < row_hi:
                    _beam(grid, beams, model, marks, lists, j, MARK, scan_id, row_lo, row_hi)
        for j in range(i, end):
            if boxes[j, 1] < row_lo or boxes[j, 0] >= row_hi:
                continue
            mode = FUSE_SAFE if neighbour_safe and needs[j, 1] else FUSE
            _beam(grid, beams, model, marks, lists, j, mode, scan_id, row_lo, row_hi)
        i = end


@njit(cache=True)
def _overlap(boxes, j, a, k, b):
    """Do boxes (r0, r1, c0, c1) boxes[j, a:a + 4] and boxes[k, b:b + 4] share a cell?"""
    return boxes[j, a] <= boxes[k, b + 1] and boxes[k, b] <= boxes[j, a + 1] and \
        boxes[j, a + 2] <= boxes[k, b + 3] and boxes[k, b + 2] <= boxes[j, a + 3]


_HULL_LIMIT = math.radians(60.0)    # cones up to 120 degrees get a polygon hull; wider ones their box alone
_HULL_MARGIN = 1e-6                 # metres a hull is widened by: far beyond the rounding of a cell's tests


@njit(cache=True, inline='always')
def _hull(sx, sy, c, s, hf, inner, outer, hulls, j, h):
    """Into hulls[j, h]: a convex pentagon (points 0:5) holding the part of a cone (apex (sx, sy),
    axis (c, s), half-angle hf <= _HULL_LIMIT) between radii inner and outer (the edges' points at
    both radii and the meeting point of the outer arc's end tangents; the inner points coincide at
    the apex when inner = 0), then its edges' unit normals (5:10; zero for the apex's zero edge)."""
    ch = math.cos(hf)
    c0, s0, c1, s1 = _edge_directions(c, s, ch, math.sin(hf))
    tip = outer / ch
    poly = hulls[j, h]
    poly[0, 0], poly[0, 1] = sx + inner * c0, sy + inner * s0
    poly[1, 0], poly[1, 1] = sx + outer * c0, sy + outer * s0
    poly[2, 0], poly[2, 1] = sx + tip * c, sy + tip * s
    poly[3, 0], poly[3, 1] = sx + outer * c1, sy + outer * s1
    poly[4, 0], poly[4, 1] = sx + inner * c1, sy + inner * s1
    for e in range(5):
        nx = poly[(e + 1) % 5, 1] - poly[e, 1]
        ny = poly[e, 0] - poly[(e + 1) % 5, 0]
        norm = math.sqrt(nx * nx + ny * ny)
        poly[5 + e, 0] = nx / norm if norm > 1e-12 else 0.0
        poly[5 + e, 1] = ny / norm if norm > 1e-12 else 0.0


@njit(cache=True, inline='always')
def _apart(p, q):
    """Do the convex pentagons of :func:`_hull` lie more than _HULL_MARGIN apart along one of
    their edges' normals (separating axes)?"""
    for a in range(2):
        axes = p if a == 0 else q
        for e in range(5, 10):
            nx = axes[e, 0]
            ny = axes[e, 1]
            p_lo = p_hi = p[0, 0] * nx + p[0, 1] * ny
            q_lo = q_hi = q[0, 0] * nx + q[0, 1] * ny
            for k in range(1, 5):
                u = p[k, 0] * nx + p[k, 1] * ny
                w = q[k, 0] * nx + q[k, 1] * ny
                p_lo, p_hi = min(p_lo, u), max(p_hi, u)
                q_lo, q_hi = min(q_lo, w), max(q_hi, w)
            if p_hi + _HULL_MARGIN < q_lo or q_hi + _HULL_MARGIN < p_lo:
                return True
    return False


@njit(cache=True, parallel=True)
def _hulls(sx, sy, geom, half_fov, r, echo, dr):
    """Every beam's two hulls (:func:`_hull`): [j, 0] its occupied band (echoes), [j, 1] its cone."""
    n = sx.shape[0]
    hulls = np.zeros((n, 2, 10, 2))
    for j in prange(n):
        if half_fov[j] <= _HULL_LIMIT:
            reach = r[j] + dr if echo[j] else r[j]
            if echo[j]:
                _hull(sx[j], sy[j], geom[j, 0], geom[j, 1], half_fov[j], max(r[j] - dr, 0.0), reach, hulls, j, 0)
            _hull(sx[j], sy[j], geom[j, 0], geom[j, 1], half_fov[j], 0.0, reach, hulls, j, 1)
    return hulls


@njit(cache=True, inline='always')
def _reaches(boxes, hulls, half_fov, j, k):
    """Can echo j's occupied band [r - dr, r + dr] share a cell with beam k's cone? Their boxes
    first, then, for cones up to _HULL_LIMIT, their hulls (no cell's centre lies in both when the
    hulls are apart, so leaving the passes out changes nothing)."""
    if not _overlap(boxes, j, 4, k, 0):
        return False
    if half_fov[j] > _HULL_LIMIT or half_fov[k] > _HULL_LIMIT:
        return True
    return not _apart(hulls[j, 0], hulls[k, 1])


@njit(cache=True, parallel=True)
def _neighbour_needs(boxes, echo, scan, hulls, half_fov, needs):
    """needs[j] = (mark, safe): whether beam j's marks can reach another beam of its scan, and
    whether another beam's marks can reach beam j (:func:`_reaches`). ``boxes[j]``: the beam's
    box, then its occupied band's box (the cells a MARK pass visits). A pass is left out only where
    no cell could differ; scans of more than 64 readings get both passes everywhere."""
    n = scan.shape[0]
    starts = np.flatnonzero(np.diff(scan)) + 1
    edges = np.empty(starts.shape[0] + 2, dtype=np.int64)
    edges[0] = 0
    edges[1:-1] = starts
    edges[-1] = n
    for g in prange(edges.shape[0] - 1):
        i, end = edges[g], edges[g + 1]
        for j in range(i, end):
            if end - i > 64:
                needs[j, 0] = echo[j]
                needs[j, 1] = True
                continue
            if not echo[j]:
                continue
            for k in range(i, end):
                if k != j and _reaches(boxes, hulls, half_fov, j, k):
                    needs[j, 0] = True
                    needs[k, 1] = True


@njit(cache=True)
def _band_edges(boxes, rows, bands):
    """Row edges of ``bands`` bands of about equal work: each beam's box spreads its area over
    its rows (a band's time is close to the cells its rows list), cut at equal shares of the total.
    Any edges give bitwise the same result; these only balance the threads (no work: even rows)."""
    edges = np.zeros(bands + 1, dtype=np.int64)
    edges[bands] = rows
    if bands == 1:
        return edges
    diff = np.zeros(rows + 1)
    for j in range(boxes.shape[0]):
        r0, r1, c0, c1 = boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3]
        if r1 >= r0 and c1 >= c0:
            w = float(c1 - c0 + 1) + 8.0       # the columns listed per row, plus a row's own cost
            diff[r0] += w
            diff[r1 + 1] -= w
    total = 0.0
    work = np.empty(rows)
    level = 0.0
    for i in range(rows):
        level += diff[i]
        work[i] = level
        total += level
    if total <= 0.0:
        for k in range(1, bands):
            edges[k] = rows * k // bands
        return edges
    b = 1
    acc = 0.0
    for i in range(rows):
        acc += work[i]
        while b < bands and acc >= total * b / bands:
            edges[b] = i + 1
            b += 1
    for k in range(b, bands):
        edges[k] = rows
    return edges


@njit(cache=True, parallel=True)
def beam_geometry(sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0, rows, cols, dr):
    """Per beam: ``geom`` (cos and sin of the yaw, tan of the half-angle for the series and for the
    spans) and ``boxes`` (local r0, r1, c0, c1 of the beam's box, then of its occupied band's)."""
    n = sx.shape[0]
    geom = np.empty((n, 4))                             # cos yaw, sin yaw, tan for the series, for the spans
    boxes = np.full((n, 8), -1, dtype=np.int64)       # beam box, band box (r0, r1, c0, c1)
    inv_res = 1.0 / res
    # the half-angle's functions, computed once for the batch's first (usually the only) half-angle
    hf_first = half_fov[0] if n else 0.0
    first = np.array([math.tan(min(hf_first, SMALL_ATAN_LIMIT)), math.tan(hf_first), math.cos(hf_first),
                      math.sin(hf_first)])
    for j in prange(n):
        hf = half_fov[j]
        same = hf == hf_first
        tan_hf = first[0] if same else math.tan(min(hf, SMALL_ATAN_LIMIT))
        c = math.cos(syaw[j])
        s = math.sin(syaw[j])
        geom[j, 0] = c
        geom[j, 1] = s
        geom[j, 2] = tan_hf
        geom[j, 3] = tan_hf if hf <= SMALL_ATAN_LIMIT else \
            ((first[1] if same else math.tan(hf)) if hf < SPAN_LIMIT else -1.0)
        reach = r[j] + dr if echo[j] else r[j]
        inner = (r[j] - dr if r[j] - dr > 0.0 else 0.0) if echo[j] else -1.0
        _cone_boxes(ox, oy, inv_res, col0, row0, rows, cols, sx[j], sy[j], syaw[j], c, s,
                    first[2] if same else math.cos(hf), first[3] if same else math.sin(hf), hf, inner, reach, boxes, j)
    return geom, boxes


@njit(cache=True)
def _passes(sx, sy, geom, boxes, r, echo, half_fov, scan, dr, neighbour_safe):
    """needs (n, 2): the neighbour-safe passes (mark, safe) each beam gets (none when off)."""
    needs = np.zeros((sx.shape[0], 2), dtype=np.bool_)
    if neighbour_safe:
        _neighbour_needs(boxes, echo, scan, _hulls(sx, sy, geom, half_fov, r, echo, dr), half_fov, needs)
    return needs


@njit(cache=True)
def passes_needed(sx, sy, syaw, r, echo, half_fov, scan, ox, oy, res, col0, row0, rows, cols, dr):
    """Which neighbour-safe passes each beam of a batch gets, (n, 2): (mark, safe), as fuse_kernel
    decides them (:func:`_neighbour_needs`; for tests and diagnostics)."""
    geom, boxes = beam_geometry(sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0, rows, cols, dr)
    return _passes(sx, sy, geom, boxes, r, echo, half_fov, scan, dr, True)


@njit(cache=True, parallel=True)
def fuse_kernel(state, offsets, count, rules, lams, sx, sy, syaw, r, echo, half_fov, scan, ox, oy, res, col0, row0,
                k_e, k_o, dr, profile, rho_v, neighbour_safe, scan_base, mark_scan, mark_owner, bands):
    """Fuse readings (sensor poses, ranges, echo flags, model half-angles, scan ids) into the
    states of one or more rules (``state``: their (layers, rows * cols), rule q's layers
    offsets[q]:offsets[q + 1]; ``rules``, ``lams``: their rule ids and Dombi lambdas), their count
    (rows, cols) and neighbour-safe marks,
    split into ``bands`` bands of rows (one per thread). The rules share every cone's listing and
    evidence; each gets the updates a single-rule run gives it, in the same order."""
    rows, cols = count.shape
    count_flat = count.reshape(rows * cols)
    scratch = np.zeros(rows * cols if rules.shape[0] > 1 else 1, dtype=count.dtype)   # the later rules' counts
    scan_flat = mark_scan.reshape(rows * cols)
    owner_flat = mark_owner.reshape(rows * cols)
    geom, boxes = beam_geometry(sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0, rows, cols, dr)
    needs = _passes(sx, sy, geom, boxes, r, echo, half_fov, scan, dr, neighbour_safe)
    grid = Grid(state, offsets, count_flat, scratch, ox, oy, res, col0, row0, cols)
    beams = Beams(sx, sy, r, echo, half_fov, geom, boxes)
    model = Model(rules, lams, k_e, k_o, dr, profile, rho_v)
    marks = Marks(scan_flat, owner_flat)
    edges = _band_edges(boxes, rows, bands)
    for b in prange(bands):
        _fuse_band(grid, beams, model, marks, scan, neighbour_safe, scan_base, edges[b], edges[b + 1], needs)
