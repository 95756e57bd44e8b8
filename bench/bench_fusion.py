"""Benchmark: fuse the paper's workload (4500 poses x 8 sonars on the lab world) with each rule.

Prints readings/s and cell updates/s of the compiled grids, and the same for the straightforward
per-cell Python loop (fusion_mapper.reference) on a subset, measured in the same run, as a ratio.
Then the floor: the workload's (cell, m_O, m_E) updates, collected once with the kernel's own
row spans and evidence, applied as a scattered list by a compiled loop (state[cell] += value),
and each rule's time over it, with one thread and with all; with it, the time of evaluating the
sensor model alone at the same cells (a bound no kernel computing the same numbers goes under);
last, the four rules fused from one listing of the cones (fuse_together, as table1 fuses them),
per rule.

    python bench/bench_fusion.py [--subset 40]
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
from numba import get_num_threads, njit, prange, set_num_threads

from fusion_mapper.evidence import SMALL_ATAN_LIMIT, cell_list_evidence
from fusion_mapper.grids import fuse_together, make_grid
from fusion_mapper.raster import SPAN_LIMIT, columns, line_bounds, line_coefficients
from fusion_mapper.reference import reference_fuse
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.beam_bounds import annulus_bounds
from sonar_fusion_common.extent import lattice
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.world import load_world
from sonar_fusion_experiments.echo_models import model_for_echo
from sonar_sim.simulate import simulate


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


# the floor's list is made the kernel's way, one beam and one row at a time, by these two
@njit(cache=True, inline='always')
def beam_box(ox, oy, res, col0, row0, rows, cols, sx, sy, yaw, half_fov, inner, reach):
    """Local (r0, r1, c0, c1) of the cells whose centres may lie in the beam, clipped to the grid
    in floating point first (no integer overflow whatever the beam)."""
    xmin, xmax, ymin, ymax = annulus_bounds(sx, sy, yaw, half_fov, inner, reach)
    # global lattice indices, clamped in floating point to one cell beyond the grid
    c0 = int(math.ceil(min(max((xmin - ox) / res - 0.5, col0 - 1.0), col0 + float(cols)))) - col0
    c1 = int(math.floor(min(max((xmax - ox) / res - 0.5, col0 - 1.0), col0 + float(cols)))) - col0
    r0 = int(math.ceil(min(max((ymin - oy) / res - 0.5, row0 - 1.0), row0 + float(rows)))) - row0
    r1 = int(math.floor(min(max((ymax - oy) / res - 0.5, row0 - 1.0), row0 + float(rows)))) - row0
    return max(r0, 0), min(r1, rows - 1), max(c0, 0), min(c1, cols - 1)


@njit(cache=True)
def list_evidence(m_o, m_e, t, n, gx, dy, res, bx, c, s, hf, tan_hf, wide, reach2, inner2, r, echo,
                  k_e, k_o, dr, profile, rho_v):
    """The kernel's cell_list_evidence of cells given by x offsets gx[k] * res + bx (gx: the global
    column + 0.5; bx: grid anchor minus sensor x) and y offsets dy[k]."""
    dx = np.empty(n)
    for k in range(n):
        dx[k] = gx[k] * res + bx
    cell_list_evidence(m_o, m_e, t, n, dx, dy, c, s, hf, tan_hf, wide, reach2, inner2, r, echo, k_e, k_o, dr,
                       profile, rho_v)


@njit(cache=True)
def _collect(sx, sy, syaw, r, echo, half_fov, ox, oy, res, col0, row0, rows, cols, k_e, k_o, dr, profile, rho_v,
             cell, m_o, m_e, beam, off_x, off_y, fill):
    """Every (flat cell, m_O, m_E) the readings give, with its reading and offsets from the
    sensor (their count when ``fill`` is False)."""
    buf_o = np.zeros(cols)
    buf_e = np.zeros(cols)
    buf_t = np.zeros(cols)
    gxs = np.zeros(cols)
    dys = np.zeros(cols)
    n = 0
    for j in range(sx.shape[0]):
        reach = r[j] + dr if echo[j] else r[j]
        hf = half_fov[j]
        c = math.cos(syaw[j])
        s = math.sin(syaw[j])
        wide = hf > SMALL_ATAN_LIMIT
        tan_hf = math.tan(min(hf, SMALL_ATAN_LIMIT))
        r0, r1, c0, c1 = beam_box(ox, oy, res, col0, row0, rows, cols, sx[j], sy[j], syaw[j], hf, 0.0, reach)
        width = c1 - c0 + 1
        if width <= 0:
            continue
        t_span = tan_hf if not wide else (math.tan(hf) if hf < SPAN_LIMIT else -1.0)
        gx = col0 + c0 + 0.5
        bx = ox - sx[j]
        p = line_coefficients(c, s, t_span)
        for iy in range(r0, r1 + 1):
            dy = (row0 + iy + 0.5) * res + oy - sy[j]
            lo, hi = line_bounds(dy, c, s, t_span, p, reach * reach)
            k0, k1 = columns(lo, hi, bx, gx, 1.0 / res, width)
            if k1 < k0:
                continue
            m = k1 - k0 + 1
            for k in range(m):
                gxs[k] = gx + k0 + k
                dys[k] = dy
            list_evidence(buf_o, buf_e, buf_t, m, gxs, dys, res, bx, c, s, hf, tan_hf, wide, reach * reach, 0.0,
                          r[j], echo[j], k_e, k_o, dr, profile, rho_v)
            for k in range(m):
                if buf_o[k] > 0.0 or buf_e[k] > 0.0:
                    if fill:
                        cell[n] = iy * cols + c0 + k0 + k
                        m_o[n] = buf_o[k]
                        m_e[n] = buf_e[k]
                        beam[n] = j
                        off_x[n] = gxs[k] * res + bx
                        off_y[n] = dys[k]
                    n += 1
    return n


@njit(cache=True)
def _scatter(state, cell, value):
    """The floor, one thread: state[cell[i]] += value[i] over the list."""
    for i in range(cell.shape[0]):
        state[cell[i]] += value[i]


@njit(cache=True, parallel=True)
def _scatter_bands(state, cell, value, starts):
    """The floor, all threads: the list sorted into row bands, one band per thread."""
    for b in prange(starts.shape[0] - 1):
        for i in range(starts[b], starts[b + 1]):
            state[cell[i]] += value[i]


@njit(cache=True)
def _evaluate(beam, dx, dy, geom, r, echo, half_fov, k_e, k_o, dr, profile, rho_v, m_o, m_e, t):
    """The model at every update's cell, one reading's run at a time (nothing listed, nothing
    updated): what evaluating the sensor model alone costs. geom[j]: cos, sin, tan of the half-angle."""
    n = beam.shape[0]
    i = 0
    while i < n:
        j = beam[i]
        end = i + 1
        while end < n and beam[end] == j:
            end += 1
        reach = r[j] + dr if echo[j] else r[j]
        cell_list_evidence(m_o[i:end], m_e[i:end], t[i:end], end - i, dx[i:end], dy[i:end], geom[j, 0], geom[j, 1],
                           half_fov[j], geom[j, 2], half_fov[j] > SMALL_ATAN_LIMIT, reach * reach, 0.0, r[j], echo[j],
                           k_e, k_o, dr, profile, rho_v)
        i = end


def update_list(readings: Readings, world, model: SonarModel):
    """The workload's updates in reading order: flat cell, m_O, m_E (the kernel's own membership),
    and the arguments of _evaluate, the model alone at those cells."""
    from sonar_fusion_common.readings import Kind
    kinds = readings.kinds()
    echo = kinds == Kind.ECHO
    use = echo | ((kinds == Kind.NO_ECHO) & model.clear_on_max_reading)
    sel = readings.subset(np.flatnonzero(use))
    g = world.geometry
    ax, ay, col0, row0 = lattice(g)
    r = np.where(echo[use], sel.range, sel.max_range)
    yaw = (sel.yaw + np.pi) % (2.0 * np.pi) - np.pi
    args = (sel.x, sel.y, np.ascontiguousarray(yaw), np.ascontiguousarray(r), np.ascontiguousarray(echo[use]),
            np.ascontiguousarray(model.half_cone(sel.fov)), ax, ay, float(g.resolution), col0, row0,
            g.height, g.width, float(model.k_e), float(model.k_o), float(model.delta_r), model.profile_id,
            model.rho_v)
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    n = _collect(*args, empty_i, empty_f, empty_f, empty_i, empty_f, empty_f, False)
    cell, m_o, m_e = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n)
    beam, dx, dy = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n)
    _collect(*args, cell, m_o, m_e, beam, dx, dy, True)
    hf = args[5]
    geom = np.column_stack([np.cos(yaw), np.sin(yaw), np.tan(np.minimum(hf, SMALL_ATAN_LIMIT))])
    out_o, out_e, out_t = np.empty(n), np.empty(n), np.empty(n)
    model_args = (beam, dx, dy, geom, args[3], args[4], hf, *args[13:18], out_o, out_e, out_t)
    _evaluate(*model_args)
    assert np.array_equal(out_o, m_o) and np.array_equal(out_e, m_e)     # the same numbers as the list's
    return cell, m_o, m_e, model_args


def floor(world, cell: np.ndarray, value: np.ndarray, repeat: int) -> tuple[float, float]:
    """Best-of times of the scattered updates with one thread and with all (row bands)."""
    rows, cols = world.geometry.shape
    state = np.zeros(rows * cols)
    _scatter(state, cell[:10], value[:10])
    one = best_of(lambda: _scatter(state, cell, value), repeat)
    bands = get_num_threads()
    band = (cell // cols) * bands // rows
    order = np.argsort(band, kind='stable')
    c_sorted, v_sorted = cell[order], value[order]
    starts = np.searchsorted(band[order], np.arange(bands + 1)).astype(np.int64)
    _scatter_bands(state, c_sorted[:10], v_sorted[:10], np.array([0, 10], dtype=np.int64))
    every = best_of(lambda: _scatter_bands(state, c_sorted, v_sorted, starts), repeat)
    return one, every


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--subset', type=int, default=40, help='readings for the Python loop')
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--cone', choices=('axis', 'full'), default='axis',
                        help="the sensor model: the simulator's (axis echoes: 0.3 of the cone, no clearing) "
                             "or a real sonar's (the full cone, clearing on no echo)")
    args = parser.parse_args()
    world = load_world('lab')
    readings = Readings.from_scans(simulate(world, num_points=4500, seed=1))
    model = model_for_echo('axis') if args.cone == 'axis' else SonarModel()
    sub = readings.subset(slice(0, args.subset))
    print(f'workload: {len(readings)} readings on {world.name} ({world.geometry.width}x{world.geometry.height}), '
          f'{args.cone} cone model')
    print(f'{"rule":<16} {"compiled s":>10} {"readings/s":>11} {"updates/s":>11} '
          f'{"python s/rd":>11} {"speed-up":>9}')
    for rule in RULES:
        grid = make_grid(rule, world.geometry, model)
        grid.fuse(sub)                       # JIT warm-up (cached on disk after the first run)

        def run(grid=grid):
            grid.reset()
            grid.fuse(readings)

        t = best_of(run, args.repeat)
        updates = int(grid.count.sum())
        t_py = best_of(lambda rule=rule: reference_fuse(rule, world.geometry, sub, model, neighbour_safe=False), 1)
        per_reading_fast = t / len(readings)
        per_reading_py = t_py / len(sub)
        print(f'{rule:<16} {t:10.3f} {len(readings) / t:11.0f} {updates / t:11.3g} '
              f'{per_reading_py:11.4f} {per_reading_py / per_reading_fast:8.0f}x')
    cell, m_o, m_e, model_args = update_list(readings, world, model)
    evaluation = best_of(lambda: _evaluate(*model_args), args.repeat)
    threads = get_num_threads()
    f1, fall = floor(world, cell, m_o - m_e, args.repeat)
    print(f'\nfloor: {len(cell):,} scattered updates (float64): {f1:.3f} s on 1 thread, {fall:.3f} s on {threads}')
    print(f'the sensor model alone at those cells (nothing listed or updated), 1 thread: {evaluation:.3f} s = '
          f'{evaluation / f1:.1f} x the floor')
    print(f'{"rule":<16} {"1 thread s":>10} {"/ floor":>8} {f"{threads} threads s":>12} {"/ floor":>8}')
    for rule in RULES:
        row = []
        for n in (1, threads):
            set_num_threads(n)
            grid = make_grid(rule, world.geometry, model)

            def run(grid=grid):
                grid.reset()
                grid.fuse(readings)
            row.append(best_of(run, args.repeat))
        set_num_threads(threads)
        print(f'{rule:<16} {row[0]:10.3f} {row[0] / f1:8.1f} {row[1]:12.3f} {row[1] / fall:8.1f}')
    # the four rules from one listing of the cones (fuse_together, as table1 fuses): per rule
    row = []
    for n in (1, threads):
        set_num_threads(n)
        grids = [make_grid(rule, world.geometry, model) for rule in RULES]

        def run_all(grids=grids):
            for grid in grids:
                grid.reset()
            fuse_together(grids, readings)
        row.append(best_of(run_all, args.repeat) / len(RULES))
    set_num_threads(threads)
    print(f'{"all 4 together":<16} {row[0]:10.3f} {row[0] / f1:8.1f} {row[1]:12.3f} {row[1] / fall:8.1f}'
          '   (s per rule)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
