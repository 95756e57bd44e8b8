"""The compiled A* search of :mod:`.astar`: the per-cell search records, an indexed 4-ary
min-heap with decrease-key, the search loop and the path trace (numba, ``cache=True``, one stable
signature each)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)
# Neighbour k -> (d_row, d_col); bit k of the move mask says whether step k is allowed.
_D_ROW = (-1, -1, -1, 0, 0, 1, 1, 1)
_D_COL = (-1, 0, 1, -1, 1, -1, 0, 1)
_IS_DIAG = (True, False, True, False, False, True, False, True)
# Search status codes returned by the kernel.
_FOUND = 0
_EXHAUSTED = 1
# Every per-cell field of the search in one 32-byte record per cell (one cache line serves a
# cell): float64 [g, step] at cell_f[4 v + field] and int32 [stamp, slot, parent, moves] at
# cell_i[8 v + field] of the same buffer.
_NF, _G, _STEP = 4, 0, 1
_NI, _STAMP, _POS, _PARENT, _MOVES = 8, 4, 5, 6, 7
# Stamps are 2*query (open) and 2*query+1 (closed); restart the counter well before int32 overflow.
_MAX_QUERY = 2**30 - 2
# Shrink the heuristic by a hair so floating-point rounding can never make it inadmissible.
_H_SAFETY = 1.0 - 1e-12


@njit(cache=True, inline='always')
def _ix(i):
    """Index as uint64: numba then skips negative-index wraparound (every index here is >= 0)."""
    return np.uint64(i)


def _records(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The search records of ``n`` cells, zeroed (calloc: pages cost nothing until touched), as a
    float64 and an int32 view of one buffer."""
    cell_f = np.zeros(_NF * n, dtype=np.float64)
    return cell_f, cell_f.view(np.int32)


@njit(cache=True, inline='always')
def _sift_up(heap_f, heap_i, cell_i, slot, f, v):
    """Place cell ``v`` with key ``f`` at heap ``slot`` or above (parent of s: (s - 1) // 4),
    moving larger parents down."""
    while slot > 0:
        up = (slot - 1) >> 2
        up_f = heap_f[_ix(up)]
        if up_f <= f:
            break
        w = heap_i[_ix(up)]
        heap_f[_ix(slot)] = up_f
        heap_i[_ix(slot)] = w
        cell_i[_ix(_NI * w + _POS)] = slot
        slot = up
    heap_f[_ix(slot)] = f
    heap_i[_ix(slot)] = v
    cell_i[_ix(_NI * v + _POS)] = slot


@njit(cache=True, inline='always')
def _pop_min(heap_f, heap_i, cell_i, size):
    """Remove and return the cell with the smallest key from the heap of ``size`` entries.

    A 4-ary heap (children of slot s at 4 s + 1 .. 4 s + 4, one cache line of keys), Floyd's
    variant: walk the hole at the root down to a leaf along the smallest children, then sift the
    former last entry up from there.
    """
    top = heap_i[0]
    last = size - 1
    slot = 0
    child = 1
    while child < last:
        best = child
        best_f = heap_f[_ix(child)]
        end = min(child + 4, last)
        for c in range(child + 1, end):
            c_f = heap_f[_ix(c)]
            if c_f < best_f:
                best = c
                best_f = c_f
        w = heap_i[_ix(best)]
        heap_f[_ix(slot)] = best_f
        heap_i[_ix(slot)] = w
        cell_i[_ix(_NI * w + _POS)] = slot
        slot = best
        child = 4 * slot + 1
    _sift_up(heap_f, heap_i, cell_i, slot, heap_f[_ix(last)], heap_i[_ix(last)])
    return top


@njit(cache=True)
def _astar_kernel(cell_f, cell_i, start, goal, cols, h_scale, query, heap_f, heap_i):
    """A* from flat ``start`` to flat ``goal``; returns (status, expansions).

    Each cell's record holds [g, straight-step cost of entering it] (``cell_f``, float64; a
    diagonal costs sqrt(2) times the straight step) and [stamp, heap slot, parent, move mask]
    (``cell_i``, int32; the moves as ``_prepare`` wrote them). The records are reused across
    queries and never cleared: a cell's g/slot/parent are valid only when its stamp is
    ``2*query`` (open, in the heap) or ``2*query+1`` (closed). The open set is an indexed
    4-ary min-heap keyed by f = g + h with decrease-key, so a cell is in it at most once and
    ``heap_f``/``heap_i`` need room for one entry per cell.
    """
    open_tag = np.int32(2 * query)
    closed_tag = np.int32(2 * query + 1)
    offsets = (-cols - 1, -cols, -cols + 1, -1, 1, cols - 1, cols, cols + 1)
    inv_cols = 1.0 / cols  # row = int((u + 0.5) / cols) is exact while rows * cols << 2**52
    goal_row = goal // cols
    goal_col = goal - goal_row * cols
    diag_gain = SQRT2 - 1.0
    cell_f[_ix(_NF * start + _G)] = 0.0
    cell_i[_ix(_NI * start + _STAMP)] = open_tag
    cell_i[_ix(_NI * start + _PARENT)] = start
    heap_f[0] = 0.0
    heap_i[0] = start
    cell_i[_ix(_NI * start + _POS)] = 0
    size = 1
    expansions = 0
    while size > 0:
        u = _pop_min(heap_f, heap_i, cell_i, size)
        size -= 1
        cell_i[_ix(_NI * u + _STAMP)] = closed_tag
        expansions += 1
        if u == goal:
            return _FOUND, expansions
        g_u = cell_f[_ix(_NF * u + _G)]
        u_row = np.int64((u + 0.5) * inv_cols)
        u_col = u - u_row * cols
        moves = cell_i[_ix(_NI * u + _MOVES)]
        for k in range(8):
            if not (moves >> k) & 1:
                continue
            v = u + offsets[k]
            tag = cell_i[_ix(_NI * v + _STAMP)]
            if tag == closed_tag:
                continue  # consistent heuristic: a closed cell's g is final
            cost = cell_f[_ix(_NF * v + _STEP)]
            if _IS_DIAG[k]:
                cost *= SQRT2
            g_v = g_u + cost
            is_open = tag == open_tag
            if is_open and g_v >= cell_f[_ix(_NF * v + _G)]:
                continue
            cell_f[_ix(_NF * v + _G)] = g_v
            cell_i[_ix(_NI * v + _PARENT)] = u
            d_row = abs(u_row + _D_ROW[k] - goal_row)
            d_col = abs(u_col + _D_COL[k] - goal_col)
            f = g_v + h_scale * (max(d_row, d_col) + diag_gain * min(d_row, d_col))
            if is_open:
                _sift_up(heap_f, heap_i, cell_i, cell_i[_ix(_NI * v + _POS)], f, v)  # decrease-key
            else:
                cell_i[_ix(_NI * v + _STAMP)] = open_tag
                _sift_up(heap_f, heap_i, cell_i, size, f, v)
                size += 1
    return _EXHAUSTED, expansions


@njit(cache=True)
def _trace(cell_i, start, goal):
    """Flat indices of the path from start to goal, following the parent links back from the goal."""
    n = 1
    v = goal
    while v != start:
        v = cell_i[_ix(_NI * v + _PARENT)]
        n += 1
    path = np.empty(n, dtype=np.int64)
    v = goal
    for i in range(n - 1, -1, -1):
        path[i] = v
        v = cell_i[_ix(_NI * v + _PARENT)]
    return path
