"""8-connected grid A* on an occupancy-probability map, compiled with numba.

Cost model
----------
A step from cell ``a`` to its neighbour ``b`` costs ``step_length * (1 + w * p[b])`` where
``step_length`` is ``resolution`` for a straight step and ``resolution * sqrt(2)`` for a diagonal one,
``w`` is ``PlannerConfig.cost_weight`` and ``p[b]`` is the occupancy probability of the entered cell
(``unknown_cost_value`` for unknown cells, i.e. NaN or negative values).

Blocked cells
-------------
A cell is *lethal* if ``p >= lethal_threshold``; unknown cells are additionally blocked when
``allow_unknown`` is False. This blocked set is inflated by the robot radius: every cell whose centre
lies within ``robot_radius`` metres (inclusive) of the centre of a blocked cell is blocked too.

Corner rule
-----------
A diagonal step is forbidden if EITHER of the two side cells it passes between is blocked. This is
stricter than the common "both sides blocked" rule and keeps the robot from clipping obstacle corners.
A consequence is that diagonal steps never connect cells that are not already 4-connected, so
reachability is decided up front from 4-connected components of the free cells.

Search
------
Admissible, consistent octile heuristic scaled by ``resolution`` times the smallest step multiplier
on the map (>= 1). The numba kernel (``cache=True``, one stable signature) works on flat indices with
per-cell fields interleaved for cache locality, a precomputed move bit mask per cell (bounds, blocked
neighbours and the corner rule folded in), an indexed binary min-heap of (f, cell) with decrease-key
and a closed set, query-stamped buffers that are never cleared or reallocated between queries, and
an early exit when the goal is popped. Costs are float64 throughout.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from astar_planner.errors import PlanError, PlanningError

SQRT2 = math.sqrt(2.0)
# Neighbour k -> (d_row, d_col); bit k of the move mask says whether step k is allowed.
_D_ROW = (-1, -1, -1, 0, 0, 1, 1, 1)
_D_COL = (-1, 0, 1, -1, 1, -1, 0, 1)
_IS_DIAG = (True, False, True, False, False, True, False, True)
# Search status codes returned by the kernel.
_FOUND = 0
_EXHAUSTED = 1
# Interleaved per-cell fields: cell_f[_NF * v + field] (float64), cell_i[_NI * v + field] (int32).
_NF, _G, _STEP = 2, 0, 1
_NI, _STAMP, _POS, _PARENT, _MOVES = 4, 0, 1, 2, 3
# Stamps are 2*query (open) and 2*query+1 (closed); restart the counter well before int32 overflow.
_MAX_QUERY = 2**30 - 2
# Shrink the heuristic by a hair so floating-point rounding can never make it inadmissible.
_H_SAFETY = 1.0 - 1e-12


@dataclass(frozen=True)
class PlannerConfig:
    """Planner parameters; validated on construction (``ValueError`` names the bad parameter)."""

    lethal_threshold: float = 0.65
    cost_weight: float = 1.0
    robot_radius: float = 0.25
    allow_unknown: bool = True
    unknown_cost_value: float = 0.5

    def __post_init__(self) -> None:
        _check_number('lethal_threshold', self.lethal_threshold)
        if not 0.0 < self.lethal_threshold <= 1.0:
            raise ValueError(f'lethal_threshold must be in (0, 1], got {self.lethal_threshold!r}')
        _check_number('cost_weight', self.cost_weight)
        if self.cost_weight < 0.0:
            raise ValueError(f'cost_weight must be >= 0, got {self.cost_weight!r}')
        _check_number('robot_radius', self.robot_radius)
        if self.robot_radius < 0.0:
            raise ValueError(f'robot_radius must be >= 0 (metres), got {self.robot_radius!r}')
        if not isinstance(self.allow_unknown, (bool, np.bool_)):
            raise ValueError(f'allow_unknown must be a bool, got {self.allow_unknown!r}')
        _check_number('unknown_cost_value', self.unknown_cost_value)
        if not 0.0 <= self.unknown_cost_value <= 1.0:
            raise ValueError(f'unknown_cost_value must be in [0, 1], got {self.unknown_cost_value!r}')


def _check_number(name: str, value: object) -> None:
    """Raise ValueError unless ``value`` is a finite real number."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f'{name} must be a real number, got {value!r}')
    if not math.isfinite(float(value)):
        raise ValueError(f'{name} must be finite, got {value!r}')


