#!/usr/bin/env python3
"""Benchmark astar_planner.GridPlanner against pyastar2d (a C++ A*) on random grids.

Run: ``python bench/bench_astar.py`` after ``source scripts/ros_env.sh`` and ``pip install pyastar2d``
(from the repo root or anywhere). Prints a table.

Both planners get the same grid and queries: our inflated blocked mask is passed to pyastar2d as
``np.inf`` weights and its other weights are our step multipliers ``1 + w * p`` (>= 1, as it needs).
pyastar2d's cost model is "weight of the entered cell" with no sqrt(2) for diagonals and it may cut
corners, so both returned paths are re-scored under OUR cost model and corner rule; our optimum is
checked with scipy's Dijkstra on an independently built graph.

Query times exclude map preprocessing (our GridPlanner construction, pyastar2d's weight array),
which is reported separately (median of ``--repeats`` constructions). What a live planner pays for
each new map is preparation plus one query: the "new map" columns time exactly that, a fresh
planner (or weight array) and its first query, median per query summed over the queries.
``pyastar2d`` is the public ``astar_path`` call (it copies and checks the weights on every call);
``pya2d core`` calls its C++ routine on pre-flattened weights.
"""
from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pyastar2d
from numba import get_num_threads
from pyastar2d.astar_wrapper import Heuristic
from scipy import ndimage, sparse
from scipy.sparse import csgraph

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'astar_planner'))
from astar_planner.astar import GridPlanner, Plan, PlannerConfig  # noqa: E402
from astar_planner.errors import PlanningError  # noqa: E402

