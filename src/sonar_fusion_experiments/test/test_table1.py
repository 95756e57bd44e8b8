"""The paper's harness end to end: Table 1 from simulated readings (safe paths, figures, sensor
sets), planned with the planner and scored with its metrics."""
from __future__ import annotations

import json
import math

import pytest

from astar_planner.astar import PlannerConfig
from sonar_fusion_common.world import load_world
from sonar_fusion_experiments.table1 import main as table1_main


@pytest.mark.parametrize('world_name', ['lab', 'hospital'])
def test_bayes_and_dempster_shafer_plan_no_path_through_an_obstacle(world_name):
    """The default settings (axis echoes, 4500 points), seed 1: all 30 paths, none touches a true
    obstacle or passes closer to one than the robot's radius (README, "Safe paths"). With the
    full 30 degree model cone of before, Bayes crossed true obstacles on the lab."""
    from sonar_fusion_experiments.table1 import run
    from sonar_sim.simulate import Noise
    world = load_world(world_name)
    rules = ('bayes', 'dempster_shafer')
    out = run([world], rules, [1], points=4500, noise=Noise(), echo_model='axis', model=None, dombi_lambda=4.0,
              config=PlannerConfig(), progress=False)
    for rule in rules:
        ev = out[world_name][rule][0].evaluation
        assert (ev.found, ev.collisions, ev.unsafe_paths) == (30, 0, 0), (rule, ev.as_dict())

def test_table1_command_end_to_end(tmp_path, capsys):
    out = tmp_path / 'table'
    assert table1_main(['--out', str(out), '--points', '400', '--seeds', '2', '--no-figures']) == 0
    doc = json.loads((out / 'table1.json').read_text())
    assert set(doc['worlds']) == {'lab', 'hospital'}
    for world in doc['worlds'].values():
        assert set(world) == {'fuzzy_max', 'fuzzy_dombi', 'bayes', 'dempster_shafer'}
        for cell in world.values():
            for field in ('fitness', 'sum_length_m', 'sum_alpha', 'found', 'collisions', 'unsafe_paths'):
                assert isinstance(cell[field], float | int) and math.isfinite(cell[field])
                lo, hi = cell[field + '_ci95']
                assert lo <= cell[field] <= hi
            assert len(cell['per_seed']['fitness']) == 2
            assert cell['min_clearance_m'] is None or cell['min_clearance_m'] >= 0.0
    assert doc['seeds'] == [1, 2]
    md = (out / 'table1.md').read_text()
    assert md.count('\n| lab |') == 4 and md.count('\n| hospital |') == 4
    assert '0.8753' in md                             # the paper's numbers stand beside ours
    assert '| unsafe paths | min clearance m |' in md
    assert 'table1.md' in capsys.readouterr().out

def test_table1_writes_figures(tmp_path):
    out = tmp_path / 'fig'
    assert table1_main(['--out', str(out), '--points', '200', '--world', 'lab', '--rules', 'bayes']) == 0
    assert (out / 'fig_lab.png').stat().st_size > 10_000
    assert (out / 'lab_true.png').exists() and (out / 'lab_bayes.png').stat().st_size > 5_000
    with pytest.raises(SystemExit):
        table1_main(['--out', str(out), '--rules', 'fuzzy_min'])

def test_table1_per_sensor_set(tmp_path):
    """--sensors laser and both: the same pairs and metrics; the sonar readings of a seed are the
    same whatever the sensor set, so sonar-only rows equal the default run's."""
    docs = {}
    for sensors in ('sonar', 'laser', 'both'):
        out = tmp_path / sensors
        assert table1_main(['--out', str(out), '--points', '150', '--world', 'lab', '--rules', 'bayes',
                            '--sensors', sensors, '--no-figures']) == 0
        docs[sensors] = json.loads((out / 'table1.json').read_text())
        assert docs[sensors]['settings']['sensors'] == sensors
    fit = {k: d['worlds']['lab']['bayes']['fitness'] for k, d in docs.items()}
    assert fit['laser'] > fit['sonar'] and fit['both'] > fit['sonar']   # narrow, precise beams map more
    default = tmp_path / 'default'
    table1_main(['--out', str(default), '--points', '150', '--world', 'lab', '--rules', 'bayes', '--no-figures'])
    assert json.loads((default / 'table1.json').read_text())['worlds'] == docs['sonar']['worlds']
    with pytest.raises(SystemExit):
        table1_main(['--out', str(tmp_path / 'x'), '--sensors', 'radar'])


def test_the_echo_models_defaults():
    """Axis echoes: the model's cone cut to 0.3, no clearing on silence; cone echoes keep both."""
    from sonar_fusion_experiments.echo_models import model_for_echo
    axis, cone = model_for_echo('axis'), model_for_echo('cone')
    assert (axis.fov_scale, axis.clear_on_max_reading) == (0.3, False)
    assert (cone.fov_scale, cone.clear_on_max_reading) == (1.0, True)
    with pytest.raises(ValueError, match='echo_model'):
        model_for_echo('beam')
