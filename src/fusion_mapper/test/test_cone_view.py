"""The outlines the mapper publishes for viewers: model cones and laser beams."""
from __future__ import annotations

import math

import numpy as np

from fusion_mapper.cone_view import ARC_POINTS, beam_segments, cone_outlines, newest_scan
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.readings import Kind, Readings


def test_cone_outlines_follow_the_model_cone():
    r = Readings.build([1.0, 1.0, 1.0, 1.0], [2.0, 2.0, 2.0, 2.0], [0.0, math.pi / 2, 1.0, 1.0],
                       [3.0, math.inf, math.nan, 0.05], 0.5, 0.15, 5.0, [0, 0, 0, 0])
    outlines, kinds = cone_outlines(r, SonarModel(fov_scale=0.3))
    assert outlines.shape == (4, ARC_POINTS + 2, 2)
    assert kinds.tolist() == [Kind.ECHO, Kind.NO_ECHO, Kind.INVALID, Kind.TOO_CLOSE]
    assert np.allclose(outlines[:, 0], [1.0, 2.0]) and np.allclose(outlines[:, -1], [1.0, 2.0])
    d = np.hypot(*(outlines[:, 1:-1] - [1.0, 2.0]).transpose(2, 0, 1))
    assert np.allclose(d[0], 3.0) and np.allclose(d[1], 5.0) and np.allclose(d[2:], 0.0)
    ends = np.arctan2(outlines[0, [1, -2], 1] - 2.0, outlines[0, [1, -2], 0] - 1.0)
    assert np.allclose(ends, [-0.075, 0.075])            # half of 0.3 x 0.5 rad each side


def test_beams_and_the_newest_scan():
    r = Readings.build([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, math.pi, 0.5], [2.0, math.inf, -math.inf], 0.01,
                       0.1, 4.0, [0, 1, 1])
    assert len(newest_scan(r)) == 2
    seg = beam_segments(r)
    assert seg.shape == (2, 2, 2) and np.allclose(seg[0, 1], [2.0, 0.0]) and np.allclose(seg[1, 1], [-4.0, 0.0])
