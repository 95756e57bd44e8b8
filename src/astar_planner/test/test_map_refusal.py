"""Maps the planner node refuses on arrival, by kind (the node test sends them over DDS)."""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time

from astar_planner.nodes.planner_node import map_problem
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ros_messages import occupancy_grid
from sonar_fusion_common.world import load_world


def lab_map(resolution: float | None = None, x: float = 0.0, y: float = 0.0, data: int | None = None):
    world = load_world('lab')
    msg = occupancy_grid(world.occupancy_values(), world.geometry, 'odom', Time())
    if resolution is not None:
        msg.info.resolution = resolution
    msg.info.origin.position.x, msg.info.origin.position.y = x, y
    if data is not None:
        msg.data = msg.data[:data]
    return msg


def test_maps_no_grid_can_be_are_refused_by_kind():
    assert map_problem(lab_map()) is None
    assert map_problem(lab_map(x=-5e5, y=5.1e6)) is None                          # UTM-sized coordinates
    big = GridGeometry(width=4000, height=10, resolution=0.1, origin_x=-1e3)
    assert map_problem(occupancy_grid(np.zeros(big.shape, np.int8), big, 'odom', Time())) is None
    for msg, kind in ((lab_map(data=100), 'data'), (lab_map(resolution=0.0), 'resolution'),
                      (lab_map(resolution=1e-30), 'resolution'), (lab_map(resolution=math.nan), 'resolution'),
                      (lab_map(resolution=-0.1), 'resolution'), (lab_map(x=math.nan), 'origin'),
                      (lab_map(y=-math.inf), 'origin'), (lab_map(x=1e308), 'extent'),
                      (lab_map(resolution=0.001, y=1e10), 'extent')):
        problem = map_problem(msg)
        assert problem is not None and problem[0] == kind and '\n' not in problem[1], (kind, problem)
