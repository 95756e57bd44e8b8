"""The offline reference for readings that crossed the wire (a DDS topic or a bag)."""
from __future__ import annotations

import numpy as np

from fusion_mapper.footprint import FootprintTrail, capsule_cells
from fusion_mapper.grids import FusionGrid, make_grid
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.geometry import quaternion_to_yaw, yaw_to_quaternion
from sonar_fusion_common.mapio import probability_to_occupancy
from sonar_fusion_common.readings import Readings, Scans
from sonar_fusion_common.world import World


def wire_occupancy(world: World, scans: Scans, rule: str, model: SonarModel, footprint: bool = True) -> np.ndarray:
    """The core's OccupancyGrid values for scans as messages carry them, with the mapper's default
    footprint clearing (the ring's robot_radius, every pose in order) unless ``footprint`` is False.

    Range messages carry float32 (range, fov, min/max range) and Odometry a quaternion, so the
    reference applies the same rounding; everything else is the same arithmetic.
    """
    wire = wire_scans(scans)
    grid = make_grid(rule, world.geometry, model)
    fuse_wire(grid, wire, footprint)
    return probability_to_occupancy(grid.map(), ~grid.seen())


def fuse_wire(grid: FusionGrid, wire: Scans, footprint: bool = True) -> None:
    """Fuse scans as messages carried them (:func:`wire_scans`) into ``grid``, with the robot's
    footprint trail along their poses unless ``footprint`` is False."""
    grid.fuse(Readings.from_scans(wire))
    if footprint:
        g, ring = grid.geometry, wire.ring
        trail = FootprintTrail(ring.robot_radius, g.resolution / 2)
        grid.visit(capsule_cells(g, trail.segments(wire.poses[:, 0], wire.poses[:, 1]), ring.robot_radius))


def wire_scans(scans: Scans) -> Scans:
    """Scans with the rounding of their messages: float32 ranges and beams, yaw via a quaternion."""
    poses = scans.poses.copy()
    poses[:, 2] = [quaternion_to_yaw(*yaw_to_quaternion(a)) for a in poses[:, 2]]
    ring = scans.ring

    def f32(a):
        return np.asarray(a, dtype=np.float32).astype(np.float64)

    wire = Scans(poses=poses, ranges=scans.ranges, ring=type(ring)(
        mounts=ring.mounts, fov=f32(ring.fov), min_range=f32(ring.min_range), max_range=f32(ring.max_range),
        frame_ids=ring.frame_ids))
    return wire
