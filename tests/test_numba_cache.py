"""numba's compiled kernels are cached in the user's cache folder, never in the source or install
tree (issue 23: an installed node wrote cache files into src/*/__pycache__), and a NUMBA_CACHE_DIR
the user set is kept."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ros_harness import ROOT

# imports every package's compiled code, says where each would cache, then compiles the bag
# reader's record walk (about a second) so that files are really written
PROBE = """
import numba.core.config
import astar_planner.astar, fusion_mapper.kernel, fusion_mapper.mcap_bulk, sonar_fusion_common.beam_bounds
import sonar_sim.raytrace
print(numba.core.config.CACHE_DIR)
for f in (astar_planner.astar._astar_kernel, fusion_mapper.kernel.bayes_band, fusion_mapper.mcap_bulk._messages,
          sonar_fusion_common.beam_bounds.annulus_bounds, sonar_sim.raytrace._trace_many):
    print(f._cache._cache_path)
fusion_mapper.mcap_bulk.warm_up()
"""


def cache_files(*roots: Path) -> set[Path]:
    """numba's cache files (index and data) under the folders."""
    return {p for root in roots for pattern in ('*.nbi', '*.nbc') for p in root.rglob(pattern)}


def probe(env: dict) -> list[str]:
    res = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout.split()


def test_the_cache_is_the_users_never_the_source_or_install_tree(tmp_path):
    trees = (ROOT / 'src', ROOT / 'ros2_ws' / 'install', ROOT / 'ros2_ws' / 'build')
    before = cache_files(*trees)
    env = {k: v for k, v in os.environ.items() if k not in ('NUMBA_CACHE_DIR', 'XDG_CACHE_HOME')}
    for name, env_extra, folder in (('XDG_CACHE_HOME', {'XDG_CACHE_HOME': str(tmp_path / 'xdg')}, tmp_path / 'xdg'),
                                    ('HOME', {'HOME': str(tmp_path / 'home')}, tmp_path / 'home' / '.cache')):
        lines = probe(env | env_extra)
        want = folder / 'sonar_fusion' / 'numba'
        assert lines[0] == str(want), name
        assert all(Path(line).parent == want for line in lines[1:]), (name, lines)
        assert cache_files(want), f'{name}: nothing written to {want}'
    assert cache_files(*trees) == before            # nothing written beside the sources or into the install


def test_a_cache_folder_the_user_set_is_kept(tmp_path):
    mine = tmp_path / 'mine'
    lines = probe(dict(os.environ, NUMBA_CACHE_DIR=str(mine), XDG_CACHE_HOME=str(tmp_path / 'xdg')))
    assert lines[0] == str(mine) and all(Path(line).parent == mine for line in lines[1:])
    assert cache_files(mine) and not (tmp_path / 'xdg').exists()