@dataclass(frozen=True)
class Plan:
    """A planned path: grid cells, world points, and its length, cost and search statistics."""

    cells: np.ndarray  # (n, 2) int64 (row, col), start first, goal last
    points: np.ndarray  # (n, 2) float64 world (x, y) of the cell centres, metres
    length_m: float  # sum of step lengths
    cost: float  # sum of step costs under the planner's cost model
    expansions: int  # nodes expanded by the search (0 when no search was needed)
    time_s: float  # wall time of the query, excluding map preprocessing


def inflate(lethal_mask: np.ndarray, radius_m: float, resolution: float) -> np.ndarray:
    """Return a bool mask of the cells whose centre is within ``radius_m`` (inclusive) of a lethal centre."""
    lethal = np.asarray(lethal_mask, dtype=bool)
    if radius_m < 0.0 or resolution <= 0.0:
        raise ValueError(f'need radius_m >= 0 and resolution > 0, got {radius_m!r}, {resolution!r}')
    if not lethal.any():
        return np.zeros(lethal.shape, dtype=bool)
    radius_cells = radius_m / resolution
    if radius_cells < 1.0:
        return lethal.copy()
    dist_cells = ndimage.distance_transform_edt(~lethal)
    # Distances are sqrt of integers; the tolerance keeps e.g. 2 cells <= 0.2 m / 0.1 m exact.
    return dist_cells <= radius_cells * (1.0 + 1e-9) + 1e-9


def _move_mask(free: np.ndarray) -> np.ndarray:
    """Bit k of cell (r, c) is set when step k from (r, c) stays in the map, enters a free cell and
    (for diagonals) passes between two free side cells; blocked cells get no moves."""
    rows, cols = free.shape
    padded = np.pad(free, 1, constant_values=False)

    def shifted(d_row: int, d_col: int) -> np.ndarray:
        return padded[1 + d_row:1 + d_row + rows, 1 + d_col:1 + d_col + cols]

    mask = np.zeros((rows, cols), dtype=np.uint8)
    for k, (d_row, d_col) in enumerate(zip(_D_ROW, _D_COL, strict=True)):
        ok = free & shifted(d_row, d_col)
        if _IS_DIAG[k]:
            ok &= shifted(d_row, 0) & shifted(0, d_col)
        mask |= ok.astype(np.uint8) << np.uint8(k)
    return mask


@njit(cache=True, inline='always')
def _ix(i):
    """Index as uint64: numba then skips negative-index wraparound (every index here is >= 0)."""
    return np.uint64(i)


@njit(cache=True, inline='always')
def _sift_up(heap_f, heap_i, cell_i, slot, f, v):
    """Place cell ``v`` with key ``f`` at heap ``slot`` or above, moving larger parents down."""
    while slot > 0:
        up = (slot - 1) >> 1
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

    Floyd's variant: walk the hole at the root down to a leaf along the smaller children (one
    branch-free comparison per level), then sift the former last entry up from there.
    """
    top = heap_i[0]
    last = size - 1
    slot = 0
    child = 1
    while child < last:
        right = child + 1
        if right < last:
            child += heap_f[_ix(right)] < heap_f[_ix(child)]
        w = heap_i[_ix(child)]
        heap_f[_ix(slot)] = heap_f[_ix(child)]
        heap_i[_ix(slot)] = w
        cell_i[_ix(_NI * w + _POS)] = slot
        slot = child
        child = 2 * slot + 1
    _sift_up(heap_f, heap_i, cell_i, slot, heap_f[_ix(last)], heap_i[_ix(last)])
    return top


@njit(cache=True)
def _astar_kernel(cell_f, cell_i, start, goal, cols, h_scale, query, heap_f, heap_i):
    """A* from flat ``start`` to flat ``goal``; returns (status, expansions).

    Per-cell data is interleaved so that one cell's fields share a cache line: ``cell_f`` holds
    [g, straight-step cost of entering the cell] and ``cell_i`` [stamp, heap slot, parent, move
    mask] per cell (diagonal steps cost sqrt(2) times the straight one). The buffers are reused
    across queries: a cell's g/slot/parent are valid only when its stamp is ``2*query`` (open, in
    the heap) or ``2*query+1`` (closed), so nothing is cleared per query. The open set is an
    indexed binary min-heap keyed by f = g + h with decrease-key, so a cell is in it at most once
    and ``heap_f``/``heap_i`` need room for one entry per free cell.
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


