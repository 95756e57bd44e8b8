"""The compiled evidence grids against the per-cell reference, and their numerical bounds."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fusion_mapper.grids import DempsterShaferGrid, fuse_together, make_grid
from fusion_mapper.reference import reference_fuse
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ring import make_ring
from sonar_fusion_common.world import World, load_world
from sonar_sim.simulate import simulate

MODEL = SonarModel(k_e=0.5, k_o=0.9, delta_r=0.15)


def small_world() -> World:
    g = GridGeometry(width=40, height=30, resolution=0.1, origin_x=-1.0, origin_y=0.5)
    occ = np.zeros(g.shape, dtype=bool)
    occ[:2] = occ[-2:] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[12:16, 18:22] = True
    occ[5:7, 28:35] = True
    return World('small', g, occ, np.ones_like(occ))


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


def test_neighbour_safe_keeps_the_obstacle_a_neighbour_sees():
    """Two sonars of one scan at yaw +10 and -10 deg (30 deg cones overlap in [-5, 5] deg).

    A post about 3 deg right of the robot's heading, 2 m away, lies at the edge of A's cone
    (13 deg off A's axis) and well inside B's (7 deg off). A's echo marks it weakly; B's axis
    misses it and reads 4 m, so B's strong free-space evidence sweeps over the post."""
    g = GridGeometry(width=60, height=40, resolution=0.1)
    x0, y0 = 0.55, 2.05
    row, col = g.world_to_cell(x0 + 2.0 * math.cos(math.radians(-3)), y0 + 2.0 * math.sin(math.radians(-3)))
    cx, cy = g.cell_center(row, col)
    rho, bearing = math.hypot(cx - x0, cy - y0), math.atan2(cy - y0, cx - x0)
    readings = Readings.build([x0, x0], [y0, y0], [math.radians(10.0), math.radians(-10.0)], [rho, 4.0],
                              math.radians(30.0), 0.15, 10.0, [0, 0])
    # by hand: A's h = 1 - (t_A / 15deg)^2, m_O = 0.9 h_A; B's m_E = 0.5 h_B (rho < 4 - dr)
    h_a = 1 - ((bearing - math.radians(10)) / math.radians(15)) ** 2
    h_b = 1 - ((bearing + math.radians(10)) / math.radians(15)) ** 2
    p_a, p_b = (1 + 0.9 * h_a) / 2, (1 - 0.5 * h_b) / 2           # eq. 11
    erased = p_a * p_b / (p_a * p_b + (1 - p_a) * (1 - p_b))      # eq. 12
    assert erased < 0.5 < p_a
    results = {}
    for safe in (False, True):
        grid = make_grid('bayes', g, MODEL, neighbour_safe=safe)
        grid.fuse(readings)
        results[safe] = grid.map()[row, col]
    assert results[False] == pytest.approx(erased, abs=1e-9)
    assert results[True] == pytest.approx(p_a, abs=1e-9)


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


def test_nan_and_bad_readings_never_reach_the_grid():
    world = load_world('lab')
    good = Readings.build([5.0], [5.0], [0.0], [3.0], math.radians(30), 0.15, 10.0, [0])
    bad = Readings.build([5.0, 5.0, np.nan, 5.0], [5.0] * 4, [0.0, 0.0, 0.0, np.inf],
                         [np.nan, -np.inf, 3.0, 3.0], math.radians(30), 0.15, 10.0, [1, 2, 3, 4])
    a = make_grid('dempster_shafer', world.geometry)
    a.fuse(good)
    b = make_grid('dempster_shafer', world.geometry)
    b.fuse(good)
    stats = b.fuse(bad)
    assert stats.invalid == 3 and stats.too_close == 1 and stats.fused == 0
    assert np.array_equal(a.map(), b.map()) and np.array_equal(a.count, b.count)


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


def test_bad_rule_and_lambda():
    g = GridGeometry(width=4, height=4, resolution=0.1)
    with pytest.raises(ValueError, match='fusion_rule'):
        make_grid('fuzzy_min', g)
    with pytest.raises(ValueError, match='dombi_lambda'):
        make_grid('fuzzy_dombi', g, dombi_lambda=0.0)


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


def test_bands_share_the_work_not_the_rows():
    """Threads get bands of about equal work: with every beam in the top tenth of the grid the
    cut between two bands falls inside that tenth (an even split of the rows would leave one
    thread idle); the edges always run from 0 to the last row, in order, whatever the beams."""
    from fusion_mapper.kernel import band_edges

    def boxes(spans):
        b = np.full((len(spans), 8), -1, dtype=np.int64)
        b[:, :4] = np.array(spans, dtype=np.int64).reshape(-1, 4)
        return b
    top = boxes([(0, 9, 0, 99)] * 50)
    edges = band_edges(top, 100, 2)
    assert edges[0] == 0 and edges[2] == 100 and 1 <= edges[1] <= 10
    even = boxes([(r, r, 0, 9) for r in range(100)])
    assert abs(band_edges(even, 100, 2)[1] - 50) <= 1
    assert list(band_edges(even, 100, 4)) == [0, 25, 50, 75, 100]
    for spans in ([(-1, -1, -1, -1)], [(5, 5, 0, 0)], [(0, 99, 0, 0)] * 3):
        for bands in (1, 2, 3, 7):
            e = band_edges(boxes(spans), 100, bands)
            assert e[0] == 0 and e[-1] == 100 and len(e) == bands + 1 and np.all(np.diff(e) >= 0)
    assert list(band_edges(boxes([]), 100, 2)) == [0, 50, 100]        # no work: rows shared evenly


def test_sqrt_below_is_the_exact_limit():
    """sqrt(x) < r exactly when x <= sqrt_below(r): the no-echo beams' square-root-free test."""
    from fusion_mapper.evidence import sqrt_below
    rng = np.random.default_rng(4)
    rs = np.concatenate([rng.uniform(0.0, 20.0, 2000), 10.0 ** rng.uniform(-300, 300, 500),
                         [0.5, 1.0, 1.3, 2.5, 5e-324, 1e300, np.finfo(float).max, math.inf]])
    for r, x in zip(rs, sqrt_below(rs), strict=True):
        above = math.nextafter(x, math.inf)          # inf past the largest double: sqrt(inf) >= any r
        assert math.sqrt(x) < r and math.sqrt(above) >= r, r
    assert sqrt_below(np.array([0.0, -1.0, math.nan])).tolist() == [-1.0] * 3


def _model_at_centres(g: GridGeometry, model: SonarModel, x: float, y: float, yaw: float, r: float, echo: bool,
                      hf: float, inner: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(m_O, m_E) of one beam at every cell centre of ``g`` (flat), the model evaluated with its
    square root (cell_list_evidence) from the offsets the kernel computes; ``yaw`` as the grid
    wraps it, ``r`` the echo or the no-echo beam's range, ``inner`` the nearest distance counted."""
    from fusion_mapper.evidence import SMALL_ATAN_LIMIT, cell_list_evidence
    from sonar_fusion_common.extent import lattice
    ox, oy, col0, row0 = lattice(g)
    cols, rows = np.meshgrid(np.arange(g.width), np.arange(g.height))
    dx = ((col0 + cols.ravel()) + 0.5) * g.resolution + (ox - x)
    dy = ((row0 + rows.ravel()) + 0.5) * g.resolution + (oy - y)
    n = dx.size
    m_o, m_e, t = np.zeros(n), np.zeros(n), np.zeros(n)
    reach = r + model.delta_r if echo else r
    cell_list_evidence(m_o, m_e, t, n, dx, dy, math.cos(yaw), math.sin(yaw), hf, math.tan(min(hf, SMALL_ATAN_LIMIT)),
                       hf > SMALL_ATAN_LIMIT, reach * reach, inner * inner, r, bool(echo), model.k_e, model.k_o,
                       model.delta_r, model.profile_id, 0.0)
    return m_o, m_e


def test_every_listed_cell_gets_the_model_of_its_centre():
    """One reading into a fuzzy_max grid leaves each cell at max(0, the model at its centre), the
    model evaluated with its square root (cell_list_evidence), bit for bit: so the kernel's
    shortcuts (no-echo beams and surely free chunks without a square root, the spans) change no
    cell. Poses on cell centres and ranges at cell-centre distances put cells on the edges r,
    r - delta_r and r + delta_r; random readings do the rest."""
    g = GridGeometry(width=64, height=64, resolution=0.1, origin_x=-3.2, origin_y=-3.2)
    rng = np.random.default_rng(8)
    probes = [(0.05, 0.05, math.atan2(4, 3), r, 10.0) for r in (0.5, 0.75, 1.0, 1.25, 1.5, 2.5)]
    probes += [(0.05, 0.05, math.atan2(4, 3), 10.0, m) for m in (0.5, 1.0, 1.3, 2.5)]       # no echo at m
    probes += [(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi),
                rng.choice([rng.uniform(0.3, 2.8), 10.0]), rng.choice([10.0, rng.uniform(0.5, 2.8)]))
               for _ in range(150)]
    for fov_scale in (1.0, 0.3):
        model = SonarModel(fov_scale=fov_scale)
        for x, y, yaw, r, max_range in probes:
            grid = make_grid('fuzzy_max', g, model, neighbour_safe=False)
            grid.fuse(Readings.build([x], [y], [yaw], [r], [math.radians(30.0)], [0.1], [max_range]))
            echo = r < max_range
            a = float((np.float64(yaw) + np.pi) % (2.0 * np.pi) - np.pi)     # the yaw as the grid wraps it
            m_o, m_e = _model_at_centres(g, model, x, y, a, r if echo else max_range, echo,
                                         math.radians(30.0) / 2 * fov_scale)
            assert np.array_equal(grid.mu_e.ravel(), np.maximum(m_e, 0.0)), (x, y, yaw, r, max_range)
            assert np.array_equal(grid.mu_o.ravel(), np.maximum(m_o, 0.0)), (x, y, yaw, r, max_range)


def _ring_batch(sensors: int, poses: int, seed: int, fov_deg: float = 30.0, at: tuple[float, float] = (0.0, 0.0)
                ) -> Readings:
    """Readings of a ring of ``sensors`` sonars of ``fov_deg`` on a 0.2 m circle, one scan per
    robot pose, random echoes (a quarter of them no echo, max range 3 m)."""
    rng = np.random.default_rng(seed)
    x, y, yaw, r = [], [], [], []
    for _ in range(poses):
        px, py, pt = at[0] + rng.uniform(-1, 1), at[1] + rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)
        for i in range(sensors):
            a = pt + 2 * math.pi * i / sensors
            x.append(px + 0.2 * math.cos(a))
            y.append(py + 0.2 * math.sin(a))
            yaw.append(a)
            r.append(3.0 if rng.random() < 0.25 else rng.uniform(0.3, 2.8))
    scan = np.repeat(np.arange(poses), sensors)
    return Readings.build(x, y, yaw, r, math.radians(fov_deg), 0.1, 3.0, scan=scan)


