"""What `ros2 param dump` shows and `--params-file` takes back: every parameter of every node has
a value, and a dump fed back to a new node gives the same parameters."""
from __future__ import annotations

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters

pytestmark = pytest.mark.nodes

NODES = (('sonar_sim', 'sonar_sim_node'), ('fusion_mapper', 'fusion_mapper_node'),
         ('astar_planner', 'astar_planner_node'))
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
    first = dump(client, name)
    unset = sorted(n for n, (t, _) in first.items() if t == ParameterType.PARAMETER_NOT_SET)
    assert not unset, f'{name}: parameters without a value (missing from a dump): {unset}'
    params = {n: v for n, (_, v) in first.items() if n != 'use_sim_time'} | {'use_sim_time': False}
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({name: {'ros__parameters': params}}))
    procs.stop()
    procs.procs.clear()
    procs.start(package, name, ros_args=('--params-file', str(path)))
    assert dump(client, name) == first
