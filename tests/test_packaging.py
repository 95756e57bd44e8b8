"""The suite's packages are real ament_python packages with what `ros2 run` / `ros2 launch` need."""
from __future__ import annotations

import ast
import xml.etree.ElementTree as ET

import pytest
from ros_harness import INSTALL, ROOT

PACKAGES = {
    'sonar_fusion_common': set(),
    'sonar_sim': {'sonar_sim_node', 'make_worlds', 'record_bag', 'bag_player', 'bag_recorder'},
    'fusion_mapper': {'fusion_mapper_node', 'bag_to_map', 'merge_evidence', 'evidence_merger'},
    'astar_planner': {'astar_planner_node'},
    'sonar_fusion_experiments': {'table1', 'make_pairs', 'sonar_fusion_demo', 'fuse_world', 'bag_convergence'},
}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_and_install_space(package, workspace):
    root = ET.parse(ROOT / 'src' / package / 'package.xml').getroot()
    assert root.get('format') == '3' and root.findtext('name') == package
    assert root.find('export/build_type').text == 'ament_python'
    email = root.find('maintainer').get('email')
    assert '@' in email and '.' in email.split('@')[1] and len(email.split('.')[-1]) >= 2
    assert (ROOT / 'src' / package / 'resource' / package).exists()
    # colcon built it as an ament package: the ament index marker and the executables in lib/<pkg>
    assert (INSTALL / package / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).exists()
    assert (INSTALL / package / 'share' / package / 'package.xml').exists()
    for exe in PACKAGES[package]:
        assert (INSTALL / package / 'lib' / package / exe).exists(), exe


@pytest.mark.parametrize('tool', ['bag_to_map', 'merge_evidence', 'fuse_world', 'table1', 'record_bag',
                                  'bag_convergence'])
def test_console_scripts_work_from_an_activated_venv(tool):
    """`source .venv/bin/activate` puts only .venv/bin on PATH (no ros_env.sh): the tools are there."""
    import os
    import subprocess
    env = {'PATH': f'{ROOT / ".venv" / "bin"}:/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp'),
           'VIRTUAL_ENV': str(ROOT / '.venv')}
    res = subprocess.run([tool, '--help'], env=env, capture_output=True, text=True, timeout=120, cwd='/')
    assert res.returncode == 0 and 'usage' in res.stdout, res.stderr[-500:]


def test_launch_file_follows_launch_ros_and_is_installed(workspace):
    path = ROOT / 'src' / 'sonar_fusion_experiments' / 'launch' / 'sonar_fusion.launch.py'
    assert (INSTALL / 'sonar_fusion_experiments' / 'share' / 'sonar_fusion_experiments' / 'launch' / path.name).exists()
    tree = ast.parse(path.read_text())
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in names
    nodes = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, 'id', '') == 'Node']
    started = {(kw.value.value) for c in nodes for kw in c.keywords if kw.arg == 'executable'}
    assert started == {'sonar_sim_node', 'fusion_mapper_node', 'astar_planner_node'}
    # a node that ends (say the planner on world:=nowhere) ends the launch
    assert all('on_exit' in {kw.arg for kw in c.keywords} for c in nodes)
    args = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, 'id', '') ==
            'DeclareLaunchArgument']
    assert 'fusion_rule' in {a.args[0].value for a in args}
    # the rules and the axis echoes' model cone come from their packages, not from copies
    imported = {(n.module, a.name) for n in tree.body if isinstance(n, ast.ImportFrom) for a in n.names}
    assert {('fusion_mapper.rules', 'RULES'), ('sonar_fusion_experiments.echo_models', 'AXIS_FOV_SCALE')} <= imported
    for pkg, cfg in (('sonar_sim', 'sim.yaml'), ('fusion_mapper', 'mapper.yaml'), ('astar_planner', 'planner.yaml')):
        assert (INSTALL / pkg / 'share' / pkg / 'config' / cfg).exists()
    try:
        from launch import LaunchDescription  # noqa: F401  (only on a full ROS 2 install)
        from launch_ros.actions import Node  # noqa: F401
    except ImportError:
        return
    import importlib.util
    spec = importlib.util.spec_from_file_location('sonar_fusion_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.generate_launch_description().entities


def test_config_yaml_files_are_parameter_files():
    import yaml
    for pkg, cfg in (('sonar_sim', 'sim.yaml'), ('fusion_mapper', 'mapper.yaml'), ('astar_planner', 'planner.yaml')):
        doc = yaml.safe_load((ROOT / 'src' / pkg / 'config' / cfg).read_text())
        assert set(doc) == {'/**'} and 'ros__parameters' in doc['/**']
