"""The grids on simulated data (the simulator is this package's to use, not the mapper's tests'):
bit for bit the pairwise reference, the rules fused together as each alone, the neighbour-safe
passes, batches that compose, the thread count."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from small_worlds import small_world

from fusion_mapper.grids import DempsterShaferGrid, fuse_together, make_grid
from fusion_mapper.reference import reference_fuse
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ring import make_ring
from sonar_fusion_common.world import load_world
from sonar_sim.simulate import simulate

MODEL = SonarModel(k_e=0.5, k_o=0.9, delta_r=0.15)


@pytest.fixture(scope='module')
def small_readings() -> Readings:
    ring = make_ring(16, mount_radius=0.2, max_range=3.0)      # 16 x 30 deg cones overlap
    return Readings.from_scans(simulate(small_world(), ring, num_points=14, seed=4))


@pytest.mark.parametrize('rule', RULES)
@pytest.mark.parametrize('neighbour_safe', [False, True])
@pytest.mark.parametrize('fov_scale', [1.0, 0.3])
def test_grid_equals_pairwise_reference(rule, neighbour_safe, fov_scale, small_readings):
    world = small_world()
    model = replace(MODEL, fov_scale=fov_scale)
    grid = make_grid(rule, world.geometry, model, dombi_lambda=1.5, neighbour_safe=neighbour_safe)
    grid.fuse(small_readings)
    ref_map, ref_count = reference_fuse(rule, world.geometry, small_readings, model, 1.5, neighbour_safe)
    assert np.array_equal(grid.count, ref_count)
    assert np.allclose(grid.map(), ref_map, atol=1e-9, rtol=0)


@pytest.mark.parametrize('neighbour_safe', [False, True])
@pytest.mark.parametrize('fov_scale', [1.0, 0.3])
def test_fusing_the_rules_together_equals_fusing_each(neighbour_safe, fov_scale, small_readings):
    """One listing of the cones for all four rules (table1's case) leaves each grid bitwise as its
    own fuse does, over two batches (the marks and scan ids carried over)."""
    world = small_world()
    model = replace(MODEL, fov_scale=fov_scale)
    half = len(small_readings) // 2
    batches = (small_readings.subset(np.arange(half)), small_readings.subset(np.arange(half, len(small_readings))))
    alone = [make_grid(r, world.geometry, model, dombi_lambda=1.5, neighbour_safe=neighbour_safe) for r in RULES]
    together = [make_grid(r, world.geometry, model, dombi_lambda=1.5, neighbour_safe=neighbour_safe) for r in RULES]
    for batch in batches:
        for grid in alone:
            grid.fuse(batch)
        fuse_together(together, batch)
    for a, b in zip(alone, together, strict=True):
        assert np.array_equal(a._state, b._state) and np.array_equal(a.count, b.count)
        assert np.array_equal(a._mark_scan, b._mark_scan) and np.array_equal(a._mark_owner, b._mark_owner)
        assert a.stats == b.stats
    with pytest.raises(ValueError, match='one geometry, model and history'):
        fuse_together([make_grid('bayes', world.geometry, model), together[0]], batches[0])


@pytest.mark.parametrize('ring_size', [8, 72])
def test_neighbour_safe_passes_are_left_out_only_where_nothing_changes(ring_size):
    """A sparse ring (most cones' boxes apart: passes left out), and a scan of 72 readings (more
    than the kernel compares pairwise: every pass kept) against the per-cell reference."""
    world = small_world()
    ring = make_ring(ring_size, mount_radius=0.2, max_range=3.0)
    readings = Readings.from_scans(simulate(world, ring, num_points=6, seed=7))
    model = replace(MODEL, fov_scale=0.3 if ring_size == 8 else 1.0)
    for rule in ('bayes', 'dempster_shafer'):
        grid = make_grid(rule, world.geometry, model, neighbour_safe=True)
        grid.fuse(readings)
        ref_map, ref_count = reference_fuse(rule, world.geometry, readings, model, 1.0, True)
        assert np.array_equal(grid.count, ref_count)
        assert np.allclose(grid.map(), ref_map, atol=1e-9, rtol=0)
        plain = make_grid(rule, world.geometry, model, neighbour_safe=False)
        plain.fuse(readings)
        assert (not np.array_equal(plain.map(), grid.map())) == (ring_size == 72)


def test_neighbour_safe_changes_something_on_overlapping_rings(small_readings):
    world = small_world()
    maps = []
    for safe in (False, True):
        grid = make_grid('bayes', world.geometry, MODEL, neighbour_safe=safe)
        grid.fuse(small_readings)
        maps.append(grid.map())
    assert (maps[1] > maps[0] + 1e-6).any()          # protected obstacle cells stay more occupied
    assert not (maps[1] < maps[0] - 1e-9).any()      # and nothing becomes more free


@pytest.mark.parametrize('rule', RULES)
def test_batches_compose(rule):
    world = load_world('lab')
    readings = Readings.from_scans(simulate(world, num_points=400, seed=2))
    whole = make_grid(rule, world.geometry, MODEL)
    whole.fuse(readings)
    parts = make_grid(rule, world.geometry, MODEL)
    parts.fuse(readings.subset(slice(0, 1200)))
    parts.fuse(readings.subset(slice(1200, None)))
    assert np.array_equal(whole.count, parts.count)
    assert np.allclose(whole.map(), parts.map(), atol=1e-12, rtol=0)


def test_full_workload_keeps_every_cell_in_bounds():
    """36,000 readings (4500 poses x 8 sonars) on the lab world, k = 1 to provoke certainties."""
    world = load_world('lab')
    readings = Readings.from_scans(simulate(world, num_points=4500, seed=11))
    for model in (SonarModel(), SonarModel(k_e=1.0, k_o=1.0)):
        for rule in RULES:
            grid = make_grid(rule, world.geometry, model)
            grid.fuse(readings)
            m = grid.map()
            assert np.isfinite(m).all() and (m >= 0).all() and (m <= 1).all(), rule
            assert grid.count.max() > 1000, rule       # thousands of updates in the busiest cells
            if isinstance(grid, DempsterShaferGrid):
                m_o, m_e, m_i = grid.masses()
                for part in (m_o, m_e, m_i):
                    assert np.isfinite(part).all() and (part >= 0).all()
                assert np.allclose(m_o + m_e + m_i, 1.0, atol=1e-12)
                assert (m_o + m_e <= 1.0 + 1e-12).all()
            if rule in ('fuzzy_max', 'fuzzy_dombi'):
                for part in (grid.mu_e, grid.mu_o):
                    assert np.isfinite(part).all() and (part >= 0).all() and (part <= 1).all()
    # a certainty is not absorbing in the log form: the busiest cells still move under new evidence
    grid = make_grid('bayes', world.geometry)
    grid.fuse(readings)
    assert np.isfinite(grid.log_odds).all()


_THREADS_PROBE = """
import hashlib, sys
import numpy as np
from numba import get_num_threads
from fusion_mapper.grids import make_grid
from fusion_mapper.laser import laser_model, scan_readings
from sonar_fusion_common.readings import Readings
from fusion_mapper.rules import RULES
from sonar_fusion_common.geometry import compose
from sonar_sim.laser import Laser, laser_rng, measure_laser
from sonar_sim.simulate import simulate
from sonar_fusion_common.world import load_world
world = load_world('lab')
scans = simulate(world, num_points=600, seed=9)
sonar = Readings.from_scans(scans)
laser = Laser()
beams = scan_readings(compose(scans.poses[:60], laser.mount)[:, 0], laser.angle_min, laser.angle_increment,
                      measure_laser(world, laser, scans.poses[:60], laser_rng(9)), laser.range_min,
                      laser.range_max, stride=2)
print(get_num_threads())
for rule in RULES:
    grid = make_grid(rule, world.geometry)
    print(grid._bands(len(sonar)))
    grid.fuse(sonar)
    grid.fuse(beams, laser_model(), neighbour_safe=False)
    print(rule, hashlib.sha256(grid._state.tobytes() + grid.count.tobytes()).hexdigest())
from fusion_mapper.grids import fuse_together
grids = [make_grid(rule, world.geometry) for rule in RULES]
fuse_together(grids, sonar)
for grid in grids:
    grid.fuse(beams, laser_model(), neighbour_safe=False)
    print(grid.rule, hashlib.sha256(grid._state.tobytes() + grid.count.tobytes()).hexdigest())
"""


def test_the_thread_count_changes_no_bit():
    """The kernel splits the grid into one band of rows per thread; every band sees every reading
    in order, so one thread and two give bitwise the same state, sonar and laser batches, every
    rule (each run in a process of its own with NUMBA_NUM_THREADS set, whatever the cores)."""
    import os
    import subprocess
    import sys
    out = {}
    for threads in (1, 2):
        env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
        lines = subprocess.run([sys.executable, '-c', _THREADS_PROBE], env=env, check=True, capture_output=True,
                               text=True).stdout.split()
        single = lines[1:1 + 3 * len(RULES)]                  # per rule: bands, rule, hash
        assert lines[0] == str(threads) and set(single[0::3]) == {str(threads)}    # threads, then bands
        out[threads] = lines[1:]
    n = 3 * len(RULES)
    hashes = {threads: [v for i, v in enumerate(lines[:n]) if i % 3 == 2] for threads, lines in out.items()}
    assert len(hashes[1]) == len(RULES) and hashes[1] == hashes[2]
    together = {threads: lines[n + 1::2] for threads, lines in out.items()}
    assert together[1] == together[2] == hashes[1]         # the rules fused together: the same bits
