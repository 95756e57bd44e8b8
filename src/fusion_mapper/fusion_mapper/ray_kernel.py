"""Laser beams as rays (numba, cached on disk; one thread, or two for large batches): every cell
a beam passes through, the inverse model on its axis, each scan's cells updated once.

A beam from the sensor at angle ``yaw`` with range r is traced cell by cell (Amanatides and Woo's
traversal, in the grid's global lattice indices, so a grown grid and one pre-sized to it see the
same cells) up to r + delta_r, or to r for a beam that clears (no return). Each cell gets the
model of :func:`fusion_mapper.sensor_model.cell_evidence` on the beam's axis (h = 1) at the
distance of its centre, as the cone model does; the cell that holds an echo's end point is the
hit, occupied with the full k_O wherever in it the point lies. Within one scan (readings with one scan id), as
OctoMap inserts a scan: a cell several beams pass gets one update, the largest m_O and m_E any
of them gives it, and a cell where some beam of the scan ends (its hit) gets no emptiness from
the others (the beams that graze a wall on their way through a doorway cannot erase it). Then the
rule's update (:func:`fusion_mapper.updates.update_by_id`) applies each cell's evidence once.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from .sensor_model import cell_evidence
from .tiles import cell_index
from .updates import update_by_id

_STEP_LIMIT = 1 << 22        # cells one ray may step through (a guard; a 400 m ray at 0.1 m is 8,000)
_HALF_DIAGONAL = 0.7071067811865476 + 1e-12


@njit(cache=True)
def _trace(sx, sy, yaw, r, echo, ox, oy, res, col0, row0, rows, cols, tcols, k_e, k_o, dr, profile, rho_v, sid,
           mark_scan, mark_owner, cell, m_o, m_e, hit, k):
    """Append the cells of one ray to the scan's list (``k`` cells so far): a cell the scan has
    already listed keeps the largest evidence. Returns the new length."""
    c, s = math.cos(yaw), math.sin(yaw)
    length = r + dr if echo else r
    gx = (sx - ox) / res              # position in global cell units
    gy = (sy - oy) / res
    ix = math.floor(gx)
    iy = math.floor(gy)
    step_x = 1 if c > 0.0 else -1
    step_y = 1 if s > 0.0 else -1
    # distance (in metres along the ray) to the first vertical / horizontal cell edge, and between them
    t_dx = res / abs(c) if c != 0.0 else math.inf
    t_dy = res / abs(s) if s != 0.0 else math.inf
    t_x = ((ix + 1 - gx) if c > 0.0 else (gx - ix)) * t_dx if c != 0.0 else math.inf
    t_y = ((iy + 1 - gy) if s > 0.0 else (gy - iy)) * t_dy if s != 0.0 else math.inf
    inv_dr = 1.0 / dr
    # the cell holding the end point is the hit: occupied with the model's full k_O (echoes only)
    end_x = math.floor(gx + r * c / res) if echo else -(1 << 62)
    end_y = math.floor(gy + r * s / res) if echo else -(1 << 62)
    # a cell the ray leaves before this distance has its centre surely nearer than r - delta_r (the
    # centre is within half a diagonal of the exit point; 1e-9 r of margin for rounding): free, no root
    surely_free = (r - dr if echo else r) - _HALF_DIAGONAL * res - 1e-9 * r if rho_v == 0.0 else -1.0
    t = 0.0
    steps = 0
    while t <= length and steps < _STEP_LIMIT:
        lc = ix - col0
        lr = iy - row0
        if 0 <= lc < cols and 0 <= lr < rows:
            end = ix == end_x and iy == end_y
            if min(t_x, t_y) < surely_free and not end:
                mo, me = 0.0, k_e
            else:
                px = ox + (ix + 0.5) * res - sx
                py = oy + (iy + 0.5) * res - sy
                rho = math.sqrt(px * px + py * py)
                mo, me = cell_evidence(0.0, rho, r, echo, 0.0, k_e, k_o, dr, inv_dr, profile)
                if end:
                    mo = k_o
                if rho_v > 0.0:
                    att = 0.5 * (1.0 + math.tanh(2.0 * (rho_v - rho)))
                    mo *= att
                    me *= att
            if mo > 0.0 or me > 0.0:
                i = cell_index(lr, lc, tcols)
                if mark_scan[i] != sid:
                    mark_scan[i] = sid
                    mark_owner[i] = k
                    cell[k] = i
                    m_o[k] = mo
                    m_e[k] = me
                    hit[k] = end
                    k += 1
                else:
                    j = mark_owner[i]
                    m_o[j] = max(m_o[j], mo)
                    m_e[j] = max(m_e[j], me)
                    hit[j] = hit[j] or end
        if t_x < t_y:
            t = t_x
            t_x += t_dx
            ix += step_x
        else:
            t = t_y
            t_y += t_dy
            iy += step_y
        steps += 1
    return k


@njit(cache=True, nogil=True)
def trace_scans(sx, sy, yaw, r, echo, scan, b0, b1, ox, oy, res, col0, row0, rows, cols, tcols, k_e, k_o, dr,
                profile, rho_v, scan_base, mark_scan, mark_owner, cell, m_o, m_e, hit):
    """List the cells of beams b0 <= b < b1 (whole scans, ``scan`` ids non-decreasing) into
    ``cell``, ``m_o``, ``m_e``: each scan's cells once (the largest evidence its beams give), no
    emptiness where one of its beams ends; marks use scan ids from ``scan_base`` (never reused).
    Returns the number listed (the buffers hold :func:`capacities` of the beams)."""
    k = 0
    start = b0
    while start < b1:
        end = start
        while end < b1 and scan[end] == scan[start]:
            end += 1
        sid = scan_base + scan[start]
        first = k
        for b in range(start, end):
            k = _trace(sx[b], sy[b], yaw[b], r[b], echo[b], ox, oy, res, col0, row0, rows, cols, tcols, k_e, k_o, dr,
                       profile, rho_v, sid, mark_scan, mark_owner, cell, m_o, m_e, hit, k)
        for j in range(first, k):
            if hit[j]:                    # a beam of this scan ended here: no emptiness from the others
                m_e[j] = 0.0
        start = end
    return k


@njit(cache=True, nogil=True)
def apply_listed(state, count, rule, lam, n, cell, m_o, m_e, t):
    """The rule's update of the n listed cells, in list order (scan after scan)."""
    update_by_id(rule, state, count, lam, n, cell, m_o, m_e, t)


