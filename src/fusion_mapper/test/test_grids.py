"""The compiled evidence grids against the per-cell reference, and their numerical bounds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.grids import make_grid
from fusion_mapper.sensor_model import SonarModel
from fusion_mapper.tiles import tile_counts
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.world import load_world

MODEL = SonarModel(k_e=0.5, k_o=0.9, delta_r=0.15)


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


def test_bad_rule_and_lambda():
    g = GridGeometry(width=4, height=4, resolution=0.1)
    with pytest.raises(ValueError, match='fusion_rule'):
        make_grid('fuzzy_min', g)
    with pytest.raises(ValueError, match='dombi_lambda'):
        make_grid('fuzzy_dombi', g, dombi_lambda=0.0)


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
                          Lattice(ox, oy, g.resolution, col0, row0, g.height, g.width, tile_counts(g.shape)[1]),
                          model.delta_r)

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


@pytest.mark.parametrize('rule', ['bayes', 'dempster_shafer'])
def test_scan_ids_start_again_below_the_32_bit_limit_without_changing_a_bit(rule):
    """The marks hold 32-bit scan ids; a grid whose ids reach the limit forgets its marks and
    starts at 0 again, and its maps stay bit for bit those of a grid that never got there."""
    from fusion_mapper import grid_store
    g = GridGeometry(width=40, height=40, resolution=0.1)
    scans = [Readings.build([2.0, 2.0, 2.0], [2.0, 2.0, 2.0], [0.1 * k, 0.1 * k + 0.2, 0.1 * k + 0.4],
                            [1.0, 1.2, 1.1], 0.5, 0.05, 3.0, [0, 0, 1]) for k in range(6)]
    fresh, worn = make_grid(rule, g, MODEL), make_grid(rule, g, MODEL)
    worn._scan_base = grid_store._MARK_LIMIT - 3
    for batch in scans:
        fresh.fuse(batch)
        worn.fuse(batch)
    assert worn._scan_base < 100            # it started again
    assert np.array_equal(worn.map(), fresh.map()) and np.array_equal(worn.count, fresh.count)
    assert worn._mark_scan.dtype == np.int32
