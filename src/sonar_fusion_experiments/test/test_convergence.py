"""table1 --convergence: each rule's fitness, pairs found and cells known as the sensing points add up."""
from __future__ import annotations

import json

import pytest

from astar_planner.astar import PlannerConfig
from sonar_fusion_common.world import load_world
from sonar_fusion_experiments.echo_models import model_for_echo
from sonar_fusion_experiments.table1 import main as table1_main


def test_the_convergence_command_writes_curves_with_seed_intervals(tmp_path):
    out = tmp_path / 'conv'
    assert table1_main(['--convergence', '--world', 'lab', '--rules', 'bayes,fuzzy_max', '--points', '120',
                        '--step', '50', '--seeds', '2', '--out', str(out)]) == 0
    doc = json.loads((out / 'convergence.json').read_text())
    lab = doc['worlds']['lab']
    assert lab['points'] == [50, 100, 120] and doc['seeds'] == [1, 2]
    assert set(lab['rules']) == {'bayes', 'fuzzy_max'}
    for values in lab['rules'].values():
        for measure in ('fitness', 'found', 'known'):
            m = values[measure]
            assert len(m['mean']) == 3 and len(m['per_seed']) == 2
            assert all(lo - 1e-12 <= v <= hi + 1e-12 for v, (lo, hi) in zip(m['mean'], m['ci95'], strict=True))
        known = values['known']['mean']
        assert 0 < known[0] <= known[1] <= known[2] <= 1          # every reading adds cells, never removes
        assert all(0 <= f <= 30 for f in values['found']['mean'])
    assert (out / 'convergence_lab.png').stat().st_size > 10_000
    from sonar_fusion_experiments.convergence import main as figure_main  # rows of several runs, one figure
    both = out / 'rows.png'
    assert figure_main([str(both), 'lab', f'a={out / "convergence.json"}', f'b={out / "convergence.json"}']) == 0
    assert both.stat().st_size > (out / 'convergence_lab.png').stat().st_size


@pytest.mark.parametrize('sensors', ['sonar', 'both'])
def test_the_last_step_is_the_map_table1_makes(sensors):
    """Fused a step at a time, the map at the end is Table 1's, fused at once: the same fitness and pairs."""
    from sonar_fusion_experiments.convergence import curves
    from sonar_fusion_experiments.experiment import run
    from sonar_sim.simulate import Noise
    world = load_world('lab')
    rules = ('bayes', 'dempster_shafer')
    model = model_for_echo('axis')
    got = curves(world, rules, 3, points=300, step=100, noise=Noise(), echo_model='axis', model=model,
                 dombi_lambda=4.0, config=PlannerConfig(), sensors=sensors)
    table = run([world], rules, [3], points=300, noise=Noise(), echo_model='axis', model=model, dombi_lambda=4.0,
                config=PlannerConfig(), progress=False, sensors=sensors)
    for rule in rules:
        ev = table['lab'][rule][0].evaluation
        assert got[rule]['fitness'][-1] == pytest.approx(ev.fitness.total, abs=1e-12)
        assert got[rule]['found'][-1] == ev.found