@pytest.mark.parametrize('sensors, fov_deg, at', [(8, 30.0, (0.0, 0.0)), (24, 30.0, (0.0, 0.0)), (8, 100.0, (0.0, 0.0)),
                                                  (6, 170.0, (0.0, 0.0)), (8, 30.0, (452_000.0, 5_210_000.0)),
                                                  (24, 30.0, (-452_000.0, 5_210_000.0))])
def test_neighbour_passes_are_kept_wherever_a_cell_could_need_them(sensors, fov_deg, at):
    """passes_needed against brute force: wherever a cell that echo j marks occupied gets
    emptiness from beam k of the same scan, j gets its marking pass and k its protected one. And
    the passes are left out where no cone reaches another: a ring of 8 radial sonars (45 degrees
    apart, 30 degree cones) needs none although their boxes overlap; a ring of 24 needs most, and
    so do wide cones (100 degrees: the arctangent path and a wide hull; 170: boxes alone). The
    same far from the origin (UTM-sized coordinates)."""
    from fusion_mapper.kernel import Batch, Lattice, passes_needed
    from sonar_fusion_common.extent import lattice
    g = GridGeometry(width=96, height=96, resolution=0.1, origin_x=at[0] - 4.8, origin_y=at[1] - 4.8)
    ox, oy, col0, row0 = lattice(g)
    model = SonarModel()
    readings = _ring_batch(sensors, 12, seed=sensors, fov_deg=fov_deg, at=at)
    echo = readings.range < readings.max_range
    r = np.where(echo, readings.range, readings.max_range)
    yaw = (readings.yaw + np.pi) % (2.0 * np.pi) - np.pi
    hf = readings.fov / 2.0
    needs = passes_needed(Batch(readings.x, readings.y, yaw, r, echo, hf, readings.scan),
                          Lattice(ox, oy, g.resolution, col0, row0, g.height, g.width), model.delta_r)

    def evidence(j, inner):
        return _model_at_centres(g, model, readings.x[j], readings.y[j], yaw[j], r[j], echo[j], hf[j], inner)
    marked = [evidence(j, max(r[j] - model.delta_r, 0.0))[0] > 0.0 if echo[j] else None for j in range(len(r))]
    emptied = [evidence(k, 0.0)[1] > 0.0 for k in range(len(r))]
    truth = np.zeros_like(needs)
    for j in range(len(r)):
        for k in range(len(r)):
            if j != k and readings.scan[j] == readings.scan[k] and echo[j] and (marked[j] & emptied[k]).any():
                truth[j, 0] = truth[k, 1] = True
    assert not (truth & ~needs).any()                      # never a pass left out that a cell needs
    if fov_deg < 45.0 and sensors == 8:
        assert not needs.any()
    else:
        assert truth[:, 0].mean() > 0.5 and needs[:, 0].mean() > 0.5
