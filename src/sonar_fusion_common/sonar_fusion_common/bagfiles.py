"""What a bag path may be before anything opens it: a FIFO given as a bag file blocks its reader
for good, a device (/dev/zero) never ends, a directory where a file belongs fails deep inside a
reader. Such paths are refused at once, in one line."""
from __future__ import annotations

import stat
from pathlib import Path

# the files of a rosbag2 directory (and a ROS 1 bag) that readers open
BAG_FILE_SUFFIXES = ('.mcap', '.db3', '.bag', '.zstd', '.yaml')


def _kind(mode: int) -> str | None:
    """What a file that is no regular file is, or None for a regular one."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISFIFO(mode):
        return 'a FIFO (named pipe)'
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return 'a device'
    if stat.S_ISDIR(mode):
        return 'a directory'
    if stat.S_ISSOCK(mode):
        return 'a socket'
    return 'not a regular file'


def bag_path_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as a bag without even opening it (one line naming the file),
    or None. A directory is a rosbag2 bag: each of its bag files (metadata.yaml, .mcap, .db3, ...)
    must be a regular file; anything else must be one itself."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        return f'{path}: {exc.strerror.lower() if exc.strerror else "cannot be read"}'
    if not stat.S_ISDIR(mode):
        kind = _kind(mode)
        return f'{path}: {kind}, not a bag file' if kind else None
    try:
        entries = sorted(path.iterdir())
    except OSError as exc:
        return f'{path}: {exc.strerror.lower() if exc.strerror else "cannot be listed"}'
    for entry in entries:
        if entry.name == 'metadata.yaml' or entry.suffix in BAG_FILE_SUFFIXES:
            try:
                kind = _kind(entry.stat().st_mode)
            except OSError:
                kind = 'a broken link'
            if kind:
                return f'{entry}: {kind}, not a bag file'
    return None
