"""Where numba keeps the suite's compiled kernels: a user cache folder, never the source or the
install tree (numba's default is a ``__pycache__`` beside each source file).

Every package of the suite imports this (through ``sonar_fusion_common``) before it imports
numba, so ``NUMBA_CACHE_DIR`` is set before numba reads it; a value the user set is kept.
"""
from __future__ import annotations

import os
import sys

SUBDIR = os.path.join('sonar_fusion', 'numba')


def default_cache_dir() -> str:
    """``$XDG_CACHE_HOME/sonar_fusion/numba``, or ``~/.cache/sonar_fusion/numba`` when
    XDG_CACHE_HOME is unset, empty or relative (as the XDG base directory spec says)."""
    base = os.environ.get('XDG_CACHE_HOME', '')
    if not os.path.isabs(base):
        base = os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, SUBDIR)


def use_user_cache() -> str:
    """Point numba's cache at the user cache folder unless NUMBA_CACHE_DIR is set; returns the
    folder in use. If numba was imported already, its configuration is updated too."""
    path = os.environ.get('NUMBA_CACHE_DIR') or default_cache_dir()
    os.environ['NUMBA_CACHE_DIR'] = path
    config = sys.modules.get('numba.core.config')
    if config is not None and not getattr(config, 'CACHE_DIR', ''):
        setattr(config, 'CACHE_DIR', path)  # noqa: B010 (a module only found at run time)
    return path
