"""One mapper configuration: the spec makes fusion_mapper_node's parameters, bag_to_map's flags
and replay()'s options, with the same names, choices and ranges."""
from __future__ import annotations

import argparse

import pytest

from fusion_mapper import config
from fusion_mapper.bag_to_map import ALIASES, build_parser


def test_every_parameter_is_offline_or_the_nodes_alone():
    names = [p.name for p in config.SPEC]
    assert len(names) == len(set(names))
    assert set(config.OFFLINE) | set(config.NODE_ONLY) == set(names)
    assert not set(config.OFFLINE) & set(config.NODE_ONLY)


def test_the_node_declares_the_spec():
    from fusion_mapper.nodes.mapper_node import PARAMETERS
    assert PARAMETERS is config.SPEC


def _actions() -> dict[str, argparse.Action]:
    return {a.dest: a for a in build_parser()._actions}


@pytest.mark.parametrize('name', config.OFFLINE)
def test_each_offline_parameter_is_a_bag_to_map_flag_of_the_same_name_and_choices(name):
    p = config.BY_NAME[name]
    action = _actions()[name]
    assert config.flag(name) in action.option_strings and action.default is None
    assert tuple(action.choices or ()) == tuple(p.choices or ())
    assert p.description in action.help
    # the spec's default, written as a user would, parses back to it
    text = {True: 'on', False: 'off'}.get(p.default) if isinstance(p.default, bool) else \
        ','.join(str(v) for v in p.default) if isinstance(p.default, list) else str(p.default)
    value = build_parser().parse_args(['--bag', 'b', '--out', 'o', config.flag(name), text]).__dict__[name]
    assert value == p.default or (p.default == [''] and value == [''])


def test_ranges_and_choices_are_the_specs_on_both_sides(tmp_path, capsys):
    from fusion_mapper.bag_to_map import main
    for flag, value, why in (('--k-e', '1.5', 'parameter k_e must be in [0, 1]'),
                             ('--beam-stride', '0', 'parameter beam_stride must be in [1,'),
                             ('--footprint-radius', '-1', 'parameter footprint_radius must be in [0,')):
        with pytest.raises(SystemExit) as exit_:
            main(['--bag', str(tmp_path), '--out', str(tmp_path / 'o'), flag, value])
        assert exit_.value.code == 2 and f'bag_to_map: {flag}: {why}' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['--bag', str(tmp_path), '--out', str(tmp_path / 'o'), '--fusion-rule', 'majority'])
    assert "invalid choice: 'majority'" in capsys.readouterr().err
    with pytest.raises(ValueError, match='parameter occupancy_profile must be one of cusp, parabolic'):
        config.settings({'occupancy_profile': 'square'})
    assert config.settings({'dombi_lambda': 3})['dombi_lambda'] == 3.0      # an integer for a double


def test_the_older_flags_and_options_still_work():
    args = build_parser().parse_args(['--bag', 'b', '--out', 'o', '--rule', 'fuzzy_max', '--ring', 'nomad200',
                                      '--pose-topic', '/pose', '--clear-on-max', 'off', '--pose-source', 'topic'])
    assert (args.fusion_rule, args.sensor_ring, args.odom_topic, args.clear_on_max_reading, args.pose_source) == \
        ('fuzzy_max', 'nomad200', '/pose', False, 'odometry')
    assert set(ALIASES.values()) <= set(config.OFFLINE)
