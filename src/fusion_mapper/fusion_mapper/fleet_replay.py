"""Several robots' bags into one map, offline: each bag is replayed by a mapper of its own (its
pose buffer, footprint trail and grid), all starting from one grid on one lattice, and the
grids are merged exactly (:mod:`.merge`). The map equals, to rounding, one mapper's map of every
reading in the map frame, each robot's footprint swept along its own path.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sonar_fusion_common.geometry import GridGeometry

from .bag_to_map import Robot, replay, start_geometry_of
from .grids import FusionGrid
from .live import LiveMapper
from .merge import merge_grids


def replay_fleet(bags: Sequence[str | Path], robots: Sequence[Robot] | None = None, *,
                 geometry: GridGeometry | None = None, **options: Any) -> tuple[list[LiveMapper], FusionGrid]:
    """Fuse each bag (with its robot's namespace and odom -> map transform) and merge them: (each
    bag's mapper, the merged grid). The grid starts as :func:`.bag_to_map.replay` would start it
    for the first bag; ``options`` are replay's, the same for every bag. BagError names a bag
    that cannot be mapped."""
    if not bags:
        raise ValueError('no bags to map')
    robots = list(robots) if robots is not None else [Robot()] * len(bags)
    if len(robots) != len(bags):
        raise ValueError(f'{len(bags)} bags and {len(robots)} robots: give one robot per bag')
    passed = {k: v for k, v in options.items() if k != 'progress'}
    start = start_geometry_of(bags[0], geometry, **passed)
    lives = [replay(bag, geometry=start, namespace=robot.namespace, map_from_odom=robot.map_from_odom, **options)
             for bag, robot in zip(bags, robots, strict=True)]
    return lives, merge_grids([live.grid for live in lives])
