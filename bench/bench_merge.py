#!/usr/bin/env python3
"""Benchmark the exact evidence merge (fusion_mapper.merge) on large grids.

Run: ``python bench/bench_merge.py`` after ``source scripts/ros_env.sh`` (``--cells 4000`` for a
side, ``--robots 3``). For each rule: robots' grids of SIDE x SIDE cells (the campus drive is 12.6 M
cells), each offset by a chunk so the union is larger than any of them, filled with random evidence
of the rule's form on a fifth of the cells (the rest never seen), merged in memory (:func:`merge`,
best of ``--repeats``), then the same through files as merge_evidence does it (load, merge, map,
write YAML + PGM + compressed .npz; once). Prints a table: seconds and merged cells per second.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'src' / 'fusion_mapper'))
sys.path.insert(0, str(ROOT / 'src' / 'sonar_fusion_common'))
from fusion_mapper.evidence_io import grid_outputs, load_evidence  # noqa: E402
from fusion_mapper.merge import Evidence, initial_state, merge, to_grid  # noqa: E402
from fusion_mapper.rules import RULES  # noqa: E402
from sonar_fusion_common.extent import CHUNK_CELLS  # noqa: E402
from sonar_fusion_common.geometry import GridGeometry  # noqa: E402

RESOLUTION = 0.1


def robot_evidence(rule: str, side: int, index: int, rng: np.random.Generator) -> Evidence:
    """A robot's grid of ``side`` cells a side, ``index`` chunks right and up of the first, with
    random evidence (of the folded form) on a fifth of its cells."""
    offset = index * CHUNK_CELLS * RESOLUTION
    g = GridGeometry(width=side, height=side, resolution=RESOLUTION, origin_x=offset, origin_y=offset)
    state = initial_state(rule, g.shape)
    seen = rng.random(g.shape) < 0.2
    n = int(seen.sum())
    if rule in ('fuzzy_max', 'fuzzy_dombi'):
        state[:, seen] = rng.random((2, n))
    elif rule == 'bayes':
        state[0, seen] = rng.normal(0.0, 3.0, n)
    else:
        state[:3, seen] = -rng.exponential(2.0, (3, n))
    count = np.where(seen, rng.integers(1, 50, g.shape), 0).astype(np.int32)
    return Evidence(rule, g, state, count, np.zeros(g.shape, dtype=np.int32), 2.0, f'robot{index}')


def bench_rule(rule: str, side: int, robots: int, repeats: int, files: bool) -> dict[str, float]:
    """One rule's row: merged cells, best in-memory merge, map, and the file round's seconds."""
    rng = np.random.default_rng(1)
    items = [robot_evidence(rule, side, i, rng) for i in range(robots)]
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        merged = merge(items)
        best = min(best, time.perf_counter() - t0)
    cells = merged.geometry.width * merged.geometry.height
    t0 = time.perf_counter()
    grid = to_grid(merged)
    grid.map()
    map_s = time.perf_counter() - t0
    out = {'cells': cells, 'inputs': sum(e.geometry.width * e.geometry.height for e in items), 'merge_s': best,
           'map_s': map_s}
    if files:
        with tempfile.TemporaryDirectory() as tmp:
            paths = []
            for i, e in enumerate(items):
                paths.append(grid_outputs(to_grid(e), Path(tmp) / f'robot{i}')[1])
            t0 = time.perf_counter()
            loaded = [load_evidence(p) for p in paths]
            t1 = time.perf_counter()
            grid_outputs(to_grid(merge(loaded)), Path(tmp) / 'merged')
            out.update(load_s=t1 - t0, files_s=time.perf_counter() - t0)
    return out


def main() -> None:
    """Parse the options and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cells', type=int, default=3500, help='cells a side of each robot\'s grid')
    parser.add_argument('--robots', type=int, default=3)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--no-files', action='store_true', help='skip the file round (load, write)')
    args = parser.parse_args()
    print(f'{args.robots} robots, {args.cells} x {args.cells} cells each at {RESOLUTION} m, a fifth of them seen')
    print(f'{"rule":16} {"merged cells":>13} {"merge s":>8} {"Mcells/s":>9} {"map s":>6} {"load s":>7} '
          f'{"files s":>8}')
    for rule in RULES:
        r = bench_rule(rule, args.cells, args.robots, args.repeats, not args.no_files)
        rate = r['inputs'] / r['merge_s'] / 1e6          # robots' cells merged per second
        load = f'{r["load_s"]:7.2f} {r["files_s"]:8.2f}' if 'load_s' in r else f'{"-":>7} {"-":>8}'
        print(f'{rule:16} {r["cells"]:13,d} {r["merge_s"]:8.3f} {rate:9.1f} {r["map_s"]:6.2f} {load}')


if __name__ == '__main__':
    main()
