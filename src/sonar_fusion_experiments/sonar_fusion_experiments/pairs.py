"""30 difficult start/goal pairs per world, chosen once, deterministically, from the true map.

Both ends are free with three robot radii of clearance (0.75 m, so a fused map that thickens a
wall a little does not swallow an end); a pair is difficult when its shortest safe path on
the true map is long and forced around obstacles or through doors (a detour over the straight
line). ``make_pairs`` writes them next to the world's YAML as ``<world>_pairs.yaml``.
"""
from __future__ import annotations

import argparse
import math

import numpy as np
from scipy import ndimage

from astar_planner.astar import GridPlanner, PlannerConfig
from astar_planner.errors import PlanningError
from sonar_fusion_common.world import BUNDLED_WORLDS, World, load_world, pairs_path, save_pairs

N_PAIRS = 30
SEED = 2024


def difficult_pairs(world: World, n: int = N_PAIRS, *, seed: int = SEED, candidates: int = 4000,
                    min_length: float = 8.0, min_detour: float = 1.05, spacing: float = 1.0,
                  end_clearance: float = 0.75) -> np.ndarray:
    """``n`` pairs (n, 2, 2) in metres: the hardest of ``candidates`` random ones, ends spread apart.

    Hardness = path length x detour (path length / straight distance), on the true map inflated
    by the robot radius; ties broken by the candidate order, so the result only depends on seed.
    """
    g = world.geometry
    planner = GridPlanner(world.true_map(), g.resolution, (g.origin_x, g.origin_y), PlannerConfig())
    clearance = ndimage.distance_transform_edt(~world.occupied) * g.resolution
    free = np.argwhere(~planner.blocked & (clearance >= end_clearance))
    rng = np.random.default_rng(seed)
    scored = []
    for _ in range(candidates):
        a, b = free[rng.integers(0, len(free), 2)]
        try:
            plan = planner.plan_cells((int(a[0]), int(a[1])), (int(b[0]), int(b[1])))
        except PlanningError:
            continue
        straight = math.hypot(*(plan.points[-1] - plan.points[0]))
        if plan.length_m < min_length or straight == 0:
            continue
        detour = plan.length_m / straight
        if detour >= min_detour:
            scored.append((plan.length_m * detour, plan.points[0], plan.points[-1]))
    scored.sort(key=lambda s: -s[0])
    chosen: list[tuple[np.ndarray, np.ndarray]] = []
    for _, s, e in scored:
        ends = [p for pair in chosen for p in pair]
        if all(min(np.hypot(*(s - p)), np.hypot(*(e - p))) >= spacing for p in ends):
            chosen.append((s, e))
        if len(chosen) == n:
            break
    if len(chosen) < n:
        raise RuntimeError(f'{world.name}: only {len(chosen)} difficult pairs found, wanted {n}')
    return np.array([[s, e] for s, e in chosen])


def main(argv: list[str] | None = None) -> int:
    """Write ``<world>_pairs.yaml`` for the bundled worlds."""
    parser = argparse.ArgumentParser(description='Generate the 30 difficult start/goal pairs of each world')
    parser.add_argument('--world', action='append', help='world (default: every bundled world)')
    args = parser.parse_args(argv)
    for name in args.world or BUNDLED_WORLDS:
        world = load_world(name)
        pairs = difficult_pairs(world)
        assert world.source is not None  # load_world keeps the YAML it read
        path = pairs_path(world.source)
        save_pairs(path, pairs, f'{len(pairs)} difficult start/goal pairs (m) of {world.name}: '
                                f'sonar_fusion_experiments.pairs seed {SEED}; regenerate with make_pairs')
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
