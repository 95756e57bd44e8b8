"""The fusion kernel: every reading's cone rasterised into a list of cells, the sensor model
evaluated over the list, the rule's update applied cell by cell (numba, cached on disk).

Work per reading, in order:

1. the cone's box and, line by line, the cells it can cover (:mod:`.raster`), appended to a list;
2. m_O, m_E of every listed cell (:mod:`.evidence`, in loops the compiler vectorises: for narrow
   cones as each line is listed, 16 cells at a time);
3. the rule's update of each listed cell (:mod:`.updates`; :mod:`.grids` explains the state each
   rule keeps), after the neighbour-safe passes' work on the list (:mod:`.neighbours`).

A list holds at most ``CELLS`` cells; a longer cone is done in pieces (each cell is in one).
No fast-math: every operation is IEEE, so a cell's value depends only on its reading and its
position, never on where the vectoriser puts it in a list, on list pieces or on threads.

Threads: the grid is cut into bands of rows of about equal work (from the beams' boxes), one per
thread; each band sees every reading in the same order, so every cell gets the same updates in
the same order as in a serial run (the result is bitwise independent of the thread count).

Compiling: each rule has entry points of its own (a band of one rule's grid), its rule id a
compile-time constant that picks the rule's update (:func:`~.updates.rule_update`), so a grid
compiles its own rule alone, the first time it fuses; a second one per rule for any cone (wide
cones and attenuation: their evaluation over the list, :func:`~.evidence.evaluate_list`) compiles
only if such a batch comes. The geometry and the neighbour-safe decisions are entry points of their
own, called from Python; nothing is numba-parallel (the parts run on Python threads in nogil code).
Each compiles in seconds and caches on its own (README, "Speed"); the parts specialised by a
compile-time constant are not cached alone (numba's cache is not safe for two processes saving
two signatures of one function at once), only the entry points that hold them.
"""
from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import NamedTuple

import numpy as np
from numba import njit

from .evidence import LANES, SMALL_ATAN_LIMIT, evaluate_list, lane_evidence
from .neighbours import FUSE, FUSE_SAFE, MARK, mark_cells, neighbour_needs, new_hulls, protect_cells
from .raster import beam_geometry, columns, lane_offsets, line_coefficients, new_geometry, spans
from .tiles import col_part, row_part
from .updates import BAYES, DEMPSTER_SHAFER, EVERY_RULE, FUZZY_DOMBI, FUZZY_MAX, rule_update

CELLS = 1024                    # cells listed at once (per thread)


class Lattice(NamedTuple):
    """Where the grid's cells are: cell (row, col) has its centre at ((col0 + col + 0.5) res + ox,
    (row0 + row + 0.5) res + oy), with global lattice indices (a grown grid computes bitwise what
    a pre-sized one does); rows x cols cells, stored in tiles, ``tcols`` tiles a row of tiles
    (:func:`~.tiles.cell_index`)."""

    ox: float
    oy: float
    res: float
    col0: int
    row0: int
    rows: int
    cols: int
    tcols: int


class Batch(NamedTuple):
    """The readings to fuse, one row per beam: sensor pose (x, y, yaw in [-pi, pi)), range ``r``
    (max_range for a no-echo beam), ``echo``, the model's half-angle, scan id (from 0, in order)."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    r: np.ndarray
    echo: np.ndarray
    half_fov: np.ndarray
    scan: np.ndarray


class Model(NamedTuple):
    """The rules fused at once (ids of :mod:`.updates`, their Dombi lambdas) and eq. 2's constants."""

    rules: np.ndarray
    lams: np.ndarray
    k_e: float
    k_o: float
    dr: float
    profile: int
    rho_v: float


class Marks(NamedTuple):
    """The neighbour-safe marks of every cell: the scan id that marked it, and the reading."""

    scan: np.ndarray
    owner: np.ndarray


class Grid(NamedTuple):
    """The rules' states (layers, cells; rule q's layers offsets[q]:offsets[q + 1]), the flat
    counts, scratch counts for the rules after the first, and the lattice."""

    state: np.ndarray
    offsets: np.ndarray
    counts: np.ndarray
    scratch: np.ndarray
    lattice: Lattice


class Beams(NamedTuple):
    """The batch with its geometry (:func:`~.raster.beam_geometry`) and its beams'
    neighbour-safe passes (:func:`~.neighbours.neighbour_needs`)."""

    batch: Batch
    geom: np.ndarray
    boxes: np.ndarray
    needs: np.ndarray


