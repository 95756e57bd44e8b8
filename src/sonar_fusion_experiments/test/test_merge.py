"""Merging grids that fused parts of one run equals the grid that fused it all (fusion_mapper.merge)."""
from __future__ import annotations

import numpy as np
import pytest
from small_worlds import small_world

from fusion_mapper.grids import make_grid
from fusion_mapper.merge import MergeError, evidence_of, merge, merge_grids, union_geometry
from fusion_mapper.rules import RULES
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.errors import SonarFusionError
from sonar_fusion_common.extent import grown
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ring import make_ring
from sonar_sim.simulate import simulate

MODEL = SonarModel(k_e=0.5, k_o=0.9, delta_r=0.15)
TOLERANCE = 1e-12          # in P (the maps); counts and visits bitwise
# a lattice grid holding every cone of the run (3 m sonars in a 4 x 3 m room)
GEOMETRY = GridGeometry(width=120, height=100, resolution=0.1, origin_x=-4.0, origin_y=-3.0)


@pytest.fixture(scope='module')
def run() -> Readings:
    ring = make_ring(16, mount_radius=0.2, max_range=3.0)      # overlapping cones: neighbour-safe matters
    return Readings.from_scans(simulate(small_world(0.0), ring, num_points=60, seed=7))


def by_scans(readings: Readings, parts: int, interleaved: bool) -> list[Readings]:
    """The run's readings split between ``parts`` robots, whole scans each."""
    scans = readings.scan
    if interleaved:
        owner = scans % parts
    else:
        owner = np.minimum((scans - scans[0]) * parts // (int(scans[-1] - scans[0]) + 1), parts - 1)
    return [readings.subset(np.flatnonzero(owner == p)) for p in range(parts)]


def fed(rule: str, geometry: GridGeometry, batches: list[Readings], visits: np.ndarray | None = None,
        neighbour_safe: bool = True):
    grid = make_grid(rule, geometry, MODEL, dombi_lambda=2.5, neighbour_safe=neighbour_safe)
    for batch in batches:
        grid.fuse(batch)
    if visits is not None:
        grid.visit(visits)
    return grid


def assert_same_map(merged, single) -> None:
    assert merged.geometry == single.geometry
    assert np.array_equal(merged.count, single.count)
    assert np.array_equal(merged.visits, single.visits)
    assert np.array_equal(merged.seen(), single.seen())
    diff = np.abs(merged.map() - single.map())
    assert diff.max() <= TOLERANCE, diff.max()
    if single.rule == 'fuzzy_max':                     # max is exact: bitwise
        assert np.array_equal(merged.map(), single.map())


@pytest.mark.parametrize('rule', RULES)
@pytest.mark.parametrize('parts', [2, 3])
@pytest.mark.parametrize('interleaved', [False, True])
@pytest.mark.parametrize('neighbour_safe', [True, False])
def test_split_by_whole_scans_merges_to_the_one_grid_map(rule, parts, interleaved, neighbour_safe, run):
    pieces = by_scans(run, parts, interleaved)
    assert sum(len(p) for p in pieces) == len(run) and all(len(p) for p in pieces)
    cells = np.arange(0, GEOMETRY.width * GEOMETRY.height, 97)             # footprint visits, split too
    single = fed(rule, GEOMETRY, [run], np.concatenate([cells, cells[:50]]), neighbour_safe)
    grids = [fed(rule, GEOMETRY, [p], cells if i == 0 else cells[:50] if i == 1 else None, neighbour_safe)
             for i, p in enumerate(pieces)]
    merged = merge_grids(grids)
    assert_same_map(merged, single)
    assert single.count.sum() > 0 and (single.map()[single.seen()] != 0.5).mean() > 0.5


@pytest.mark.parametrize('rule', RULES)
def test_merged_grid_goes_on_fusing(rule, run):
    """A merged grid is a grid: fusing the rest of the run into it gives the one grid's map."""
    a, b, c = by_scans(run, 3, interleaved=False)
    merged = merge_grids([fed(rule, GEOMETRY, [a]), fed(rule, GEOMETRY, [b])])
    merged.fuse(c)
    assert_same_map(merged, fed(rule, GEOMETRY, [a, b, c]))


@pytest.mark.parametrize('rule', RULES)
def test_grids_of_different_extents_merge_on_their_union(rule, run):
    bigger = grown(GEOMETRY, -10.0, 1.0, -8.0, 1.0)        # grown down and left by whole chunks
    assert bigger.width > GEOMETRY.width and bigger.height > GEOMETRY.height
    first, second = by_scans(run, 2, interleaved=True)
    merged = merge_grids([fed(rule, GEOMETRY, [first]), fed(rule, bigger, [second])])
    assert_same_map(merged, fed(rule, bigger, [run]))
    # two grids side by side: the union holds both, with the initial state between them
    right = GridGeometry(width=20, height=10, resolution=0.1, origin_x=GEOMETRY.origin_x + 20.0, origin_y=5.0)
    geometry, offsets = union_geometry([evidence_of(fed(rule, GEOMETRY, [])), evidence_of(fed(rule, right, []))])
    assert (geometry.width, geometry.height) == (220, 100) and offsets == [(0, 0), (80, 200)]
    assert (geometry.origin_x, geometry.origin_y) == (GEOMETRY.origin_x, GEOMETRY.origin_y)


def test_the_merge_leaves_its_inputs_alone(run):
    first, second = by_scans(run, 2, interleaved=True)
    grids = [fed('bayes', GEOMETRY, [first]), fed('bayes', GEOMETRY, [second])]
    before = [g._state.copy() for g in grids]
    merge_grids(grids)
    assert all(np.array_equal(g._state, s) for g, s in zip(grids, before, strict=True))


def test_what_cannot_merge_exactly_is_refused():
    g = GEOMETRY
    cases = [
        ([make_grid('bayes', g), make_grid('dempster_shafer', g)], 'rule dempster_shafer'),
        ([make_grid('fuzzy_dombi', g, dombi_lambda=2.0), make_grid('fuzzy_dombi', g, dombi_lambda=3.0)],
         'dombi_lambda 3'),
        ([make_grid('bayes', g), make_grid('bayes', GridGeometry(width=10, height=10, resolution=0.05))],
         'resolution 0.05'),
        ([make_grid('bayes', g), make_grid('bayes', GridGeometry(width=10, height=10, resolution=0.1,
                                                                 origin_x=0.05))], 'not on the lattice'),
    ]
    for grids, words in cases:
        with pytest.raises(MergeError, match=words) as info:
            merge_grids(grids)
        assert isinstance(info.value, SonarFusionError) and 'grid 1' in str(info.value)
    with pytest.raises(MergeError, match='nothing to merge'):
        merge([])


@pytest.mark.parametrize('rule', RULES)
def test_laser_scans_split_between_grids_merge_to_the_one_grid_map(rule):
    """Rays (each scan's cells updated once): whole scans per grid merge exactly too."""
    from fusion_mapper.laser import fuse_beams, laser_model
    rng = np.random.default_rng(3)
    scans, beams = 40, 181
    x = np.repeat(rng.uniform(-1.0, 3.0, scans), beams)
    y = np.repeat(rng.uniform(-1.0, 3.0, scans), beams)
    yaw = np.tile(np.linspace(-np.pi / 2, np.pi / 2, beams), scans) + np.repeat(rng.uniform(-3, 3, scans), beams)
    r = rng.uniform(0.5, 4.0, scans * beams)
    r[rng.random(r.size) < 0.05] = np.inf                  # no returns
    readings = Readings.build(x, y, yaw, r, 0.0044, 0.05, 6.0, np.repeat(np.arange(scans), beams))
    model = laser_model()
    single = make_grid(rule, GEOMETRY, dombi_lambda=2.5)
    fuse_beams(single, readings, model)
    grids = []
    for part in by_scans(readings, 3, interleaved=True):
        grids.append(make_grid(rule, GEOMETRY, dombi_lambda=2.5))
        fuse_beams(grids[-1], part, model)
    assert_same_map(merge_grids(grids), single)
    assert single.count.sum() > scans * beams