SQRT2 = math.sqrt(2.0)
RESOLUTION = 0.05
CONFIG = PlannerConfig()
DIJKSTRA_TIMEOUT_S = 60.0
MOVES = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def make_map(rows: int, cols: int, seed: int) -> np.ndarray:
    """Smooth random cost field in [0, 0.6) with random lethal rectangles and a few unknown patches."""
    rng = np.random.default_rng(seed)
    field = ndimage.gaussian_filter(rng.random((rows, cols)), sigma=max(rows, cols) / 60)
    field = (field - field.min()) / (np.ptp(field) + 1e-12) * 0.599
    scale = min(rows, cols)
    max_side = max(8, scale // 20)
    inflated_side = (2 + max_side) / 2 + 2 * CONFIG.robot_radius / RESOLUTION
    for _ in range(int(0.25 * rows * cols / inflated_side**2)):  # inflated rectangles cover ~25 %
        r, c = rng.integers(0, rows), rng.integers(0, cols)
        h, w = rng.integers(2, max_side, size=2)
        field[r:r + h, c:c + w] = 1.0
    for _ in range(3):
        r, c = rng.integers(0, rows), rng.integers(0, cols)
        field[r:r + scale // 15, c:c + scale // 15] = np.nan
    return field


def effective_p(prob: np.ndarray) -> np.ndarray:
    """Occupancy with unknown (NaN/negative) cells replaced by the configured unknown cost."""
    return np.where(prob >= 0.0, prob, CONFIG.unknown_cost_value)


def make_queries(blocked: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Long corner-to-corner-ish queries, snapped to free cells of the largest 4-connected component."""
    labels, count = ndimage.label(~blocked)
    biggest = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    rr, cc = np.nonzero(labels == biggest)
    rows, cols = blocked.shape

    def snap(fr: float, fc: float) -> tuple[int, int]:
        i = np.argmin((rr - fr * (rows - 1)) ** 2 + (cc - fc * (cols - 1)) ** 2)
        return int(rr[i]), int(cc[i])

    pairs = [((0.02, 0.02), (0.98, 0.98)), ((0.98, 0.02), (0.02, 0.98)), ((0.5, 0.01), (0.5, 0.99)),
             ((0.01, 0.3), (0.99, 0.7)), ((0.1, 0.9), (0.85, 0.05))]
    return [(snap(*a), snap(*b)) for a, b in pairs]


def score(cells: np.ndarray, multiplier: np.ndarray, blocked: np.ndarray) -> tuple[float, int, bool]:
    """(cost under our model, number of corner cuts, enters a blocked cell) of a (row, col) path."""
    d = np.diff(cells, axis=0)
    diag = np.abs(d).sum(axis=1) == 2
    nxt = cells[1:]
    cost = float(np.sum(RESOLUTION * np.where(diag, SQRT2, 1.0) * multiplier[nxt[:, 0], nxt[:, 1]]))
    prev = cells[:-1][diag]
    dd = d[diag]
    side_a = blocked[prev[:, 0] + dd[:, 0], prev[:, 1]]
    side_b = blocked[prev[:, 0], prev[:, 1] + dd[:, 1]]
    cuts = int(np.sum(side_a | side_b))
    return cost, cuts, bool(blocked[cells[:, 0], cells[:, 1]].any())


def oracle_graph(blocked: np.ndarray, multiplier: np.ndarray) -> sparse.csr_matrix:
    """8-connected graph of our cost model and corner rule, as a sparse matrix for scipy Dijkstra."""
    rows, cols = blocked.shape
    free = np.pad(~blocked, 1, constant_values=False)
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, wgt = [], [], []
    for dr, dc in MOVES:
        ok = free[1:-1, 1:-1] & free[1 + dr:1 + dr + rows, 1 + dc:1 + dc + cols]
        if dr and dc:
            ok &= free[1 + dr:1 + dr + rows, 1:-1] & free[1:-1, 1 + dc:1 + dc + cols]
        r, c = np.nonzero(ok)
        src.append(idx[r, c])
        dst.append(idx[r + dr, c + dc])
        wgt.append(RESOLUTION * (SQRT2 if dr and dc else 1.0) * multiplier[r + dr, c + dc])
    return sparse.csr_matrix((np.concatenate(wgt), (np.concatenate(src), np.concatenate(dst))),
                             shape=(rows * cols, rows * cols))


def dijkstra_costs(blocked: np.ndarray, multiplier: np.ndarray, queries: list, conn) -> None:
    """Child process: send back the Dijkstra optimum of every query."""
    graph = oracle_graph(blocked, multiplier)
    cols = blocked.shape[1]
    out = []
    for (sr, sc), (gr, gc) in queries:
        dist = csgraph.dijkstra(graph, directed=True, indices=sr * cols + sc)
        out.append(float(dist[gr * cols + gc]))
    conn.send(out)
    conn.close()


def run_dijkstra(blocked: np.ndarray, multiplier: np.ndarray, queries: list) -> tuple[list | None, float]:
    """Dijkstra optima in a forked process, abandoned after DIJKSTRA_TIMEOUT_S; returns (costs, seconds)."""
    ctx = mp.get_context('fork')
    parent_conn, child_conn = ctx.Pipe(duplex=False)
    t0 = time.perf_counter()
    proc = ctx.Process(target=dijkstra_costs, args=(blocked, multiplier, queries, child_conn))
    proc.start()
    result = parent_conn.recv() if parent_conn.poll(DIJKSTRA_TIMEOUT_S) else None
    if result is None:
        proc.kill()
    proc.join()
    return result, time.perf_counter() - t0


def time_call(fn, repeats: int) -> tuple[float, object]:
    """Median wall time of ``fn()`` over ``repeats`` calls, and its last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def warm_up() -> None:
    """Compile / load the cached numba kernels so no JIT time lands in the measurements."""
    prob = make_map(40, 50, seed=1)
    planner = GridPlanner(prob, RESOLUTION, config=CONFIG)
    for start, goal in make_queries(planner.blocked):
        try:
            planner.plan_cells(start, goal)
        except PlanningError:
            pass


def bench_size(rows: int, cols: int, repeats: int, dijkstra: bool) -> dict:
    """Benchmark one map size; returns the summary row and prints per-query lines."""
    prob = make_map(rows, cols, seed=rows * 7 + cols)
    prep_ours, planner = time_call(partial(GridPlanner, prob, RESOLUTION, config=CONFIG), repeats)
    blocked = planner.blocked
    multiplier = 1.0 + CONFIG.cost_weight * effective_p(prob)

    def their_weights() -> np.ndarray:
        return np.where(blocked, np.inf, multiplier).astype(np.float32)
    prep_theirs, weights = time_call(their_weights, repeats)
    flat = weights.ravel()
    queries = make_queries(blocked)
    row = dict(size=f'{rows}x{cols}', prep_ours=prep_ours, prep_theirs=prep_theirs, ours=0.0, theirs=0.0,
               core=0.0, cost_ours=0.0, cost_theirs=0.0, cuts=0, expansions=0, new_ours=0.0, new_theirs=0.0)
    plans = []
    for start, goal in queries:
        s_idx, g_idx = start[0] * cols + start[1], goal[0] * cols + goal[1]
        t_ours, plan = time_call(partial(planner.plan_cells, start, goal), repeats)
        t_theirs, path = time_call(partial(pyastar2d.astar_path, weights, start, goal, allow_diagonal=True),
                                   repeats)
        t_core, _ = time_call(partial(pyastar2d.astar.astar, flat, rows, cols, s_idx, g_idx, True,
                                      int(Heuristic.DEFAULT)), repeats)
        c_ours, cuts_ours, bad_ours = score(plan.cells, multiplier, blocked)
        c_theirs, cuts_theirs, _ = score(np.asarray(path), multiplier, blocked)
        assert cuts_ours == 0 and not bad_ours and math.isclose(c_ours, plan.cost, rel_tol=1e-9)
        plans.append(plan)
        print(f'  {rows}x{cols} {start}->{goal}: ours {t_ours * 1e3:8.2f} ms ({plan.expansions} exp), '
              f'pyastar2d {t_theirs * 1e3:8.2f} ms, core {t_core * 1e3:8.2f} ms; cost ours {plan.cost:.4f} '
              f'theirs {c_theirs:.4f} ({cuts_theirs} corner cuts)', flush=True)
        t_new_ours, _ = time_call(lambda start=start, goal=goal: GridPlanner(
            prob, RESOLUTION, config=CONFIG).plan_cells(start, goal), repeats)
        t_new_theirs, _ = time_call(lambda start=start, goal=goal: pyastar2d.astar_path(
            their_weights(), start, goal, allow_diagonal=True), repeats)
        previous = [GridPlanner(prob, RESOLUTION, config=CONFIG)]

        def reused(start=start, goal=goal, previous=previous) -> Plan:
            previous[0] = GridPlanner(prob, RESOLUTION, config=CONFIG, reuse=previous[0])
            return previous[0].plan_cells(start, goal)
        t_reused, _ = time_call(reused, repeats)
        row['reused'] = row.get('reused', 0.0) + t_reused
        row['new_ours'] += t_new_ours
        row['new_theirs'] += t_new_theirs
        row['ours'] += t_ours
        row['theirs'] += t_theirs
        row['core'] += t_core
        row['cost_ours'] += plan.cost
        row['cost_theirs'] += c_theirs
        row['cuts'] += cuts_theirs
        row['expansions'] += plan.expansions
    row['queries'] = len(queries)
    row['dijkstra'] = verify(blocked, multiplier, queries, plans) if dijkstra else 'not run'
    return row


def verify(blocked: np.ndarray, multiplier: np.ndarray, queries: list, plans: list) -> str:
    """Compare our costs with Dijkstra's optimum; returns a short verdict for the table."""
    costs, secs = run_dijkstra(blocked, multiplier, queries)
    if costs is None:
        return f'skipped (>{DIJKSTRA_TIMEOUT_S:.0f} s)'
    worst = max(abs(p.cost - c) / c for p, c in zip(plans, costs, strict=True))
    verdict = 'OK' if worst <= 1e-9 else 'MISMATCH'
    return f'{verdict} (max rel err {worst:.1e}, {secs:.0f} s)'


def print_table(rows: list[dict]) -> None:
    """Print the summary table."""
    head = (f'{"size":>9} {"q":>2} {"prep ours":>10} {"prep pya":>9} {"ours s":>8} {"pyastar2d s":>11} '
            f'{"ratio":>6} {"core s":>8} {"ratio":>6} {"new map ours":>12} {"reused":>7} {"new map pya":>11} '
            f'{"ratio":>6} {"ratio":>6} '
            f'{"cost ours":>10} {"cost pya":>10} {"cuts":>5} {"expansions":>10}  dijkstra')
    print(f'\nQuery times are medians summed over the queries, EXCLUDING preprocessing (shown in prep '
          'columns).\nratio = ours / pyastar2d (astar_path), then ours / pyastar2d core; "new map" = a fresh '
          'map prepared plus its first query, summed over the queries ("reused": the planner takes the older '
          'map\'s buffers, as the node does), and both ratios;\ncosts under our '
          f'model; cuts = corner cuts in pyastar2d paths. numba threads: {get_num_threads()}.')
    print(head)
    print('-' * len(head))
    for r in rows:
        print(f'{r["size"]:>9} {r["queries"]:>2} {r["prep_ours"]:>10.3f} {r["prep_theirs"]:>9.3f} '
              f'{r["ours"]:>8.3f} {r["theirs"]:>11.3f} {r["ours"] / r["theirs"]:>6.2f} {r["core"]:>8.3f} '
              f'{r["ours"] / r["core"]:>6.2f} {r["new_ours"]:>12.3f} {r["reused"]:>7.3f} {r["new_theirs"]:>11.3f} '
              f'{r["new_ours"] / r["new_theirs"]:>6.2f} {r["reused"] / r["new_theirs"]:>6.2f} '
              f'{r["cost_ours"]:>10.3f} {r["cost_theirs"]:>10.3f} '
              f'{r["cuts"]:>5} {r["expansions"]:>10}  {r["dijkstra"]}')


def main() -> None:
    """Parse arguments, warm up, run every size and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=5, help='timed runs per query (median taken)')
    parser.add_argument('--no-dijkstra', action='store_true', help='skip the scipy Dijkstra verification')
    args = parser.parse_args()
    warm_up()
    results = [bench_size(rows, cols, args.repeats, not args.no_dijkstra)
               for rows, cols in ((150, 200), (1000, 1000), (2000, 2000))]
    print_table(results)


if __name__ == '__main__':
    main()
