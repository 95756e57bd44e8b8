"""What `ros2 param dump` shows and `--params-file` takes back: every parameter of every node has
a value, and a dump fed back to a new node gives the same parameters. Each node declares exactly
its spec (``PARAMETERS``): what `ros2 param describe` shows comes from it, and the packages'
config YAMLs hold its defaults."""
from __future__ import annotations

import importlib

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
from ros_harness import ROOT

pytestmark = pytest.mark.nodes

NODES = (('sonar_sim', 'sonar_sim_node'), ('fusion_mapper', 'fusion_mapper_node'),
         ('astar_planner', 'astar_planner_node'))
SPECS = {'sonar_sim_node': ('sonar_sim.nodes.sim_node', 'sonar_sim', 'sim.yaml'),
         'fusion_mapper_node': ('fusion_mapper.nodes.mapper_node', 'fusion_mapper', 'mapper.yaml'),
         'astar_planner_node': ('astar_planner.nodes.planner_node', 'astar_planner', 'planner.yaml')}


def spec(name: str) -> dict:
    return {p.name: p for p in importlib.import_module(SPECS[name][0]).PARAMETERS}
_FIELDS = {ParameterType.PARAMETER_BOOL: 'bool_value', ParameterType.PARAMETER_INTEGER: 'integer_value',
           ParameterType.PARAMETER_DOUBLE: 'double_value', ParameterType.PARAMETER_STRING: 'string_value',
           ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
           ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
           ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
           ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
           ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value'}


def dump(client, name: str) -> dict:
    """The node's parameters as `ros2 param dump` reads them: list, then get; name -> (type, value)."""
    names = client.call(client.node.create_client(ListParameters, f'/{name}/list_parameters'),
                        ListParameters.Request()).result.names
    values = client.call(client.node.create_client(GetParameters, f'/{name}/get_parameters'),
                         GetParameters.Request(names=list(names))).values
    assert len(values) == len(names), f'{name}: get_parameters answered {len(values)} of {len(names)} names'
    out = {}
    for n, v in zip(names, values, strict=True):
        field = _FIELDS.get(v.type)
        out[n] = (v.type, None if field is None else list(getattr(v, field)) if 'array' in field else
                  getattr(v, field))
    return out


@pytest.mark.parametrize('package,name', NODES)
def test_a_dump_is_complete_and_round_trips_through_a_params_file(ros, tmp_path, package, name):
    procs, client = ros
    procs.start(package, name)
    procs.wait_ready(client)
    first = dump(client, name)
    unset = sorted(n for n, (t, _) in first.items() if t == ParameterType.PARAMETER_NOT_SET)
    assert not unset, f'{name}: parameters without a value (missing from a dump): {unset}'
    params = spec(name)
    assert set(first) == set(params) | {'use_sim_time', 'start_type_description_service'}   # rclpy's own two
    described = client.call(client.node.create_client(DescribeParameters, f'/{name}/describe_parameters'),
                            DescribeParameters.Request(names=list(params))).descriptors
    for d in described:
        want = params[d.name].descriptor()
        got = (d.description, d.read_only, d.additional_constraints, list(d.integer_range),
               list(d.floating_point_range))
        assert got == (want.description, want.read_only, want.additional_constraints, list(want.integer_range),
                       list(want.floating_point_range)), d.name
    params = {n: v for n, (_, v) in first.items() if n != 'use_sim_time'} | {'use_sim_time': False}
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({name: {'ros__parameters': params}}))
    procs.stop()
    procs.procs.clear()
    procs.start(package, name, ros_args=('--params-file', str(path)))
    procs.wait_ready(client)
    assert dump(client, name) == first


@pytest.mark.parametrize('name', SPECS)
def test_config_yaml_holds_the_specs_defaults(name):
    _, package, config = SPECS[name]
    doc = yaml.safe_load((ROOT / 'src' / package / 'config' / config).read_text())['/**']['ros__parameters']
    params = spec(name)
    assert set(doc) <= set(params)
    differ = {k: (v, params[k].default) for k, v in doc.items() if v != params[k].default}
    assert not differ, f'{config} and the spec disagree: {differ}'


def test_integers_are_taken_for_double_parameters_at_start_and_at_run_time(ros):
    """Stock rclpy stops a node given -p dombi_lambda:=3 for a double; the spec takes the integer."""
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import SetParameters
    procs, client = ros
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'dombi_lambda': 3, 'k_e': 0, 'publish_rate': 2})
    client.spin_until(lambda: 'ready (kernel loaded' in procs.logs(), 120, lambda: 'the mapper\n' + procs.logs())
    got = client.call(client.node.create_client(GetParameters, '/fusion_mapper_node/get_parameters'),
                      GetParameters.Request(names=['dombi_lambda'])).values[0]
    assert (got.type, got.double_value) == (ParameterType.PARAMETER_DOUBLE, 3.0)
    setter = client.node.create_client(SetParameters, '/fusion_mapper_node/set_parameters')
    for value, ok in ((ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=5), True),
                      (ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='five'), False)):
        res = client.call(setter, SetParameters.Request(parameters=[Parameter(name='dombi_lambda', value=value)]))
        assert res.results[0].successful is ok, res.results[0].reason
    assert 'must be a number' in res.results[0].reason
    assert procs.procs[0][0].poll() is None and 'Traceback' not in procs.logs()
