"""Footprint clearing: the capsules a pose stream sweeps, and the visits folded into each rule's map
exactly as that many readings of m_O = 0, m_E = FOOTPRINT_M_E combined by the paper's equations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper import rules
from fusion_mapper.footprint import FOOTPRINT_M_E, MAX_STEP, FootprintTrail, capsule_cells
from fusion_mapper.grids import make_grid
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings

G = GridGeometry(width=60, height=40, resolution=0.1, origin_x=-1.0, origin_y=-2.0)


def brute_capsule(g: GridGeometry, seg, radius: float) -> set[int]:
    """Every cell whose centre lies within radius of the segment, one cell at a time."""
    x0, y0, x1, y1 = seg
    out = set()
    for r in range(g.height):
        for c in range(g.width):
            px, py = g.origin_x + (c + 0.5) * g.resolution, g.origin_y + (r + 0.5) * g.resolution
            dx, dy = x1 - x0, y1 - y0
            t = 0.0 if dx == dy == 0 else min(1.0, max(0.0, ((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy)))
            if math.hypot(px - x0 - t * dx, py - y0 - t * dy) <= radius:
                out.add(r * g.width + c)
    return out


@pytest.mark.parametrize('seg', [(0.0, 0.0, 0.0, 0.0), (0.03, -0.41, 0.77, 0.12), (4.9, 1.9, 4.2, 1.9),
                                 (-1.2, -2.1, -0.9, -1.9)])       # a disc, a diagonal, off the edge
def test_capsule_cells_are_the_cells_within_the_radius_of_the_segment(seg):
    got = capsule_cells(G, np.array([seg]), 0.26).tolist()
    assert len(got) == len(set(got)) and set(got) == brute_capsule(G, seg, 0.26)


def test_the_trail_sweeps_from_the_last_pose_used():
    trail = FootprintTrail(0.25, min_step=0.05)
    segs = trail.segments(np.array([0.0, 0.01, 0.1, 0.1 + MAX_STEP + 0.5]), np.zeros(4))
    # the first pose a disc; 1 cm is too little; 10 cm sweeps from 0; a jump beyond MAX_STEP: a disc
    assert segs.tolist() == [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0], [1.6, 0.0, 1.6, 0.0]]
    assert trail.segments(np.array([1.61]), np.array([0.0])).shape == (0, 4)
    trail.reset()
    assert trail.segments(np.array([1.61]), np.array([0.0])).tolist() == [[1.61, 0.0, 1.61, 0.0]]
    with pytest.raises(ValueError):
        FootprintTrail(math.nan, 0.05)


def one_reading_grid(rule: str):
    """A grid that fused one echo across cell (20, 30), so that visits meet earlier evidence."""
    grid = make_grid(rule, G)
    grid.fuse(Readings.build([1.0], [0.05], [0.0], [1.05], math.radians(30), 0.15, 5.0))
    return grid


@pytest.mark.parametrize('rule', rules.RULES)
@pytest.mark.parametrize('n', [1, 3])
def test_visits_fold_in_as_readings_combined_by_the_rule(rule, n):
    grid = one_reading_grid(rule)
    free, occupied = (20, 21), (20, 31)         # a cell the echo cleared, one it marked
    before = {cell: _measures(grid, rule, cell) for cell in (free, occupied, (5, 5))}
    for cell in before:
        grid.visit(np.array([cell[0] * G.width + cell[1]] * n))
    for cell, (m_o, m_e, p) in before.items():
        for _ in range(n):                     # the paper's pairwise equations, visit by visit
            if rule == 'fuzzy_max':
                m_e = rules.union_max(m_e, FOOTPRINT_M_E)
            elif rule == 'fuzzy_dombi':
                m_e = rules.union_dombi(m_e, FOOTPRINT_M_E, 4.0)
            elif rule == 'bayes':
                p = rules.bayes_update(p, rules.bayes_prior(0.0, FOOTPRINT_M_E))
            else:
                m_o, m_e = rules.ds_combine(m_o, m_e, 0.0, FOOTPRINT_M_E)
        want = {'fuzzy_max': rules.fuzzy_map(m_o, m_e), 'fuzzy_dombi': rules.fuzzy_map(m_o, m_e), 'bayes': p,
                'dempster_shafer': rules.ds_map(m_o, m_e)}[rule]
        assert grid.map()[cell] == pytest.approx(float(want), rel=1e-12, abs=1e-15)
        assert grid.seen()[cell]


def _measures(grid, rule: str, cell) -> tuple[float, float, float]:
    """(m_O, m_E, P) of a cell before the visits, from the grid's own state."""
    if rule.startswith('fuzzy'):
        return float(grid.mu_o[cell]), float(grid.mu_e[cell]), math.nan
    if rule == 'bayes':
        return math.nan, math.nan, float(grid.map()[cell])
    m_o, m_e, _ = grid.masses()
    return float(m_o[cell]), float(m_e[cell]), math.nan
