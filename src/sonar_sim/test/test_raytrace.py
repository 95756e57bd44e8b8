"""Ray tracing against hand-placed walls."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sonar_fusion_common.geometry import GridGeometry
from sonar_sim.raytrace import trace

G = GridGeometry(width=60, height=40, resolution=0.1)


def room() -> np.ndarray:
    occ = np.zeros(G.shape, dtype=bool)
    occ[:, 50] = True            # a wall: cells with x in [5.0, 5.1)
    return occ


def test_axis_hits_wall_at_its_near_face():
    occ = room()
    # from x = 1.05 facing +x the ray enters the wall cell at x = 5.0: 3.95 m
    d = trace(occ, G, np.array([1.05]), np.array([2.03]), np.array([0.0]), 10.0)
    assert d[0] == pytest.approx(3.95, abs=1e-12)
    # at 60 degrees the path to x = 5.0 is (5.0 - 1.05) / cos(60) = 7.9 m
    d = trace(occ, G, np.array([1.05]), np.array([0.03]), np.array([math.radians(60)]), 10.0)
    assert np.isinf(d[0])   # leaves the 4 m tall grid at y = 4.0 first (after 4.585 m): no echo
    d = trace(occ, G, np.array([1.05]), np.array([0.03]), np.array([math.radians(30)]), 10.0)
    assert d[0] == pytest.approx(3.95 / math.cos(math.radians(30)), abs=1e-9)


def test_axis_max_range_and_inside_obstacle():
    occ = room()
    d = trace(occ, G, np.array([1.05, 1.05, 5.05]), np.array([2.0, 2.0, 2.0]), np.array([0.0, math.pi, 0.0]),
              np.array([3.0, 10.0, 10.0]))
    assert np.isinf(d[0])          # wall at 3.95 m is beyond a 3 m max range
    assert np.isinf(d[1])          # facing -x: nothing there
    assert d[2] == 0.0             # starting inside an obstacle cell


def test_exact_traversal_does_not_skip_a_corner_cell():
    occ = np.zeros(G.shape, dtype=bool)
    occ[10, 10] = True             # cell [1.0, 1.1) x [1.0, 1.1)
    # a diagonal ray from (0.55, 0.56) at 45 deg crosses x = 1.0 at y = 1.01 (inside the cell)
    d = trace(occ, G, np.array([0.55]), np.array([0.56]), np.array([math.pi / 4]), 10.0)
    assert d[0] == pytest.approx((1.0 - 0.55) * math.sqrt(2), abs=1e-9)
    # a fixed 0.1 m step sampler would test points 0.55+0.0707k and may jump over a corner; the
    # traversal enters every cell it crosses: shift so the ray only clips the cell's corner
    d = trace(occ, G, np.array([0.55]), np.array([0.64]), np.array([math.pi / 4]), 10.0)
    # enters through the bottom face y = 1.0 at x = 0.91? no: crosses x = 1.0 at y = 1.09 -> hit
    assert d[0] == pytest.approx((1.0 - 0.55) * math.sqrt(2), abs=1e-9)


def test_cone_sees_off_axis_obstacle_axis_does_not():
    occ = room()
    occ[25, 30] = True             # a post at x [3.0, 3.1), y [2.5, 2.6)
    x, y, yaw = np.array([1.0]), np.array([2.05]), np.array([0.0])
    # bearing of the post's centre: atan2(0.5, 2.05) = 13.7 deg: inside a 30 deg cone (15 deg half)
    axis = trace(occ, G, x, y, yaw, 10.0, math.radians(30), 'axis')
    cone = trace(occ, G, x, y, yaw, 10.0, math.radians(30), 'cone')
    assert axis[0] == pytest.approx(4.0)
    # nearest point of the post: (3.0, 2.5): hypot(2.0, 0.45) = 2.05
    assert cone[0] == pytest.approx(math.hypot(2.0, 0.45), abs=1e-9)
    narrow = trace(occ, G, x, y, yaw, 10.0, math.radians(20), 'cone')   # 10 deg half: post outside
    assert narrow[0] == pytest.approx(4.0)


def test_cone_no_echo_is_inf_and_model_is_checked():
    occ = np.zeros(G.shape, dtype=bool)
    assert np.isinf(trace(occ, G, np.array([1.0]), np.array([1.0]), np.array([0.3]), 10.0,
                          echo_model='cone')[0])
    with pytest.raises(ValueError, match='echo_model'):
        trace(occ, G, np.array([1.0]), np.array([1.0]), np.array([0.3]), 10.0, echo_model='beam')
