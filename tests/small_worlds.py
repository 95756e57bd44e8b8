"""A small walled room with two obstacles, for the tests that simulate a few sensing points."""
from __future__ import annotations

import numpy as np

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.world import World


def small_world(origin_x: float = -1.0) -> World:
    """4 x 3 m at 0.1 m, walls two cells thick, a 4 x 4 post and a 2 x 7 bar."""
    g = GridGeometry(width=40, height=30, resolution=0.1, origin_x=origin_x, origin_y=0.5)
    occ = np.zeros(g.shape, dtype=bool)
    occ[:2] = occ[-2:] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[12:16, 18:22] = True
    occ[5:7, 28:35] = True
    return World('small', g, occ, np.ones_like(occ))
