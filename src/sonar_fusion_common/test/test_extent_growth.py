"""Growth checks answer alike one box at a time and many at once, whatever the box."""
from __future__ import annotations

import numpy as np

from sonar_fusion_common.extent import can_grow, can_grow_each
from sonar_fusion_common.geometry import GridGeometry


def test_can_grow_each_equals_can_grow_box_by_box():
    rng = np.random.default_rng(3)
    g = GridGeometry(width=128, height=192, resolution=0.1, origin_x=-6.4, origin_y=12.8)
    lo = rng.uniform(-500, 500, (4, 3000))
    span = rng.choice([0.5, 5.0, 50.0, 400.0], (4, 3000))
    xmin, ymin = lo[0], lo[1]
    xmax, ymax = xmin + span[2], ymin + span[3]
    xmin[:5] = [np.nan, np.inf, -1.7e308, 1e300, -6.4]
    xmax[:5] = [0.0, np.inf, 1.7e308, 1e301, 6.0]
    for most in (10**5, 10**6, 16 * 10**6):
        each = can_grow_each(g, xmin, xmax, ymin, ymax, most)
        one = np.array([can_grow(g, *b, most) for b in zip(xmin, xmax, ymin, ymax, strict=True)])
        assert np.array_equal(each, one) and 0 < each.sum() < len(each)
