"""bag_convergence: on a bag without a true map (a Pioneer's RosAria log), each rule's fraction of
cells known (and decided) after every N readings, ending at the map bag_to_map writes."""
from __future__ import annotations

import json

import numpy as np
import pytest
from robot_logs import write_pioneer_bag

from fusion_mapper.bag_to_map import replay, true_map
from sonar_fusion_experiments.bag_convergence import main

PIONEER = {'sensor_ring': 'pioneer_p3dx', 'odom_topic': '/RosAria/pose', 'pointcloud_topics': ['/RosAria/sonar'],
           'range_topics': ['']}
FLAGS = ['--sensor-ring', 'pioneer_p3dx', '--odom-topic', '/RosAria/pose', '--pointcloud-topics', '/RosAria/sonar',
         '--range-topics', '']


@pytest.fixture(scope='module')
def pioneer(tmp_path_factory):
    return write_pioneer_bag(tmp_path_factory.mktemp('pioneer') / 'pioneer')


def test_known_fraction_per_rule_every_n_readings_on_a_bag_without_a_true_map(pioneer, tmp_path):
    bag = str(pioneer.path)
    assert true_map(bag) is None                                 # nothing to compute a fitness against
    out = tmp_path / 'conv'
    assert main(['--bag', bag, '--rules', 'bayes,fuzzy_max', '--every', '1000', '--out', str(out), *FLAGS]) == 0
    doc = json.loads((out / 'bag_convergence.json').read_text())
    assert doc['every'] == 1000 and set(doc['rules']) == {'bayes', 'fuzzy_max'}
    for rule, v in doc['rules'].items():
        plain = replay(bag, fusion_rule=rule, **PIONEER)          # the map bag_to_map writes
        readings = np.array(v['readings'])
        assert len(readings) >= 4 and readings[-1] == plain.counters.summary()['received']
        assert (np.diff(readings)[:-1] >= 1000).all() and (np.diff(readings) > 0).all()   # a step of N readings
        seen = plain.grid.seen()
        assert v['known'][-1] == pytest.approx(seen.mean(), abs=1e-12) and v['cells'][-1] == seen.size
        assert v['known_m2'] == sorted(v['known_m2']) and v['known_m2'][0] < v['known_m2'][-1]
        assert v['cells'][0] < v['cells'][-1]                    # the map grew along the corridor
        assert all(0 < k <= 1 for k in v['known']) and all(0 <= d <= 1 for d in v['decided'])
        prob = plain.grid.map()[seen]
        assert v['decided'][-1] == pytest.approx(((prob < 0.25) | (prob > 0.65)).mean(), abs=1e-12)
    # the rules differ in what they decide, not in what they touch
    assert doc['rules']['bayes']['known'] == doc['rules']['fuzzy_max']['known']
    assert doc['rules']['bayes']['decided'] != doc['rules']['fuzzy_max']['decided']
    assert (out / 'bag_convergence.png').stat().st_size > 10_000


def test_one_rule_flag_is_refused_for_rules(pioneer, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(['--bag', str(pioneer.path), '--out', str(tmp_path), '--fusion-rule', 'bayes', *FLAGS])
    assert exc.value.code == 2 and 'give --rules' in capsys.readouterr().err