def capacities(r: np.ndarray, echo: np.ndarray, dr: float, res: float) -> np.ndarray:
    """Cells each beam may list at most (a ray of length L crosses at most 2 L / res + 4 cells)."""
    return (2.0 * np.where(echo, r + dr, r) / res).astype(np.int64) + 4


def chunks(scan: np.ndarray, caps: np.ndarray, most: int) -> list[tuple[int, int]]:
    """Runs [b0, b1) of whole scans whose capacities add up to at most ``most`` (a scan larger
    than that is a run of its own)."""
    n = len(scan)
    starts = np.flatnonzero(np.r_[True, scan[1:] != scan[:-1]])       # each scan's first beam
    before = np.r_[0, np.cumsum(caps)]                                 # capacity before each beam
    bounds = np.r_[starts, n]
    runs = []
    k = 0
    while k < len(starts):
        # the last scan boundary within ``most`` of this run's start (at least one scan)
        stop = int(np.searchsorted(before[bounds], before[bounds[k]] + most, side='right')) - 1
        stop = max(stop, k + 1)
        runs.append((int(bounds[k]), int(bounds[stop])))
        k = stop
    return runs


CHUNK_CELLS = 1 << 19        # cells listed per run of scans (12.5 MiB of lists)
PIPELINE_CELLS = 1 << 21     # a batch that may list more than this is traced and updated on two threads
_helper: ThreadPoolExecutor | None = None


def fuse_rays(state, count, rule, lam, sx, sy, yaw, r, echo, scan, lattice, k_e, k_o, dr, profile, rho_v, scan_base,
              mark_scan, mark_owner, threads: int = 1) -> None:
    """Fuse rays scan by scan (``scan`` ids non-decreasing) into the tiled ``state`` of one rule
    (layers, cells; :mod:`.tiles`) and ``count``; ``lattice``: (ox, oy, res, col0, row0, rows,
    cols, tcols). In runs of whole scans: each run's cells listed (:func:`trace_scans`), then
    updated (:func:`apply_listed`); with ``threads`` > 1 the next run is listed while the last is
    updated (the listing writes only the marks, the update only state and count: the same updates
    in the same order, bit for bit a one-thread run)."""
    global _helper
    ox, oy, res = lattice[:3]
    caps = capacities(r, echo, dr, res)
    runs = chunks(scan, caps, CHUNK_CELLS)
    size = max(int(caps[b0:b1].sum()) for b0, b1 in runs)
    two = threads > 1 and len(runs) > 1 and int(caps.sum()) > PIPELINE_CELLS
    lists = [(np.empty(size, dtype=np.int64), np.empty(size), np.empty(size), np.empty(size, dtype=np.bool_),
              np.empty(size)) for _ in range(2 if two else 1)]
    if two and _helper is None:
        _helper = ThreadPoolExecutor(1, thread_name_prefix='rays')
    pending = None
    for i, (b0, b1) in enumerate(runs):
        cell, m_o, m_e, hit, t = lists[i % len(lists)]
        n = trace_scans(sx, sy, yaw, r, echo, scan, b0, b1, *lattice, k_e, k_o, dr,  # type: ignore[call-arg]
                        profile, rho_v, scan_base, mark_scan, mark_owner, cell, m_o, m_e, hit)
        if pending is not None:
            pending.result()
        if two and _helper is not None:
            pending = _helper.submit(apply_listed, state, count, rule, lam, n, cell, m_o, m_e, t)
        else:
            apply_listed(state, count, rule, lam, n, cell, m_o, m_e, t)
    if pending is not None:
        pending.result()