class Lists(NamedTuple):
    """The listed cells (scratch, one set per band): flat index, offsets from the sensor,
    evidence, and scratch for the evaluation and the updates."""

    cell: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    m_o: np.ndarray
    m_e: np.ndarray
    t: np.ndarray


class Cone(NamedTuple):
    """One pass's beam: axis (c, s), half-angle, its tangent for the series, wide (atan2), the
    squared reach and inner radius, range, echo, inverses, and the square-root-free limits."""

    c: float
    s: float
    hf: float
    tan_hf: float
    wide: bool
    reach2: float
    inner2: float
    r: float
    echo: bool
    inv_hf: float
    inv_dr: float
    limit2: float
    free2: float


class Walk(NamedTuple):
    """How a pass walks a beam's box: by rows (u along a line is x, v across is y) or by columns
    (u is y, v is x); the line coefficients, the axis in (u, v), the lines first..last, the
    offset across of line 0, the first cell's global index + 0.5 and the count along a line,
    the offset along, and the box's first row and column."""

    by_rows: bool
    p: tuple
    cu: float
    su: float
    first: int
    last: int
    v_first: float
    v_offset: float
    g_start: float
    width: int
    offset: float
    r0: int
    c0: int


@njit(cache=True, inline='always')
def _cone(geom, j, rj, ej, hf, dr, mode):
    """Beam j's :class:`Cone` for a pass (MARK lists only its occupied band: an inner radius)."""
    reach = rj + dr if ej else rj
    inner = rj - dr if mode == MARK and rj - dr > 0.0 else 0.0
    return Cone(geom[j, 0], geom[j, 1], hf, geom[j, 2], hf > SMALL_ATAN_LIMIT, reach * reach, inner * inner, rj, ej,
                1.0 / hf, 1.0 / dr, geom[j, 4], geom[j, 5])


@njit(cache=True, inline='always')
def _walk(lattice, geom, j, bx, by, r0, r1, c0, c1):
    """How beam j's box rows r0..r1, columns c0..c1 is walked (:class:`Walk`; bx, by: the grid's
    anchor minus the sensor): along its longer side, row by row or column by column (the same
    cells with the same numbers, fewer and longer lines)."""
    c, s = geom[j, 0], geom[j, 1]
    by_rows = r1 - r0 <= c1 - c0
    if by_rows:
        cu, su, first, last, v_first, v_offset = c, s, r0, r1, lattice.row0 + 0.5, by
        g_start, width, offset = lattice.col0 + c0 + 0.5, c1 - c0 + 1, bx
    else:
        cu, su, first, last, v_first, v_offset = s, c, c0, c1, lattice.col0 + 0.5, bx
        g_start, width, offset = lattice.row0 + r0 + 0.5, r1 - r0 + 1, by
    return Walk(by_rows, line_coefficients(cu, su, geom[j, 3]), cu, su, first, last, v_first, v_offset, g_start,
                width, offset, r0, c0)


@njit(nogil=True)
def _apply(rule, any_cone, state, offsets, count, scratch, mark_scan, mark_owner, cell, dx, dy, m_o, m_e, t, model,
           cone, n, j, mode, scan_id, evaluated):
    """Evidence of the n listed cells (unless ``evaluated``: m_o, m_e hold it; only ``any_cone``
    kernels list cells unevaluated), then the pass's work for beam j: mark the occupied ones (MARK),
    or update the state (FUSE; FUSE_SAFE with no emptiness where another reading of the scan
    marked) with the rule's update (:func:`~.updates.rule_update`). ``rule``, ``any_cone``:
    compile-time constants (so not cached on their own: a band holds them). The arrays come one
    by one (unpacking them from named tuples in this hot call cost up to a third of the run)."""
    if not evaluated:
        evaluate_list(any_cone, m_o, m_e, t, n, dx, dy, cone, model.k_e, model.k_o, model.dr, model.profile,
                      model.rho_v)
    if mode == MARK:
        mark_cells(mark_scan, mark_owner, cell, m_o, n, j, scan_id)
        return
    if mode == FUSE_SAFE:
        protect_cells(mark_scan, mark_owner, cell, m_e, n, j, scan_id)
    rule_update(rule, state, offsets, count, scratch, model.rules, model.lams, n, cell, m_o, m_e, t)


