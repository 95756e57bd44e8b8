"""The tiled storage: positions, dense round trips, growth, and memory that follows what was seen."""
from __future__ import annotations

import numpy as np
import pytest

from fusion_mapper.grids import make_grid
from fusion_mapper.tiles import (
    TILE,
    cell_index,
    from_flat,
    give_back,
    indices,
    regrid,
    tiled_size,
    to_dense,
    write_dense,
    zeros,
)
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings

SHAPES = [(1, 1), (31, 33), (64, 64), (70, 37), (129, 200)]


@pytest.mark.parametrize('shape', SHAPES)
def test_every_cell_has_its_own_position_and_the_dense_view_puts_it_back(shape):
    rows, cols = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing='ij')
    pos = indices(rows, cols, shape)
    assert len(np.unique(pos)) == rows.size and pos.max() < tiled_size(shape)
    tcols = -(-shape[1] // TILE)
    assert all(cell_index(int(r), int(c), tcols) == p for r, c, p in zip(rows.ravel()[::7], cols.ravel()[::7],
                                                                            pos.ravel()[::7], strict=True))
    assert np.array_equal(from_flat(np.arange(rows.size), shape), pos.ravel())
    tiled = np.zeros(tiled_size(shape))
    dense = np.random.default_rng(1).random(shape)
    tiled[pos] = dense
    assert np.array_equal(to_dense(tiled, shape), dense)
    for r0, r1 in ((0, 1), (3, 40), (32, 64), (shape[0] - 1, shape[0] + 5)):
        assert np.array_equal(to_dense(tiled, shape, r0, r1), dense[r0:r1])


@pytest.mark.parametrize('shape', SHAPES)
def test_write_dense_leaves_tiles_that_are_zero_in_every_layer(shape):
    rng = np.random.default_rng(2)
    dense = np.where(rng.random((3, *shape)) < 0.002, rng.random((3, *shape)), 0.0)
    dense[:, :TILE, :TILE] = 0.0             # the first tile holds nothing
    tiled = np.zeros((3, tiled_size(shape)))
    write_dense(tiled, dense)
    assert np.array_equal(to_dense(tiled, shape), dense)
    marked = np.full((3, tiled_size(shape)), 7.0)
    write_dense(marked, dense)                   # only tiles holding something are written
    back = to_dense(marked, shape)
    nonzero = dense.any(axis=0)
    assert np.array_equal(back[:, nonzero], dense[:, nonzero])
    assert (back[:, :TILE, :TILE] == 7.0).all()


@pytest.mark.parametrize('offset', [(0, 0), (32, 64), (5, 0), (0, 7), (33, 45)])
def test_regrid_moves_every_cell_and_consumes_the_source(offset):
    old, new = (70, 37), (70 + 40 + offset[0], 37 + 50 + offset[1])
    rng = np.random.default_rng(3)
    dense = np.where(rng.random((2, *old)) < 0.05, rng.random((2, *old)), 0.0)
    tiled = zeros((2, tiled_size(old)), np.float64)
    write_dense(tiled, dense)
    moved = regrid(tiled, old, new, offset)
    want = np.zeros((2, *new))
    want[:, offset[0]:offset[0] + old[0], offset[1]:offset[1] + old[1]] = dense
    assert np.array_equal(to_dense(moved, new), want)


def test_given_back_memory_reads_as_zeros_and_the_rest_is_kept():
    a = zeros((3, 1 << 18), np.float64)
    a[:] = 1.0
    give_back(a[1])
    assert a[1].max() == 0.0 and a[0].min() == 1.0 and a[2].min() == 1.0


def _rss_mb() -> float:
    with open('/proc/self/status') as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith('VmRSS')) / 1024.0


@pytest.mark.parametrize('rule', ['bayes', 'dempster_shafer'])
def test_a_huge_grid_takes_memory_only_where_readings_reached(rule):
    """A 4096 x 4096 grid (dense: 0.5 GB of Bayes state, counts and marks, 1 GB for
    Dempster-Shafer) with one robot's readings in a corner holds a few MB, and grows by moving only
    the tiles it holds."""
    g = GridGeometry(width=4096, height=4096, resolution=0.1)
    make_grid(rule, GridGeometry(width=64, height=64, resolution=0.1)).fuse(_readings(50))   # compiled first
    before = _rss_mb()
    grid = make_grid(rule, g)
    grid.fuse(_readings(400))
    grid.grow(GridGeometry(width=4096 + 64, height=4096 + 64, resolution=0.1, origin_x=-3.2, origin_y=-6.4))
    grid.fuse(_readings(400))
    grown = _rss_mb() - before
    assert grown < 40.0, f'{grown:.0f} MB for readings over {grid.allocated_cells()} cells'
    assert 0 < grid.allocated_cells() < 40 * 1024
    assert grid.count.sum() > 0


def test_a_grown_grid_holds_bitwise_what_a_pre_sized_one_does():
    small = GridGeometry(width=90, height=70, resolution=0.1, origin_x=1.3, origin_y=0.7)
    big = GridGeometry(width=200, height=150, resolution=0.1, origin_x=-1.9, origin_y=-2.5)
    for rule in ('fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer'):
        grown, sized = make_grid(rule, small), make_grid(rule, big)
        # the first batch within the small grid (its cones end on it), the second anywhere
        first, second = _readings(200, seed=4, at=(5.0, 4.0), reach=1.5), _readings(200, seed=5, at=(8.0, 6.0))
        grown.fuse(first)
        grown.grow(big)
        grown.fuse(second)
        sized.fuse(first)
        sized.fuse(second)
        assert np.array_equal(grown._state, sized._state) and np.array_equal(grown.count, sized.count), rule
        assert np.array_equal(grown.map(), sized.map(), equal_nan=True), rule


def _readings(n: int, seed: int = 0, at: tuple[float, float] = (3.0, 3.0), reach: float = 3.0) -> Readings:
    rng = np.random.default_rng(seed)
    return Readings.build(at[0] + rng.uniform(-1, 1, n), at[1] + rng.uniform(-1, 1, n), rng.uniform(-3, 3, n),
                          rng.uniform(0.3, reach, n), 0.4, 0.05, reach, np.repeat(np.arange(n // 8 + 1), 8)[:n])
