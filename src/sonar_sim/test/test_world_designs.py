"""The bundled worlds (map_server files in sonar_fusion_common) are what sonar_sim's designs draw."""
from __future__ import annotations

import numpy as np

from sonar_fusion_common.world import BUNDLED_WORLDS, load_world
from sonar_sim.world_designs import design


def test_bundled_worlds_equal_their_design():
    for name in BUNDLED_WORLDS:
        assert np.array_equal(load_world(name).occupied, design(name).occupied), name