@njit(nogil=True)
def _beam(rule, any_cone, grid, beams, model, marks, lists, j, mode, scan_id, row_lo, row_hi):
    """One pass (FUSE, MARK or FUSE_SAFE) over the cells of beam j in rows [row_lo, row_hi).

    A cell belongs to the beam when its centre is within the cone (|t| <= the half-angle) and
    within r + delta_r of the sensor (max_range for a no-echo beam); MARK needs only the occupied
    band [r - delta_r, r + delta_r], so its lines are listed without the part nearer than
    r - delta_r (its box is the band's). A listed cell's offsets from the sensor are
    (global index + 0.5) res + anchor - sensor in each axis.
    """
    batch, geom, boxes = beams.batch, beams.geom, beams.boxes
    if mode == MARK and not batch.echo[j]:
        return
    b = 4 if mode == MARK else 0
    r0 = max(boxes[j, b], row_lo)
    r1 = min(boxes[j, b + 1], row_hi - 1)
    c0 = boxes[j, b + 2]
    c1 = boxes[j, b + 3]
    if r1 < r0 or c1 < c0:
        return
    state, offsets, count, scratch, lattice = grid
    cell, dx, dy, m_o, m_e, t = lists
    res, tcols = lattice.res, lattice.tcols
    inv_res = 1.0 / res
    t_span = geom[j, 3]
    cone = _cone(geom, j, batch.r[j], batch.echo[j], batch.half_fov[j], model.dr, mode)
    walk = _walk(lattice, geom, j, lattice.ox - batch.x[j], lattice.oy - batch.y[j], r0, r1, c0, c1)
    direct = not cone.wide and model.rho_v <= 0.0     # evidence computed as the cells are listed (else over the list)
    k_e, k_o, dr, profile = model.k_e, model.k_o, model.dr, model.profile
    n = np.int64(0)                  # not a literal: one compiled _apply
    for line in range(walk.first, walk.last + 1):
        v = (walk.v_first + line) * res + walk.v_offset          # the line's offset across (exact index sums)
        lo, hi, lo2, hi2 = spans(v, walk.cu, walk.su, t_span, walk.p, cone.reach2, cone.inner2)
        for part in range(2):
            if part == 1 and not lo2 <= hi2:
                break
            k0, k1 = columns(lo if part == 0 else lo2, hi if part == 0 else hi2, walk.offset, walk.g_start, inv_res,
                             walk.width)
            while k0 <= k1:
                if n > CELLS - LANES:
                    _apply(rule, any_cone, state, offsets, count, scratch, marks.scan, marks.owner, cell, dx, dy, m_o,
                           m_e, t, model, cone, n, j, mode, scan_id, direct)
                    n = np.int64(0)
                # LANES cells from k0 on, whatever the line's length (a loop of constant length, vectorised
                # whole; the cells past its end are written but not counted: the next one overwrites them);
                # unsigned indices: no negative-index wrap-around, so the loops vectorise (stores in a row)
                g0 = walk.g_start + k0
                at = np.uint64(n)
                # tiled positions (.tiles): the line's part, and the first cell's index along it
                base = row_part(line, tcols) if walk.by_rows else col_part(line)
                along = walk.c0 + k0 if walk.by_rows else walk.r0 + k0
                if direct:
                    lane_evidence(m_o, m_e, cell, at, base, along, tcols, g0, res, walk.offset, v, walk.by_rows, cone,
                                  k_e, k_o, dr, profile)
                else:
                    lane_offsets(dx, dy, cell, at, base, along, tcols, g0, res, walk.offset, v, walk.by_rows)
                take = min(k1 - k0 + 1, LANES)
                n += take
                k0 += take
    if n:
        _apply(rule, any_cone, state, offsets, count, scratch, marks.scan, marks.owner, cell, dx, dy, m_o, m_e, t,
               model, cone, n, j, mode, scan_id, direct)


