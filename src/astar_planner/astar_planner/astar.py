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
the 4-connected components of the free cells decide reachability (used by the goal tolerance).

Search
------
Admissible, consistent octile heuristic scaled by the smallest straight-step cost on the map.
Preparing a map is one compiled pass per row, in parallel (the blocked mask with a separable
inflation, and each cell's step cost); the search buffers are calloc'd and cost nothing until a
search touches them, so a new map is ready in milliseconds. The numba kernel (``cache=True``,
one stable signature) works on flat indices with the per-cell search fields interleaved, tests
the moves against the blocked mask as it expands a cell, keeps an indexed 4-ary min-heap of
(f, cell) with decrease-key and a closed set, reuses query-stamped buffers that are never
cleared between queries, and stops when the goal is popped (:mod:`.search`). Costs are float64
throughout.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy import ndimage

from astar_planner.errors import PlanError, PlanningError
from sonar_fusion_common.geometry import GridGeometry

from .search import (
    _FOUND,
    _G,
    _H_SAFETY,
    _MAX_QUERY,
    _MOVES,
    _NF,
    _NI,
    _STAMP,
    _STEP,
    SQRT2,
    _astar_kernel,
    _ix,
    _records,
    _trace,
)

MAX_PLANNER_CELLS = 2**31 - 2     # cells are indexed with int32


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


def _inflation_offsets(radius_m: float, resolution: float) -> np.ndarray:
    """Half-widths w[dy] (cells) of the inflation disc: (dy, dx) is within ``radius_m`` of a cell's
    centre when |dx| <= w[|dy|] (inclusive; the tolerance keeps e.g. 2 cells <= 0.2 m / 0.1 m exact)."""
    if radius_m < 0.0 or resolution <= 0.0:
        raise ValueError(f'need radius_m >= 0 and resolution > 0, got {radius_m!r}, {resolution!r}')
    reach = radius_m / resolution * (1.0 + 1e-9) + 1e-9
    if radius_m / resolution < 1.0:
        return np.zeros(1, dtype=np.int32)          # below one cell: the lethal cells alone
    dy = np.arange(int(math.floor(reach)) + 1)
    return np.floor(np.sqrt(np.maximum(reach * reach - dy * dy, 0.0))).astype(np.int32)


@njit(cache=True, parallel=True)
def _prepare(prob, lethal_threshold, block_unknown, unknown_p, cost_weight, resolution, widths, blocked, cell_f,
             cell_i):
    """One pass per row over the map: the blocked mask (lethal cells, unknown ones if
    ``block_unknown``, inflated by the disc of half-widths ``widths``) into ``blocked`` (uint8);
    into each cell's search record the straight-step cost ``resolution * (1 + w p)`` of entering
    it and its move mask (bit k: step k stays on the map, enters a free cell and, diagonally,
    passes between two free side cells; blocked cells get none); returns the smallest step cost
    of a free cell (inf when there is none).

    Inflation is separable: first each cell's distance along its row to the nearest lethal cell,
    then a cell is blocked when some row dy away holds a lethal cell within widths[|dy|] columns.
    Rows are independent in both passes, so they run in parallel with a result that does not
    depend on the thread count."""
    rows, cols = prob.shape
    reach = widths.shape[0] - 1
    far = np.int32(widths[0] + 1)                    # any distance beyond every half-width
    along = np.empty((rows, cols), dtype=np.int32)
    for r in prange(rows):
        last = -1
        for c in range(cols):
            p = prob[r, c]
            unknown = not p >= 0.0
            if unknown:
                p = unknown_p
            cell_f[_ix(_NF * (r * cols + c) + _STEP)] = resolution * (1.0 + cost_weight * p)
            if (block_unknown and unknown) or (not unknown and p >= lethal_threshold):
                last = c
            along[r, c] = c - last if last >= 0 and c - last < far else far
        nxt = -1
        for c in range(cols - 1, -1, -1):
            if along[r, c] == 0:
                nxt = c
            elif nxt >= 0 and nxt - c < along[r, c]:
                along[r, c] = nxt - c
    row_min = np.full(rows, np.inf)
    for r in prange(rows):
        out = blocked[r]
        w0 = widths[0]
        for c in range(cols):
            out[c] = np.uint8(along[r, c] <= w0)
        for dy in range(1, reach + 1):
            w = widths[dy]
            for rr in (r - dy, r + dy):
                if 0 <= rr < rows:
                    src = along[rr]
                    for c in range(cols):
                        out[c] |= np.uint8(src[c] <= w)
        best = np.inf
        for c in range(cols):
            if out[c] == 0:
                best = min(best, cell_f[_ix(_NF * (r * cols + c) + _STEP)])
        row_min[r] = best
    for r in prange(rows):
        for c in range(cols):
            if blocked[r, c]:
                cell_i[_ix(_NI * (r * cols + c) + _MOVES)] = 0
                continue
            up = r > 0 and blocked[r - 1, c] == 0
            down = r < rows - 1 and blocked[r + 1, c] == 0
            left = c > 0 and blocked[r, c - 1] == 0
            right = c < cols - 1 and blocked[r, c + 1] == 0
            m = (up * 2) | (left * 8) | (right * 16) | (down * 64)
            if up and left and blocked[r - 1, c - 1] == 0:
                m |= 1
            if up and right and blocked[r - 1, c + 1] == 0:
                m |= 4
            if down and left and blocked[r + 1, c - 1] == 0:
                m |= 32
            if down and right and blocked[r + 1, c + 1] == 0:
                m |= 128
            cell_i[_ix(_NI * (r * cols + c) + _MOVES)] = m
    return row_min.min()


def inflate(lethal_mask: np.ndarray, radius_m: float, resolution: float) -> np.ndarray:
    """Return a bool mask of the cells whose centre is within ``radius_m`` (inclusive) of a lethal centre."""
    lethal = np.asarray(lethal_mask, dtype=bool)
    widths = _inflation_offsets(radius_m, resolution)
    blocked = np.empty(lethal.shape, dtype=np.uint8)
    cell_f, cell_i = _records(lethal.size)
    _prepare(np.where(lethal, 1.0, 0.0), 1.0, False, 0.0, 0.0, 1.0, widths, blocked, cell_f, cell_i)
    return blocked.view(bool)


class GridPlanner:
    """A* planner for one map: preprocesses the map once, then answers many queries cheaply.

    Step cost ``step_length * (1 + w * p[entered cell])``; blocked cells are ``p >= lethal_threshold``
    (plus unknown cells unless ``allow_unknown``) inflated by ``robot_radius``; a diagonal step is
    forbidden if EITHER side cell is blocked (stricter than the usual "both"). The search buffers
    are reused across queries, so one instance must not be queried from several threads at once.
    """

    # the search buffers (cell records and heap), all None once a newer planner took them over (reuse=)
    _cell_f: np.ndarray | None
    _cell_i: np.ndarray | None
    _heap_f: np.ndarray | None
    _heap_i: np.ndarray | None

    def __init__(self, prob_map: np.ndarray, resolution: float, origin: tuple[float, float] = (0.0, 0.0),
                 config: PlannerConfig = PlannerConfig(), reuse: GridPlanner | None = None) -> None:
        """Prepare ``prob_map`` for queries. ``reuse``: a planner of an older map of the same shape
        whose search buffers this one takes over (saves allocating them; a live planner does so
        with every new map); ``reuse`` cannot plan afterwards."""
        prob = np.asarray(prob_map, dtype=np.float64)
        if prob.ndim != 2 or prob.size == 0:
            raise ValueError(f'prob_map must be a non-empty 2-D array, got shape {prob.shape}')
        if prob.size > MAX_PLANNER_CELLS:
            raise ValueError(f'prob_map has {prob.size} cells; at most {MAX_PLANNER_CELLS} are supported')
        _check_number('resolution', resolution)
        if resolution <= 0.0:
            raise ValueError(f'resolution must be > 0, got {resolution!r}')
        if len(origin) != 2:
            raise ValueError(f'origin must be (x, y), got {origin!r}')
        for value in origin:
            _check_number('origin', value)
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.geometry = GridGeometry(width=prob.shape[1], height=prob.shape[0], resolution=self.resolution,
                                     origin_x=self.origin[0], origin_y=self.origin[1])
        self.config = config
        self.shape = prob.shape
        cfg = config
        blocked = np.empty(prob.shape, dtype=np.uint8)
        n = prob.size
        self._query = 0
        if reuse is not None and reuse.shape == prob.shape and reuse._cell_f is not None:
            # stamps of the older queries are all below the next query's: nothing to clear
            self._cell_f, self._cell_i, self._heap_f, self._heap_i = reuse._cell_f, reuse._cell_i, reuse._heap_f, \
                reuse._heap_i
            self._query = reuse._query
            reuse._cell_f = reuse._cell_i = reuse._heap_f = reuse._heap_i = None
        else:
            self._cell_f, self._cell_i = _records(n)
            self._heap_f = np.empty(n + 1, dtype=np.float64)  # each cell is in the heap at most once; its
            self._heap_i = np.empty(n + 1, dtype=np.int32)    # pages are only touched as it grows
        min_step = _prepare(prob, float(cfg.lethal_threshold), not cfg.allow_unknown, float(cfg.unknown_cost_value),
                            float(cfg.cost_weight), self.resolution,
                            _inflation_offsets(cfg.robot_radius, self.resolution), blocked, self._cell_f, self._cell_i)
        self._blocked = blocked.view(bool)
        self._blocked.flags.writeable = False
        self._h_scale = (min_step if math.isfinite(min_step) else self.resolution) * _H_SAFETY
        self._labels: np.ndarray | None = None       # free-space components, computed when first needed

    @property
    def _component(self) -> np.ndarray:
        """Label of each cell's 4-connected free-space component (0 for blocked cells): the corner
        rule makes 4-connectivity decide reachability. Only a tolerance search needs it."""
        if self._labels is None:
            self._labels = ndimage.label(~self._blocked)[0].ravel()
        return self._labels

    @property
    def blocked(self) -> np.ndarray:
        """Read-only bool mask of blocked cells (lethal, disallowed unknown, and their inflation)."""
        return self._blocked

    def cell_of(self, xy: tuple[float, float]) -> tuple[int, int]:
        """World point (x, y) in metres -> (row, col) = floor of the offset over the resolution."""
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            return -1, -1
        row, col = self.geometry.world_to_cell(x, y)
        return int(row), int(col)

    def cell_centres(self, cells: np.ndarray) -> np.ndarray:
        """World (x, y) of the centres of (row, col) cells, shape (n, 2)."""
        cells = np.asarray(cells).reshape(-1, 2)
        return np.column_stack(self.geometry.cell_center(cells[:, 0], cells[:, 1]))

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float], tolerance: float = 0.0) -> Plan:
        """Plan between two world points (metres); raises PlanningError on failure.

        ``tolerance`` (m, as GetPlan's and navfn's): when the goal is blocked or cannot be
        reached, plan to the reachable free cell nearest to it within this distance instead."""
        start, goal = self.cell_of(start_xy), self.cell_of(goal_xy)
        # the goal point in fractional cell units, where cell (r, c) has its centre at (r, c)
        goal_rc = ((float(goal_xy[1]) - self.origin[1]) / self.resolution - 0.5,
                   (float(goal_xy[0]) - self.origin[0]) / self.resolution - 0.5)
        return self._plan(start, goal, f'point {tuple(start_xy)} ({_cell_text(start)})',
                          f'point {tuple(goal_xy)} ({_cell_text(goal)})', goal_rc, tolerance)

    def plan_cells(self, start: tuple[int, int], goal: tuple[int, int], tolerance: float = 0.0) -> Plan:
        """Plan between two (row, col) cells; raises PlanningError on failure (``tolerance`` as in
        :meth:`plan`, from the goal cell's centre)."""
        start = (int(start[0]), int(start[1]))
        goal = (int(goal[0]), int(goal[1]))
        return self._plan(start, goal, _cell_text(start), _cell_text(goal), (float(goal[0]), float(goal[1])),
                          tolerance)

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
        expansions = 0
        if not self._blocked[goal]:
            if s_idx == g_idx:
                return self._package(np.array([s_idx], dtype=np.int64), 0.0, 0, t0)
            status, expansions = self._search(s_idx, g_idx)
            if status == _FOUND:
                return self._found(s_idx, g_idx, expansions, t0)
        near = self._nearest_reachable(s_idx, goal_rc, tolerance) if tolerance > 0.0 else None
        if near is None:
            self._check_free(goal, goal_name, PlanError.GOAL_OCCUPIED)
            raise PlanningError(PlanError.NO_VALID_PATH, f'no path from {start_name} to {goal_name}: '
                                                         'they are in disconnected free space')
        if near == s_idx:
            return self._package(np.array([s_idx], dtype=np.int64), 0.0, expansions, t0)
        status, more = self._search(s_idx, near)
        if status != _FOUND:      # unreachable by construction (same component); kept as a safety net
            raise PlanningError(PlanError.NO_VALID_PATH, f'no path from {start_name} to {goal_name}')
        return self._found(s_idx, near, expansions + more, t0)

    def _found(self, s_idx: int, g_idx: int, expansions: int, t0: float) -> Plan:
        """The plan the last search found from ``s_idx`` to ``g_idx``."""
        assert self._cell_f is not None and self._cell_i is not None  # the search that just ran had them
        return self._package(_trace(self._cell_i, s_idx, g_idx), float(self._cell_f[_NF * g_idx + _G]), expansions,
                             t0)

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
            raise PlanningError(code, f'{name} is outside the {cols}x{rows} map (width x height, as the '
                                      'OccupancyGrid says)')

    def _check_free(self, cell: tuple[int, int], name: str, code: PlanError) -> None:
        """Raise PlanningError(code) if the (in-map) cell is blocked."""
        if self._blocked[cell]:
            raise PlanningError(code, f'{name} is blocked (lethal, disallowed unknown, or within '
                                      f'robot_radius={self.config.robot_radius} m of an obstacle)')

    def _search(self, s_idx: int, g_idx: int) -> tuple[int, int]:
        """Run the numba kernel with the reusable buffers; returns (status, expansions)."""
        cell_f, cell_i, heap_f, heap_i = self._cell_f, self._cell_i, self._heap_f, self._heap_i
        if cell_f is None:
            raise RuntimeError('this planner gave its search buffers to a newer one (reuse=): plan on that')
        assert cell_i is not None and heap_f is not None and heap_i is not None  # given away all together
        self._query += 1
        if self._query > _MAX_QUERY:
            cell_i[_STAMP::_NI] = 0
            self._query = 1
        status, expansions = _astar_kernel(
            cell_f, cell_i, np.int64(s_idx), np.int64(g_idx), np.int64(self.shape[1]),
            np.float64(self._h_scale), np.int64(self._query), heap_f, heap_i)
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


def _cell_text(cell: tuple[int, int]) -> str:
    """A (row, col) cell as messages name it: x first, as the OccupancyGrid (column, then row)."""
    return f'cell column {cell[1]}, row {cell[0]}'