class GridPlanner:
    """A* planner for one map: preprocesses the map once, then answers many queries cheaply.

    Step cost ``step_length * (1 + w * p[entered cell])``; blocked cells are ``p >= lethal_threshold``
    (plus unknown cells unless ``allow_unknown``) inflated by ``robot_radius``; a diagonal step is
    forbidden if EITHER side cell is blocked (stricter than the usual "both"). The search buffers
    are reused across queries, so one instance must not be queried from several threads at once.
    """

    def __init__(self, prob_map: np.ndarray, resolution: float, origin: tuple[float, float] = (0.0, 0.0),
                 config: PlannerConfig = PlannerConfig()) -> None:
        prob = np.asarray(prob_map, dtype=np.float64)
        if prob.ndim != 2 or prob.size == 0:
            raise ValueError(f'prob_map must be a non-empty 2-D array, got shape {prob.shape}')
        if prob.size >= 2**31 - 1:
            raise ValueError(f'prob_map has {prob.size} cells; at most 2**31 - 2 are supported')
        _check_number('resolution', resolution)
        if resolution <= 0.0:
            raise ValueError(f'resolution must be > 0, got {resolution!r}')
        if len(origin) != 2:
            raise ValueError(f'origin must be (x, y), got {origin!r}')
        for value in origin:
            _check_number('origin', value)
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.config = config
        self.shape = prob.shape
        self._blocked, multiplier = self._preprocess(prob)
        self._blocked.flags.writeable = False
        free = ~self._blocked
        min_mult = float(multiplier[free].min()) if free.any() else 1.0
        self._h_scale = self.resolution * min_mult * _H_SAFETY
        self._component = ndimage.label(free)[0].ravel()  # 4-connectivity suffices (see the corner rule)
        self._cell_f, self._cell_i = self._cell_buffers(free, multiplier)
        capacity = int(free.sum()) + 1  # each free cell is in the heap at most once
        self._heap_f = np.empty(capacity, dtype=np.float64)  # pages are only touched as the heap grows
        self._heap_i = np.empty(capacity, dtype=np.int32)
        self._query = 0

    def _preprocess(self, prob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the inflated blocked mask and the step-cost multiplier ``1 + w * p`` per cell."""
        cfg = self.config
        unknown = ~(prob >= 0.0)  # NaN or negative
        known_p = np.where(unknown, cfg.unknown_cost_value, prob)
        lethal = ~unknown & (prob >= cfg.lethal_threshold)
        if not cfg.allow_unknown:
            lethal |= unknown
        blocked = inflate(lethal, cfg.robot_radius, self.resolution)
        multiplier = 1.0 + cfg.cost_weight * np.where(blocked, 0.0, known_p)
        return blocked, multiplier

    def _cell_buffers(self, free: np.ndarray, multiplier: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interleaved per-cell search buffers: float64 [g, step cost], int32 [stamp, slot, parent, moves]."""
        n = free.size
        cell_f = np.zeros(_NF * n, dtype=np.float64)
        cell_f[_STEP::_NF] = self.resolution * multiplier.ravel()
        cell_i = np.zeros(_NI * n, dtype=np.int32)
        cell_i[_MOVES::_NI] = _move_mask(free).ravel()
        return cell_f, cell_i

    @property
    def blocked(self) -> np.ndarray:
        """Read-only bool mask of blocked cells (lethal, disallowed unknown, and their inflation)."""
        return self._blocked

    def cell_of(self, xy: tuple[float, float]) -> tuple[int, int]:
        """World point (x, y) in metres -> (row, col) = floor of the offset over the resolution."""
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            return -1, -1
        col = math.floor((x - self.origin[0]) / self.resolution)
        row = math.floor((y - self.origin[1]) / self.resolution)
        return row, col

    def cell_centres(self, cells: np.ndarray) -> np.ndarray:
        """World (x, y) of the centres of (row, col) cells, shape (n, 2)."""
        cells = np.asarray(cells)
        x = self.origin[0] + (cells[:, 1] + 0.5) * self.resolution
        y = self.origin[1] + (cells[:, 0] + 0.5) * self.resolution
        return np.column_stack((x, y))

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float], tolerance: float = 0.0) -> Plan:
        """Plan between two world points (metres); raises PlanningError on failure.

        ``tolerance`` (m, as GetPlan's and navfn's): when the goal is blocked or cannot be
        reached, plan to the reachable free cell nearest to it within this distance instead."""
        start, goal = self.cell_of(start_xy), self.cell_of(goal_xy)
        # the goal point in fractional cell units, where cell (r, c) has its centre at (r, c)
        goal_rc = ((float(goal_xy[1]) - self.origin[1]) / self.resolution - 0.5,
                   (float(goal_xy[0]) - self.origin[0]) / self.resolution - 0.5)
        return self._plan(start, goal, f'point {tuple(start_xy)} (cell {start})',
                          f'point {tuple(goal_xy)} (cell {goal})', goal_rc, tolerance)

    def plan_cells(self, start: tuple[int, int], goal: tuple[int, int], tolerance: float = 0.0) -> Plan:
        """Plan between two (row, col) cells; raises PlanningError on failure (``tolerance`` as in
        :meth:`plan`, from the goal cell's centre)."""
        start = (int(start[0]), int(start[1]))
        goal = (int(goal[0]), int(goal[1]))
        return self._plan(start, goal, f'cell {start}', f'cell {goal}', (float(goal[0]), float(goal[1])), tolerance)

    def _plan(self, start: tuple[int, int], goal: tuple[int, int], start_name: str, goal_name: str,
              goal_rc: tuple[float, float], tolerance: float) -> Plan:
        """Validate the endpoints, run the search and package the result."""
        t0 = time.perf_counter()
        if not (math.isfinite(tolerance) and tolerance >= 0.0):
            raise ValueError(f'tolerance must be a finite distance >= 0 (m), got {tolerance!r}')
        self._check_inside(start, start_name, PlanError.START_OUTSIDE_MAP)
        self._check_inside(goal, goal_name, PlanError.GOAL_OUTSIDE_MAP)
        self._check_free(start, start_name, PlanError.START_OCCUPIED)
        cols = self.shape[1]
        s_idx = start[0] * cols + start[1]
        g_idx = goal[0] * cols + goal[1]
        blocked = bool(self._blocked[goal])
        if blocked or self._component[s_idx] != self._component[g_idx]:
            near = self._nearest_reachable(s_idx, goal_rc, tolerance) if tolerance > 0.0 else None
            if near is None:
                self._check_free(goal, goal_name, PlanError.GOAL_OCCUPIED)
                raise PlanningError(PlanError.NO_VALID_PATH, f'no path from {start_name} to {goal_name}: '
                                                             'they are in disconnected free space')
            g_idx = near
        if s_idx == g_idx:
            return self._package(np.array([s_idx], dtype=np.int64), 0.0, 0, t0)
        status, expansions = self._search(s_idx, g_idx)
        if status != _FOUND:  # unreachable by construction; kept as a safety net
            raise PlanningError(PlanError.NO_VALID_PATH, f'no path from {start_name} to {goal_name}')
        path = _trace(self._cell_i, s_idx, g_idx)
        return self._package(path, float(self._cell_f[_NF * g_idx + _G]), expansions, t0)

    def _nearest_reachable(self, s_idx: int, goal_rc: tuple[float, float], tolerance: float) -> int | None:
        """Flat index of the free cell reachable from ``s_idx`` whose centre is nearest to the goal
        (``goal_rc``: fractional (row, col), a cell's centre at whole numbers) and within
        ``tolerance`` metres of it, the first in row-major order on ties; None if there is none."""
        rows, cols = self.shape
        reach = tolerance / self.resolution
        r0, r1 = max(math.ceil(goal_rc[0] - reach), 0), min(math.floor(goal_rc[0] + reach), rows - 1)
        c0, c1 = max(math.ceil(goal_rc[1] - reach), 0), min(math.floor(goal_rc[1] + reach), cols - 1)
        if c0 > c1 or r0 > r1:
            return None
        rr, cc = np.mgrid[r0:r1 + 1, c0:c1 + 1]
        dist = np.hypot(rr - goal_rc[0], cc - goal_rc[1]) * self.resolution
        flat = rr * cols + cc
        ok = (dist <= tolerance) & ~self._blocked[r0:r1 + 1, c0:c1 + 1] & \
            (self._component[flat] == self._component[s_idx])
        if not ok.any():
            return None
        return int(flat[ok][np.argmin(dist[ok])])

    def _check_inside(self, cell: tuple[int, int], name: str, code: PlanError) -> None:
        """Raise PlanningError(code) if the cell is off the map."""
        rows, cols = self.shape
        if not (0 <= cell[0] < rows and 0 <= cell[1] < cols):
            raise PlanningError(code, f'{name} is outside the {rows}x{cols} map')

    def _check_free(self, cell: tuple[int, int], name: str, code: PlanError) -> None:
        """Raise PlanningError(code) if the (in-map) cell is blocked."""
        if self._blocked[cell]:
            raise PlanningError(code, f'{name} is blocked (lethal, disallowed unknown, or within '
                                      f'robot_radius={self.config.robot_radius} m of an obstacle)')

    def _search(self, s_idx: int, g_idx: int) -> tuple[int, int]:
        """Run the numba kernel with the reusable buffers; returns (status, expansions)."""
        self._query += 1
        if self._query > _MAX_QUERY:
            self._cell_i[_STAMP::_NI] = 0
            self._query = 1
        status, expansions = _astar_kernel(
            self._cell_f, self._cell_i, np.int64(s_idx), np.int64(g_idx), np.int64(self.shape[1]),
            np.float64(self._h_scale), np.int64(self._query), self._heap_f, self._heap_i)
        return int(status), int(expansions)

    def _package(self, path: np.ndarray, cost: float, expansions: int, t0: float) -> Plan:
        """Build a Plan from flat path indices."""
        cells = np.column_stack(np.divmod(path, self.shape[1]))
        diagonal = np.abs(np.diff(cells, axis=0)).sum(axis=1) == 2
        n_diag = int(diagonal.sum())
        length = self.resolution * ((len(diagonal) - n_diag) + SQRT2 * n_diag)
        return Plan(cells=cells, points=self.cell_centres(cells), length_m=float(length), cost=cost,
                    expansions=expansions, time_s=time.perf_counter() - t0)


def plan_path(prob_map: np.ndarray, resolution: float, start: tuple[int, int], goal: tuple[int, int],
              config: PlannerConfig = PlannerConfig(), origin: tuple[float, float] = (0.0, 0.0)) -> Plan:
    """One-shot convenience: build a GridPlanner and plan between two (row, col) cells."""
    return GridPlanner(prob_map, resolution, origin, config).plan_cells(start, goal)