@njit(nogil=True, inline='always')
def _fuse_band(rule, any_cone, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """Fuse every reading, in order, into the cells of rows [row_lo, row_hi) with the rule's
    update (a band passes over the beams whose box misses it at once); ``rule``, ``any_cone``:
    compile-time constants (:func:`_apply`); ``lists``: the band's scratch (:func:`new_lists`);
    ``safe``: neighbour-safe scans."""
    scan, echo_boxes, needs = beams.batch.scan, beams.boxes, beams.needs
    n = scan.shape[0]
    mark = np.int64(MARK)        # a run-time value: one compiled pass for every mode
    i = 0
    while i < n:
        end = i + 1
        while end < n and scan[end] == scan[i]:
            end += 1
        scan_id = scan_base + scan[i]
        if safe and end - i > 1:
            for j in range(i, end):
                if needs[j, 0] and echo_boxes[j, 5] >= row_lo and echo_boxes[j, 4] < row_hi:
                    _beam(rule, any_cone, grid, beams, model, marks, lists, j, mark, scan_id, row_lo, row_hi)
        for j in range(i, end):
            if echo_boxes[j, 1] < row_lo or echo_boxes[j, 0] >= row_hi:
                continue
            mode = FUSE_SAFE if safe and needs[j, 1] else FUSE
            _beam(rule, any_cone, grid, beams, model, marks, lists, j, mode, scan_id, row_lo, row_hi)
        i = end


# Two entry points per rule (and two for several rules together), each compiled and cached alone:
# <rule>_band for narrow cones without attenuation (sonar rings, lasers: the evidence computed as the
# cells are listed), <rule>_band_any for any cone (wide cones and attenuation evaluated over the list).
@njit(cache=True, nogil=True)
def fuzzy_max_band(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with fuzzy_max's update (eq. 5)."""
    _fuse_band(FUZZY_MAX, False, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def fuzzy_max_band_any(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with fuzzy_max's update (eq. 5), any cone."""
    _fuse_band(FUZZY_MAX, True, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def fuzzy_dombi_band(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with fuzzy_dombi's update (eq. 6)."""
    _fuse_band(FUZZY_DOMBI, False, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def fuzzy_dombi_band_any(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with fuzzy_dombi's update (eq. 6), any cone."""
    _fuse_band(FUZZY_DOMBI, True, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def bayes_band(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with bayes' update (eq. 11-12)."""
    _fuse_band(BAYES, False, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def bayes_band_any(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with bayes' update (eq. 11-12), any cone."""
    _fuse_band(BAYES, True, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def dempster_shafer_band(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with Dempster-Shafer's update (eq. 16-17)."""
    _fuse_band(DEMPSTER_SHAFER, False, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def dempster_shafer_band_any(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with Dempster-Shafer's update (eq. 16-17), any cone."""
    _fuse_band(DEMPSTER_SHAFER, True, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def every_rule_band(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with each of the model's rules updating from the same list."""
    _fuse_band(EVERY_RULE, False, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


@njit(cache=True, nogil=True)
def every_rule_band_any(grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi):
    """:func:`_fuse_band` with each of the model's rules updating from the same list, any cone."""
    _fuse_band(EVERY_RULE, True, grid, beams, model, marks, lists, safe, scan_base, row_lo, row_hi)


BANDS = {(FUZZY_MAX, False): fuzzy_max_band, (FUZZY_MAX, True): fuzzy_max_band_any,
         (FUZZY_DOMBI, False): fuzzy_dombi_band, (FUZZY_DOMBI, True): fuzzy_dombi_band_any,
         (BAYES, False): bayes_band, (BAYES, True): bayes_band_any,
         (DEMPSTER_SHAFER, False): dempster_shafer_band, (DEMPSTER_SHAFER, True): dempster_shafer_band_any,
         (EVERY_RULE, False): every_rule_band, (EVERY_RULE, True): every_rule_band_any}


def band_edges(boxes: np.ndarray, rows: int, bands: int) -> np.ndarray:
    """Row edges of ``bands`` bands of about equal work: each beam's box spreads its area over
    its rows (a band's time is close to the cells its rows list), cut at equal shares of the total.
    Any edges give bitwise the same result; these only balance the threads (no work: even rows)."""
    edges = np.zeros(bands + 1, dtype=np.int64)
    edges[bands] = rows
    if bands == 1:
        return edges
    r0, r1, c0, c1 = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    listed = (r0 >= 0) & (r1 >= r0) & (c1 >= c0)         # a box of cells of the grid
    width = (c1 - c0 + 1)[listed] + 8.0         # the columns listed per row, plus a row's own cost
    level = np.bincount(r0[listed], width, rows + 1) - np.bincount(r1[listed] + 1, width, rows + 1)
    work = np.cumsum(level[:rows])
    total = float(work.sum())
    if total <= 0.0:
        edges[1:bands] = rows * np.arange(1, bands) // bands
        return edges
    done = np.cumsum(work)
    edges[1:bands] = np.minimum(np.searchsorted(done, total * np.arange(1, bands) / bands) + 1, rows)
    return edges


def new_lists() -> Lists:
    """Scratch lists of one band (CELLS cells, plus a chunk of LANES past the end)."""
    size = CELLS + LANES
    return Lists(np.zeros(size, dtype=np.int64), np.zeros(size), np.zeros(size), np.zeros(size), np.zeros(size),
                 np.zeros(size))


_pool: ThreadPoolExecutor | None = None


def _in_threads(calls: list[Callable[[], None]]) -> None:
    """Run ``calls``, the first in this thread, the others at once on a pool of threads (the
    compiled parts are nogil)."""
    global _pool
    others = len(calls) - 1
    if others > 0 and (_pool is None or _pool._max_workers < others):
        _pool = ThreadPoolExecutor(others, thread_name_prefix='fusion')
    futures = [_pool.submit(call) for call in calls[1:]] if _pool is not None and others > 0 else []
    calls[0]()
    for future in futures:
        future.result()


def _runs(edges: np.ndarray) -> list[tuple[int, int]]:
    """The ranges [edges[k], edges[k + 1]) as ints."""
    return [(int(edges[k]), int(edges[k + 1])) for k in range(len(edges) - 1)]


def _beam_edges(scan: np.ndarray, parts: int) -> np.ndarray:
    """Edges of ``parts`` runs of about equal numbers of beams, each cut at a new scan."""
    n = scan.shape[0]
    edges = np.arange(parts + 1, dtype=np.int64) * n // parts
    for k in range(1, parts):
        while 0 < edges[k] < n and scan[edges[k]] == scan[edges[k] - 1]:
            edges[k] += 1
    return np.maximum.accumulate(edges)


def _geometry(batch: Batch, lattice: Lattice, dr: float, safe: bool, parts: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(geom, boxes, needs) of a batch (:func:`~.raster.beam_geometry`, and with ``safe``
    :func:`~.neighbours.neighbour_needs`), in ``parts`` runs of whole scans at once."""
    geom, boxes = new_geometry(batch, dr)
    needs = np.zeros((batch.x.shape[0], 2), dtype=np.bool_)
    runs = _runs(_beam_edges(batch.scan, parts))
    _in_threads([partial(beam_geometry, batch, lattice, dr, geom, boxes, lo, hi) for lo, hi in runs])
    if safe:
        _in_threads([partial(neighbour_needs, batch, geom, boxes, dr, needs, new_hulls(), lo, hi) for lo, hi in runs])
    return geom, boxes, needs


def _scans_share(scan: np.ndarray) -> bool:
    """Does some scan of the batch hold more than one reading (consecutive equal ids)?"""
    return bool(scan.shape[0] > 1 and (scan[1:] == scan[:-1]).any())


def fuse_kernel(state: np.ndarray, offsets: np.ndarray, count: np.ndarray, marks: Marks, lattice: Lattice,
                batch: Batch, model: Model, *, neighbour_safe: bool, scan_base: int, bands: int) -> None:
    """Fuse ``batch`` into the states of one or more rules (``state``: their (layers, rows * cols),
    rule q's layers offsets[q]:offsets[q + 1]; ``model.rules``, ``model.lams``: their rule ids
    and Dombi lambdas), their count (rows, cols) and neighbour-safe marks (flat), on ``bands``
    threads (bands of rows for the fusion). The rules share every cone's listing and evidence;
    each gets the updates a single-rule run gives it, in the same order."""
    safe = neighbour_safe and _scans_share(batch.scan)
    geom, boxes, needs = _geometry(batch, lattice, model.dr, safe, bands)
    rows = lattice.rows
    scratch = np.zeros(count.shape[0] if model.rules.shape[0] > 1 else 1, dtype=count.dtype)   # the later rules' counts
    grid = Grid(state, offsets, count, scratch, lattice)
    any_cone = model.rho_v > 0.0 or bool((batch.half_fov > SMALL_ATAN_LIMIT).any())
    band = BANDS[int(model.rules[0]) if model.rules.shape[0] == 1 else EVERY_RULE, any_cone]
    beams = Beams(batch, geom, boxes, needs)
    _in_threads([partial(band, grid, beams, model, marks, new_lists(), safe, int(scan_base), lo, hi)
                 for lo, hi in _runs(band_edges(boxes, rows, bands))])


def passes_needed(batch: Batch, lattice: Lattice, dr: float) -> np.ndarray:
    """Which neighbour-safe passes each beam of a batch gets, (n, 2): (mark, safe), as
    :func:`fuse_kernel` decides them (:func:`~.neighbours.neighbour_needs`; for tests and
    diagnostics)."""
    return _geometry(batch, lattice, dr, True, 1)[2]
