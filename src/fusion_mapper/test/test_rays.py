"""Laser beams as rays: the cells a beam passes through, the model on its axis, each scan's cells
updated once and occupied before free, beams cut at laser_max_range (values worked by hand)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.grids import make_grid
from fusion_mapper.laser import fuse_beams, laser_model
from fusion_mapper.rules import logit
from sonar_fusion_common.extent import lattice
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings

G = GridGeometry(width=80, height=60, resolution=0.1, origin_x=-2.0, origin_y=-1.0)


def beams(x, y, yaw, r, scan=None, max_range=80.0):
    return Readings.build(x, y, yaw, r, 0.01, 0.05, max_range, scan)


def cells_sampled(g: GridGeometry, x, y, yaw, length, step=2e-5) -> set[int]:
    """The cells a segment passes, by sampling it very finely (a reference for the traversal)."""
    t = np.arange(0.0, length, step)
    cols = np.floor((x + t * math.cos(yaw) - g.origin_x) / g.resolution).astype(int)
    rows = np.floor((y + t * math.sin(yaw) - g.origin_y) / g.resolution).astype(int)
    ok = (rows >= 0) & (rows < g.height) & (cols >= 0) & (cols < g.width)
    return set((rows[ok] * g.width + cols[ok]).tolist())


@pytest.mark.parametrize('seed', range(6))
def test_a_ray_touches_exactly_the_cells_its_segment_passes(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-1.5, 5.5, 2)
    yaw, r = rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 3.0)
    grid = make_grid('bayes', G)
    model = laser_model()
    fuse_beams(grid, beams([x], [y], [yaw], [r]), model)
    touched = set(np.flatnonzero(grid.count.ravel()).tolist())
    # an echo's ray goes on to r + delta_r (the far half of its band); its last cells may carry no evidence
    want = cells_sampled(G, x, y, yaw, r + model.delta_r)
    assert touched <= want and cells_sampled(G, x, y, yaw, r - 0.01) <= touched


def test_the_model_on_the_axis_worked_by_hand():
    grid = make_grid('bayes', G)
    fuse_beams(grid, beams([0.05], [0.05], [0.0], [2.0]), laser_model())
    m = grid.map()
    row, _ = G.world_to_cell(0.0, 0.05)

    def p(x):
        return m[row, G.world_to_cell(x, 0.05)[1]]
    # a cell well before the echo: eq. 11's P = (1 - k_E)/2; the hit cell (holding x = 2.05): (1 + k_O)/2
    assert logit(p(1.05)) == pytest.approx(logit((1 - 0.6) / 2), rel=1e-12)
    assert logit(p(2.05)) == pytest.approx(logit((1 + 0.9) / 2), rel=1e-12)
    # the cell in the band before the hit, centre 0.1 m short of r = 2.0 (rho = 1.9 = r - dr):
    # g_E = ((r - rho)/dr)^2 = 1, and occupancy (cusp) ((dr - d)/dr)^2 = 0: free, as the model says
    assert logit(p(1.95)) == pytest.approx(logit((1 - 0.6) / 2), rel=1e-9)
    assert math.isnan(p(2.25)) or not grid.seen()[row, G.world_to_cell(2.25, 0.05)[1]]   # beyond: nothing


def test_each_scan_updates_a_cell_once_and_occupied_before_free():
    # two beams of one scan: beam A ends in the cell (0, 20) = x 0.05, y 0.05 at 2 m; beam B
    # passes through that cell on its way (it grazes the wall through a doorway)
    x0, y0 = -1.95, 0.05
    one = make_grid('bayes', G)
    fuse_beams(one, beams([x0, x0], [y0, y0], [0.0, 0.0], [2.0, 4.0], scan=[0, 0]), laser_model())
    two = make_grid('bayes', G)
    fuse_beams(two, beams([x0, x0], [y0, y0], [0.0, 0.0], [2.0, 4.0], scan=[0, 1]), laser_model())
    hit = G.world_to_cell(0.05, 0.05)
    near = G.world_to_cell(-1.0, 0.05)
    # one scan: the hit cell keeps its occupancy, a free cell both beams pass is updated once
    assert logit(one.map()[hit]) == pytest.approx(logit(0.95), rel=1e-12)
    assert logit(one.map()[near]) == pytest.approx(logit(0.2), rel=1e-12) and one.count[near] == 1
    # two scans: both updates count, and the second beam's emptiness meets the hit cell
    assert logit(two.map()[near]) == pytest.approx(2 * logit(0.2), rel=1e-12) and two.count[near] == 2
    assert logit(two.map()[hit]) == pytest.approx(logit(0.95) + logit(0.2), rel=1e-9)


def test_beams_are_cut_at_laser_max_range():
    g = GridGeometry(width=500, height=20, resolution=0.1, origin_y=-1.0)
    for r in (40.0, math.inf):                   # an echo beyond the cut, and a no return
        grid = make_grid('bayes', g)
        stats = fuse_beams(grid, beams([0.05], [0.05], [0.0], [r]), laser_model(max_range=30.0))
        assert stats.fused == 1 and stats.no_echo == 1
        seen = np.flatnonzero(grid.seen()[g.world_to_cell(0.0, 0.05)[0]])
        assert seen.max() == 299 and (grid.map() <= 0.5).all()     # cleared to 30 m, nothing marked


def test_a_grown_grid_and_a_presized_one_hold_the_same_bits():
    rng = np.random.default_rng(7)
    n = 200
    b = beams(rng.uniform(0, 3, n), rng.uniform(0, 3, n), rng.uniform(-3, 3, n), rng.uniform(0.2, 6, n),
              scan=np.repeat(np.arange(20), 10))
    big = GridGeometry(width=192, height=192, resolution=0.1, origin_x=-6.4, origin_y=-6.4)
    small = GridGeometry(width=64, height=64, resolution=0.1)
    assert lattice(small)[:2] == lattice(big)[:2] == (0.0, 0.0)
    for rule in ('bayes', 'dempster_shafer', 'fuzzy_dombi'):
        a = make_grid(rule, big)
        fuse_beams(a, b, laser_model())
        c = make_grid(rule, small)
        c.grow(big)
        fuse_beams(c, b, laser_model())
        assert np.array_equal(a._state, c._state) and np.array_equal(a.count, c.count)


@pytest.mark.parametrize('rule', ['bayes', 'dempster_shafer', 'fuzzy_dombi'])
def test_runs_listed_on_one_thread_and_updated_on_another_hold_the_same_bits(rule, monkeypatch):
    """Large batches list the next run of scans while the last is updated: bit for bit one thread,
    in runs of one scan or many, a cell met by many scans in a row (the updates keep their order)."""
    from fusion_mapper import ray_kernel
    rng = np.random.default_rng(7)
    n = 3000
    x, y = rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)          # every scan near one corner
    batch = beams(x, y, rng.uniform(-math.pi, math.pi, n), np.where(rng.random(n) < 0.2, np.inf,
                  rng.uniform(0.2, 5.0, n)), scan=np.repeat(np.arange(n // 30), 30), max_range=6.0)
    model = laser_model()
    results = []
    for threads, chunk in ((1, 1 << 19), (2, 200), (2, 3000), (2, 1 << 19)):
        monkeypatch.setattr(ray_kernel, 'CHUNK_CELLS', chunk)
        monkeypatch.setattr(ray_kernel, 'PIPELINE_CELLS', 0)
        grid = make_grid(rule, G)
        monkeypatch.setattr('fusion_mapper.grids.get_num_threads', lambda t=threads: t)
        fuse_beams(grid, batch, model)
        results.append((grid._state, grid.count))
    runs = ray_kernel.chunks(batch.scan, ray_kernel.capacities(np.minimum(batch.range, 6.0), np.isfinite(batch.range),
                                                                0.1, 0.1), 200)
    assert len(runs) == n // 30                # the smallest runs hold one scan each
    for state, count in results[1:]:
        assert np.array_equal(state, results[0][0]) and np.array_equal(count, results[0][1])
    assert results[0][1].max() > 50


def test_runs_are_whole_scans_within_the_capacity():
    from fusion_mapper.ray_kernel import chunks
    scan = np.repeat(np.arange(10), [3, 1, 4, 1, 5, 9, 2, 6, 5, 3])
    caps = np.arange(len(scan)) % 5 + 1
    for most in (1, 7, 20, 1000):
        runs = chunks(scan, caps, most)
        assert runs[0][0] == 0 and runs[-1][1] == len(scan)
        assert all(a[1] == b[0] for a, b in zip(runs, runs[1:], strict=False))
        for b0, b1 in runs:
            assert b0 == 0 or scan[b0] != scan[b0 - 1]               # starts a scan
            assert caps[b0:b1].sum() <= most or len(set(scan[b0:b1])) == 1
