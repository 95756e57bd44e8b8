"""How close a map is to the true map: the paper's fitness (eq. 19) and its two parts."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sonar_fusion_common.world import World


def perimeter_cells(occupied: np.ndarray, free: np.ndarray) -> np.ndarray:
    """P: obstacle cells that touch a free cell (8-neighbourhood: by an edge or a corner)."""
    near_free = ndimage.binary_dilation(free, structure=np.ones((3, 3), dtype=bool))
    return occupied & near_free


@dataclass(frozen=True)
class Fitness:
    """Eq. 19 over B u P (``total``), and the same over B alone and over P alone."""

    total: float
    free: float
    perimeter: float
    n_free: int
    n_perimeter: int


def fitness(prob_map: np.ndarray, world: World) -> Fitness:
    """f(M, M_I) = 1 - sum_{c in B u P} |M(c) - M_I(c)|^2 / |B u P| (eq. 19).

    B = free cells of the true map, P = its obstacle cells touching a free cell; cells inside
    obstacles are not counted. ``prob_map`` holds M in [0, 1] (unseen cells at the rule's value).
    """
    prob_map = np.asarray(prob_map, dtype=np.float64)
    if prob_map.shape != world.geometry.shape:
        raise ValueError(f'map shape {prob_map.shape} does not match the world {world.geometry.shape}')
    free = world.free
    perim = perimeter_cells(world.occupied & world.known, free)
    err = (prob_map - world.true_map()) ** 2
    e_free = float(err[free].sum())
    e_perim = float(err[perim].sum())
    n_free = int(free.sum())
    n_perim = int(perim.sum())
    return Fitness(total=1.0 - (e_free + e_perim) / max(n_free + n_perim, 1),
                   free=1.0 - e_free / max(n_free, 1), perimeter=1.0 - e_perim / max(n_perim, 1),
                   n_free=n_free, n_perimeter=n_perim)
