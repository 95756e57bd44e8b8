"""A fleet, one map, offline: merge_evidence of separate bag_to_map runs, and bag_to_map with
several bags, equal the one-bag map of every reading (issue "A fleet, one map")."""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from fleet_bags import split_bag
from ros_harness import executable

from fusion_mapper.bag_to_map import replay, write_outputs
from fusion_mapper.rules import RULES
from sonar_fusion_common.mapio import load_map
from sonar_fusion_common.world import load_world
from sonar_sim.bag_record import write_bag
from sonar_sim.simulate import simulate

pytestmark = pytest.mark.nodes          # starts the installed executables
POINTS, SEED = 300, 4
TOLERANCE = 1e-12                       # in P; counts, visits, geometry bitwise
# footprint clearing sweeps from each pose to its robot's next: a bag shared out between robots
# sweeps other segments than the one bag, so the one-bag comparisons leave it off
EXACT = {'clear_footprint': False}


@pytest.fixture(scope='module')
def recorded(tmp_path_factory) -> Path:
    world = load_world('lab')
    return write_bag(tmp_path_factory.mktemp('bags') / 'lab', world, simulate(world, num_points=POINTS, seed=SEED),
                     rate=50.0)


def run(name: str, *args: str | Path) -> subprocess.CompletedProcess:
    """An installed executable of fusion_mapper, started as a user starts it."""
    return subprocess.run([str(executable('fusion_mapper', name)), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def evidence(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def assert_same_evidence(got: dict[str, np.ndarray], want: dict[str, np.ndarray], tolerance: float = TOLERANCE):
    assert str(got['rule']) == str(want['rule'])
    assert np.array_equal(got['geometry'], want['geometry'])
    assert np.array_equal(got['count'], want['count']) and np.array_equal(got['visits'], want['visits'])
    diff = np.abs(got['map'] - want['map'])
    assert diff.max() <= tolerance, diff.max()
    assert np.array_equal(got['occupancy'], want['occupancy'])


def one_run(bag: Path, out: Path, rule: str, **options) -> Path:
    return write_outputs(replay(bag, rule=rule, **options), out)[1]


@pytest.mark.parametrize('rule', RULES)
def test_merge_evidence_of_robots_equals_the_one_bag_map(recorded, tmp_path, rule):
    whole = evidence(one_run(recorded, tmp_path / 'whole', rule, **EXACT))
    parts = split_bag(recorded, tmp_path / 'fleet', 3, interleaved=rule in ('bayes', 'fuzzy_max'))
    files = [one_run(p, tmp_path / p.name, rule, **EXACT) for p in parts]
    shares = [int(evidence(f)['count'].sum()) for f in files]
    assert all(0 < s < whole['count'].sum() for s in shares) and sum(shares) == whole['count'].sum()
    res = run('merge_evidence', *files, '--out', tmp_path / 'out' / 'merged')
    assert res.returncode == 0, res.stderr
    assert f'merged 3 evidence files of {rule}' in res.stdout and 'wrote ' in res.stdout
    merged = evidence(tmp_path / 'out' / 'merged.npz')
    assert_same_evidence(merged, whole)
    if rule == 'fuzzy_max':
        assert np.array_equal(merged['map'], whole['map'])
    # the map_server files: the same map
    got, want = load_map(tmp_path / 'out' / 'merged.yaml'), load_map(tmp_path / 'whole.yaml')
    assert got.geometry == want.geometry
    assert (tmp_path / 'out' / 'merged.pgm').read_bytes() == (tmp_path / 'whole.pgm').read_bytes()
    # a merged file merges again, and a robot's evidence merged with nothing is its own
    again = run('merge_evidence', tmp_path / 'out' / 'merged.npz', '--out', tmp_path / 'again')
    assert again.returncode == 0, again.stderr
    assert_same_evidence(evidence(tmp_path / 'again.npz'), whole)


def test_bag_to_map_then_merge_evidence_as_a_user_runs_them(recorded, tmp_path):
    """Both installed commands, footprint clearing on (each robot's own): the merge equals the
    robots' maps merged in memory, and covers the one-bag map's cells."""
    parts = split_bag(recorded, tmp_path / 'fleet', 2)
    for p in parts:
        res = run('bag_to_map', '--bag', p, '--rule', 'dempster_shafer', '--out', tmp_path / p.name)
        assert res.returncode == 0, res.stderr
    res = run('merge_evidence', tmp_path / 'robot0.npz', tmp_path / 'robot1.npz', '--out', tmp_path / 'm')
    assert res.returncode == 0, res.stderr
    merged = evidence(tmp_path / 'm.npz')
    robots = [evidence(tmp_path / f'robot{i}.npz') for i in range(2)]
    assert np.array_equal(merged['count'], robots[0]['count'] + robots[1]['count'])
    assert np.array_equal(merged['visits'], robots[0]['visits'] + robots[1]['visits'])
    assert merged['visits'].sum() > 0
    whole = evidence(one_run(recorded, tmp_path / 'whole', 'dempster_shafer'))
    assert np.array_equal(merged['count'], whole['count'])
    assert ((merged['occupancy'] >= 0) == (whole['occupancy'] >= 0)).mean() > 0.999


def test_what_does_not_merge_is_refused_in_one_line(recorded, tmp_path):
    bayes = one_run(recorded, tmp_path / 'bayes', 'bayes')
    ds = one_run(recorded, tmp_path / 'ds', 'dempster_shafer')
    fine = one_run(recorded, tmp_path / 'fine', 'bayes', resolution=0.05)
    old = tmp_path / 'old.npz'
    np.savez(old, **{k: v for k, v in evidence(bayes).items() if k not in ('geometry', 'dombi_lambda')})
    cases = [((bayes, ds), ('ds.npz', 'rule dempster_shafer', 'bayes.npz is bayes')),
             ((bayes, fine), ('fine.npz', 'resolution 0.05')),
             ((bayes, old), ('old.npz', 'no geometry', 'run bag_to_map again')),
             ((bayes, tmp_path / 'missing.npz'), ('missing.npz', 'no such file'))]
    for files, words in cases:
        res = run('merge_evidence', *files, '--out', tmp_path / 'never')
        line = res.stderr.strip()
        assert res.returncode == 2 and '\n' not in line and line.startswith('merge_evidence: '), res.stderr
        assert all(w in line for w in words), (words, line)
        assert not (tmp_path / 'never.npz').exists()


ROBOTS = ('--namespace', '/robot1', '--namespace', '/robot2')
MOVED = (3.0, -2.0, 0.7)           # robot 2's odom frame in the map


@pytest.mark.parametrize('rule', RULES)
def test_bag_to_map_with_a_bag_per_robot_equals_the_one_bag_map(recorded, tmp_path, rule):
    """Two namespaced bags made from one (whole scans each), the second with its odometry in an
    odom frame of its own: one bag_to_map run fuses them into the one bag's map."""
    whole = evidence(one_run(recorded, tmp_path / 'whole', rule, **EXACT))
    plain = split_bag(recorded, tmp_path / 'plain', 2, namespaces=['/robot1', '/robot2'])
    res = run('bag_to_map', '--bag', plain[0], '--bag', plain[1], *ROBOTS, '--rule', rule, '--clear-footprint', 'off',
              '--out', tmp_path / 'plain')
    assert res.returncode == 0, res.stderr
    assert 'merged from 2 bags' in res.stdout and res.stdout.count('readings fused of 1200 (') == 2
    assert_same_evidence(evidence(tmp_path / 'plain.npz'), whole)
    moved = split_bag(recorded, tmp_path / 'moved', 2, namespaces=['/robot1', '/robot2'], transforms=[None, MOVED])
    res = run('bag_to_map', '--bag', moved[0], '--bag', moved[1], *ROBOTS, '--map-from-odom', '0,0,0',
              '--map-from-odom', ','.join(map(str, MOVED)), '--rule', rule, '--clear-footprint', 'off',
              '--out', tmp_path / 'moved')
    assert res.returncode == 0, res.stderr
    # the poses come back to the map through the transform and its inverse: rounding of the poses,
    # about 1e-16 m, moves P by up to 6e-14 (measured); the same cells, counted the same
    assert_same_evidence(evidence(tmp_path / 'moved.npz'), whole, tolerance=1e-12)
    # without the transform the second robot's readings land elsewhere
    res = run('bag_to_map', '--bag', moved[0], '--bag', moved[1], *ROBOTS, '--rule', rule, '--clear-footprint', 'off',
              '--out', tmp_path / 'lost')
    assert res.returncode == 0, res.stderr
    assert not np.array_equal(evidence(tmp_path / 'lost.npz')['count'], whole['count'])


def test_several_bags_with_footprints_equal_merge_evidence_of_each(recorded, tmp_path):
    """Footprint clearing on: each robot sweeps its own path, in one run as in separate runs."""
    bags = split_bag(recorded, tmp_path / 'fleet', 2, interleaved=True, namespaces=['/robot1', '/robot2'])
    res = run('bag_to_map', '--bag', bags[0], '--bag', bags[1], *ROBOTS, '--rule', 'fuzzy_dombi', '--out',
              tmp_path / 'one')
    assert res.returncode == 0, res.stderr
    for bag, space in zip(bags, ('/robot1', '/robot2'), strict=True):
        res = run('bag_to_map', '--bag', bag, '--odom-topic', f'{space}/odom', '--rule', 'fuzzy_dombi', '--out',
                  tmp_path / bag.name)
        assert res.returncode == 0, res.stderr
    res = run('merge_evidence', tmp_path / 'robot0.npz', tmp_path / 'robot1.npz', '--out', tmp_path / 'merged')
    assert res.returncode == 0, res.stderr
    one, merged = evidence(tmp_path / 'one.npz'), evidence(tmp_path / 'merged.npz')
    assert merged['visits'].sum() > 0
    assert_same_evidence(one, merged)


def test_robot_options_must_come_one_per_bag(recorded, tmp_path):
    for extra in (('--namespace', '/robot1'), ('--map-from-odom', '1,2,3')):
        res = run('bag_to_map', '--bag', recorded, '--bag', recorded, *extra, '--out', tmp_path / 'x')
        assert res.returncode == 2 and 'give one per --bag (2 bags, 1 given)' in res.stderr, res.stderr
    res = run('bag_to_map', '--bag', recorded, '--bag', recorded, '--namespace', '/robot1', '--namespace', '/robot2',
              '--out', tmp_path / 'x')
    assert res.returncode == 2 and 'no sensor_msgs/msg/Range topics' in res.stderr, res.stderr
