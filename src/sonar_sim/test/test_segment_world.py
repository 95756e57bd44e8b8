"""Segment worlds: walls with openings and exact ray casts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sonar_sim import segment_world
from sonar_sim.segment_world import cast, cast_index, rectangle, wall


def test_a_wall_with_openings_keeps_the_pieces_between_them():
    segs = wall(0.0, 0.0, 10.0, 0.0, openings=[(6.0, 7.0), (2.0, 3.0)])
    np.testing.assert_allclose(segs, [[0, 0, 2, 0], [3, 0, 6, 0], [7, 0, 10, 0]])
    # an opening at an end, one running past it, and one along a diagonal wall
    np.testing.assert_allclose(wall(0.0, 0.0, 4.0, 0.0, openings=[(0.0, 1.0), (3.5, 9.0)]), [[1, 0, 3.5, 0]])
    diag = wall(0.0, 0.0, 3.0, 4.0, openings=[(1.0, 2.0)])
    np.testing.assert_allclose(diag, [[0, 0, 0.6, 0.8], [1.2, 1.6, 3.0, 4.0]])
    assert wall(0.0, 0.0, 1.0, 0.0, openings=[(0.0, 1.0)]).shape == (0, 4)
    with pytest.raises(ValueError):
        wall(1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        wall(0.0, 0.0, 1.0, 0.0, openings=[(0.5, 0.5)])


def test_rays_from_inside_a_room_meet_its_walls_exactly():
    room = rectangle(0.0, 0.0, 10.0, 6.0)
    angles = np.radians([0.0, 90.0, 180.0, 270.0, 45.0])
    d = cast(room, np.full(5, 3.0), np.full(5, 2.0), angles, 80.0)
    np.testing.assert_allclose(d, [7.0, 4.0, 3.0, 2.0, 4.0 * math.sqrt(2.0)])
    # which wall: right, top, left, bottom, and the top again (the 45 degree ray meets it first)
    d2, which = cast_index(room, np.full(5, 3.0), np.full(5, 2.0), angles, 80.0)
    np.testing.assert_array_equal(which, [1, 2, 3, 0, 2])
    np.testing.assert_array_equal(d2, d)
    assert cast_index(room, [3.0], [2.0], [0.0], 6.9)[1][0] == -1
    # beyond max_range, or through a doorway into nothing: no return
    assert np.isinf(cast(room, [3.0], [2.0], [0.0], 6.9))[0]
    door = np.vstack([wall(10.0, 0.0, 10.0, 6.0, openings=[(1.5, 2.5)]), rectangle(0.0, 0.0, 10.0, 6.0)[[0, 2, 3]]])
    assert np.isinf(cast(door, [3.0], [2.0], [0.0], 80.0))[0]
    assert cast(door, [3.0], [1.0], [0.0], 80.0)[0] == pytest.approx(7.0)


def test_rays_along_a_wall_and_behind_the_origin_do_not_hit_it():
    seg = np.array([[0.0, 0.0, 5.0, 0.0]])
    assert np.isinf(cast(seg, [-1.0], [0.0], [0.0], 80.0))[0]         # collinear
    assert np.isinf(cast(seg, [2.0], [1.0], [math.pi / 2], 80.0))[0]  # the wall is behind
    assert cast(seg, [5.0], [1.0], [-math.pi / 2], 80.0)[0] == pytest.approx(1.0)  # its end point
    assert np.isinf(cast(np.zeros((0, 4)), [0.0], [0.0], [0.0], 80.0))[0]


def test_chunked_casts_equal_one_brute_force_cast(monkeypatch):
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 100, (300, 2))
    segs = np.hstack([a, a + rng.uniform(-8, 8, (300, 2))])
    n = 5000
    x, y, th = rng.uniform(0, 100, n), rng.uniform(0, 100, n), rng.uniform(-math.pi, math.pi, n)
    monkeypatch.setattr(segment_world, 'CHUNK_PAIRS', 10 ** 12)
    whole = cast(segs, x, y, th, 30.0)
    whole_index = cast_index(segs, x, y, th, 30.0)[1]
    monkeypatch.setattr(segment_world, 'CHUNK_PAIRS', 3000)
    np.testing.assert_array_equal(cast(segs, x, y, th, 30.0), whole)
    np.testing.assert_array_equal(cast_index(segs, x, y, th, 30.0)[1], whole_index)
    # each finite distance is a point on some segment
    hit = np.isfinite(whole)
    assert 0.2 < hit.mean() < 1.0
    px, py = x[hit] + whole[hit] * np.cos(th[hit]), y[hit] + whole[hit] * np.sin(th[hit])
    ex, ey = segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1]
    u = ((px[:, None] - segs[:, 0]) * ex + (py[:, None] - segs[:, 1]) * ey) / (ex * ex + ey * ey)
    u = np.clip(u, 0, 1)
    gap = np.hypot(segs[:, 0] + u * ex - px[:, None], segs[:, 1] + u * ey - py[:, None])
    assert gap.min(axis=1).max() < 1e-9
    assert gap[np.arange(hit.sum()), whole_index[hit]].max() < 1e-9      # on the segment named
    assert (whole_index[~hit] == -1).all()
