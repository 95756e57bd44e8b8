"""Write a CMake prefix that shadows the venv's ROS 2 packages whose exported CMake files name the
machine that built the PyPI wheels (``/opt/python/cp311-cp311/...``: its Python and numpy include
folders), with those paths pointing into this venv instead.

    python scripts/cmake_overlay.py OVERLAY_DIR

(run with the venv's Python). For every package ``P`` of ``<venv>/share/P/cmake`` with such a
path, ``OVERLAY_DIR/share/P/cmake`` is a patched copy of that folder and every other entry of
``<venv>/share/P`` a symlink to the venv's; ``OVERLAY_DIR/include`` and ``OVERLAY_DIR/lib`` are
symlinks to the venv's, so that paths the exported files compute relative to themselves (headers,
libraries, interface files) still land in the venv. Put OVERLAY_DIR first on CMAKE_PREFIX_PATH,
the venv after it. The folder is written anew each time; prints how many files were patched.
"""
from __future__ import annotations

import re
import shutil
import sys
import sysconfig
from pathlib import Path

#: where the wheels were built: the interpreter prefix of their build machine
BUILD_PREFIX = re.compile(r'/opt/python/cp3\d+-cp3\d+m?')


def replacements() -> list[tuple[re.Pattern[str], str]]:
    """(pattern, replacement) pairs, most specific first."""
    include = sysconfig.get_paths()['include']
    site = sysconfig.get_paths()['purelib']
    prefix = BUILD_PREFIX.pattern
    return [
        (re.compile(prefix + r'/include/python3\.\d+'), include),
        (re.compile(prefix + r'/lib/python3\.\d+/site-packages'), site),
    ]


def main(overlay: Path) -> int:
    venv = Path(sys.prefix)
    if overlay.exists():
        shutil.rmtree(overlay)
    (overlay / 'share').mkdir(parents=True)
    for name in ('include', 'lib'):
        (overlay / name).symlink_to(venv / name, target_is_directory=True)
    rules = replacements()
    patched = 0
    for cmake_dir in sorted(venv.glob('share/*/cmake')):
        files = sorted(p for p in cmake_dir.iterdir() if p.is_file())
        if not any(BUILD_PREFIX.search(p.read_text(errors='replace')) for p in files):
            continue
        package = cmake_dir.parent
        target = overlay / 'share' / package.name
        target.mkdir()
        for entry in package.iterdir():
            if entry.name != 'cmake':
                (target / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
        (target / 'cmake').mkdir()
        for path in files:
            text = path.read_text()
            new = text
            for pattern, value in rules:
                new = pattern.sub(value, new)
            if BUILD_PREFIX.search(new):
                left = BUILD_PREFIX.search(new)
                raise SystemExit(f'{path}: a path of the wheels\' build machine is left unpatched '
                                 f'({new[left.start():left.start() + 80]!r})')
            patched += new != text
            (target / 'cmake' / path.name).write_text(new)
    print(f'{patched} CMake files patched')
    return 0


if __name__ == '__main__':
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    raise SystemExit(main(Path(sys.argv[1]).resolve()))
