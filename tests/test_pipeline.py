"""The whole offline pipeline on the lab world: simulate 4500 points, fuse with every rule, score.

Floor: every rule must beat the map it starts from (no evidence at all) on the paper's fitness
(eq. 19) and on the balanced score (f_B + f_P)/2, by a clear margin. The start maps are the
honest baseline: Bayes and Dempster-Shafer start at 0.5 everywhere (f = 1 - 0.25 = 0.75, balanced
0.75); a fuzzy map starts at 1 everywhere (eq. 7 of an unseen cell), f = |P|/|B u P|.
"""
from __future__ import annotations

import numpy as np
import pytest

from fusion_mapper.rules import RULES
from sonar_fusion_common.fitness import fitness
from sonar_fusion_common.world import load_world
from sonar_fusion_experiments.pipeline import simulate_and_fuse


@pytest.fixture(scope='module')
def lab_results():
    world = load_world('lab')
    return world, simulate_and_fuse(world, num_points=4500, seed=1)[1]


def test_fitness_of_true_map_and_its_complement():
    world = load_world('lab')
    assert fitness(world.true_map(), world).total == 1.0
    assert fitness(1.0 - world.true_map(), world).total == 0.0


@pytest.mark.parametrize('rule', RULES)
def test_every_rule_beats_its_empty_start(rule, lab_results):
    world, results = lab_results
    start = np.ones(world.geometry.shape) if rule.startswith('fuzzy') else np.full(world.geometry.shape, 0.5)
    f0 = fitness(start, world)
    f = results[rule].fitness
    assert f.total > f0.total + 0.05, (rule, f, f0)
    assert (f.free + f.perimeter) / 2 > (f0.free + f0.perimeter) / 2 + 0.02, (rule, f, f0)
