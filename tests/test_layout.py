"""One-way dependencies: the base package depends on no other package of the suite; the
simulator, the mapper and the planner only on the base; the harness may use them all."""
from __future__ import annotations

import ast
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ros_harness import ROOT

OURS = ('sonar_fusion_common', 'sonar_sim', 'fusion_mapper', 'astar_planner', 'sonar_fusion_experiments')
#: what each package may import (and name in package.xml) of the suite's packages
ALLOWED = {
    'sonar_fusion_common': set(),
    'sonar_sim': {'sonar_fusion_common'},
    'fusion_mapper': {'sonar_fusion_common'},
    'astar_planner': {'sonar_fusion_common'},
    'sonar_fusion_experiments': set(OURS) - {'sonar_fusion_experiments'},
}
PRODUCT = ('sonar_fusion_common', 'fusion_mapper', 'astar_planner')


def modules(package: str) -> list[str]:
    """Dotted names of every module of a package's Python tree."""
    base = ROOT / 'src' / package
    return sorted('.'.join(p.relative_to(base).with_suffix('').parts).removesuffix('.__init__')
                  for p in (base / package).rglob('*.py'))


def imported_packages(path: Path) -> set[str]:
    """The suite's packages a file imports anywhere (module level or inside functions), by an
    import statement or by name (``importlib.import_module('...')``, ``__import__('...')``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else \
            [node.args[0].value] if _by_name(node) else []
        found |= {n.split('.')[0] for n in names} & set(OURS)
    return found


def _by_name(node: ast.AST) -> bool:
    """A call importing a module named by a string: import_module('x') or __import__('x')."""
    if not (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)):
        return False
    f = node.func
    return (isinstance(f, ast.Attribute) and f.attr == 'import_module') or \
        (isinstance(f, ast.Name) and f.id in ('import_module', '__import__'))


def test_imports_by_name_are_seen(tmp_path):
    """The test above would miss an upward import made by name if the walk did not see them."""
    path = tmp_path / 'm.py'
    path.write_text("import importlib\nimportlib.import_module('sonar_fusion_experiments.table1')\n"
                    "def f():\n    return __import__('sonar_sim')\n")
    assert imported_packages(path) == {'sonar_fusion_experiments', 'sonar_sim'}


@pytest.mark.parametrize('package', OURS)
def test_imports_and_package_xml_follow_the_one_way_graph(package):
    own = ROOT / 'src' / package
    bad = {str(p.relative_to(ROOT)): imported_packages(p) - ALLOWED[package] - {package}
           for p in own.rglob('*.py') if 'test' not in p.relative_to(own).parts[:1]}
    assert not {k: v for k, v in bad.items() if v}
    xml = ET.parse(own / 'package.xml').getroot()
    depends = {e.text for e in xml if e.tag.endswith('depend')} & set(OURS)
    assert depends <= ALLOWED[package]
    if package != 'sonar_fusion_common':
        assert 'sonar_fusion_common' in depends


@pytest.mark.parametrize('package', OURS)
def test_a_packages_tests_import_what_the_package_may(package):
    """Tests live with the package they test: a mapper test that needs the simulator belongs to
    the experiments (which may use every package)."""
    tests = ROOT / 'src' / package / 'test'
    bad = {p.name: imported_packages(p) - ALLOWED[package] - {package} for p in tests.rglob('*.py')}
    assert not {k: v for k, v in bad.items() if v}


BLOCK = """
import importlib, importlib.abc, sys
blocked = set(sys.argv[1].split(','))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in blocked:
            raise ModuleNotFoundError(f'{name} is made unimportable by the test', name=name)
sys.meta_path.insert(0, Block())
for name in sys.argv[2:]:
    importlib.import_module(name)
print('imported', len(sys.argv) - 2)
"""


@pytest.mark.parametrize('package', PRODUCT)
def test_every_product_module_imports_without_the_simulator(package):
    """A robot that only maps (or plans) installs neither the simulator nor the harness."""
    blocked = ('sonar_sim', 'sonar_fusion_experiments') if package != 'sonar_fusion_common' else \
        tuple(p for p in OURS if p != package)
    names = modules(package)
    res = subprocess.run([sys.executable, '-c', BLOCK, ','.join(blocked), *names], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ['imported', str(len(names))]


def test_the_blocker_really_blocks():
    """The test above would pass vacuously if blocking failed: a harness module must not import."""
    res = subprocess.run([sys.executable, '-c', BLOCK, 'sonar_sim', 'sonar_fusion_experiments.experiment'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and 'made unimportable by the test' in res.stderr


#: the rosdep key of each third-party module (rosbags, mcap and foxglove-sdk have none: pip only, README)
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml', 'PIL': 'python3-pil',
          'numba': 'python3-numba', 'tqdm': 'python3-tqdm', 'matplotlib': 'python3-matplotlib'}
PIP_ONLY = {'rosbags', 'mcap', 'zstandard', 'lz4', 'foxglove'}   # foxglove-sdk: the optional live view
OPTIONAL = {'launch', 'launch_ros'}      # the launch file's, outside the Python packages


def third_party_imports(path: Path) -> set[str]:
    """Top-level names of the non-stdlib modules a file imports (ROS packages included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != '__future__'} - set(OURS)


@pytest.mark.parametrize('package', OURS)
def test_package_xml_names_every_dependency_its_code_imports(package):
    own = ROOT / 'src' / package
    xml = ET.parse(own / 'package.xml').getroot()
    depends = {e.text for e in xml if e.tag in ('exec_depend', 'depend')}
    imported = set().union(*(third_party_imports(p) for p in (own / package).rglob('*.py')))
    missing = {ROSDEP.get(name, name) for name in imported - PIP_ONLY - OPTIONAL} - depends
    assert not missing, f'{package}/package.xml lacks {sorted(missing)}'


MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 500


def too_long(paths: list[Path]) -> list[str]:
    """Modules over MAX_MODULE_LINES lines and functions over MAX_FUNCTION_LINES (decorators not counted)."""
    found = []
    for path in paths:
        text = path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            found.append(f'{path.name}: {len(text.splitlines())} lines')
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and \
                    node.end_lineno is not None and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES:
                found.append(f'{path.name}: {node.name}() {node.end_lineno - node.lineno + 1} lines')
    return found


def test_no_module_or_function_under_src_is_too_long():
    code = [p for p in (ROOT / 'src').rglob('*.py') if 'test' not in p.relative_to(ROOT / 'src').parts]
    assert len(code) > 50
    assert not too_long(code), too_long(code)


def test_the_length_check_can_fail(tmp_path):
    body = '\n'.join(f'    x{i} = {i}' for i in range(MAX_FUNCTION_LINES))
    (tmp_path / 'long.py').write_text(f'def long():\n{body}\n' + '\n' * MAX_MODULE_LINES)
    assert too_long([tmp_path / 'long.py']) == [f'long.py: {MAX_MODULE_LINES + MAX_FUNCTION_LINES + 1} lines',
                                                f'long.py: long() {MAX_FUNCTION_LINES + 1} lines']
