"""The tests themselves: every test asserts something (an assert, a pytest.raises, or a helper that
asserts), every test that starts processes is marked ``nodes``, and pytest.ini names real folders."""
from __future__ import annotations

import ast
import configparser
from pathlib import Path

from ros_harness import ROOT

TEST_FILES = sorted([*(ROOT / 'tests').glob('test_*.py'), *(ROOT / 'src').glob('*/test/test_*.py')])
#: helpers of the harness that raise AssertionError when what they wait for does not come
HARNESS_CHECKS = {'spin_until', 'call'}


def _asserts(node: ast.AST) -> bool:
    """True if the code holds an assert or a pytest.raises / pytest.warns / pytest.fail."""
    for n in ast.walk(node):
        if isinstance(n, ast.Assert):
            return True
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr in ('raises', 'warns', 'fail'):
            return True
    return False


def _called(node: ast.AST) -> set[str]:
    return {n.func.id if isinstance(n.func, ast.Name) else n.func.attr for n in ast.walk(node)
            if isinstance(n, ast.Call) and isinstance(n.func, (ast.Name, ast.Attribute))}


def _checking_helpers(files: list[Path]) -> set[str]:
    """Names of module-level functions (of the test files and the tests' helper modules) that assert."""
    names = set(HARNESS_CHECKS)
    for path in [*files, *(ROOT / 'tests').glob('*.py')]:
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and _asserts(node):
                names.add(node.name)
    return names


def test_every_test_asserts_something():
    helpers = _checking_helpers(TEST_FILES)
    silent = []
    for path in TEST_FILES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name.startswith('test_') and not _asserts(node) \
                    and not (_called(node) & helpers):
                silent.append(f'{path.relative_to(ROOT)}::{node.name}')
    assert not silent, f'tests that assert nothing: {silent}'


def test_the_check_can_fail(tmp_path):
    path = tmp_path / 'test_x.py'
    path.write_text('def test_runs():\n    int("1")\n\ndef test_checks():\n    assert int("1") == 1\n')
    tree = ast.parse(path.read_text())
    verdicts = {n.name: _asserts(n) for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert verdicts == {'test_runs': False, 'test_checks': True}


def test_tests_that_start_processes_are_marked_nodes():
    unmarked = []
    for path in TEST_FILES:
        text = path.read_text()
        starts = 'subprocess.Popen' in text or 'procs.start(' in text or "executable('" in text
        if starts and 'pytest.mark.nodes' not in text:
            unmarked.append(str(path.relative_to(ROOT)))
    assert not unmarked, f'these start processes but are not marked nodes: {unmarked}'


def test_pytest_ini_names_folders_that_exist():
    ini = configparser.ConfigParser()
    ini.read(ROOT / 'pytest.ini')
    paths = ini['pytest']['testpaths'].split()
    assert paths and all((ROOT / p).is_dir() for p in paths), [p for p in paths if not (ROOT / p).is_dir()]
