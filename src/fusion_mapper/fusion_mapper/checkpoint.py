"""Checkpoints of a live mapper's evidence: written atomically, reloaded after a crash.

A checkpoint holds the rule, the grid's geometry, its evidence state, per-cell counts and
footprint visits, and the counters; it is written to a temporary file, fsynced and renamed onto the target, so a
crash at any moment leaves either the previous checkpoint or the new one, never half of one, and
a symlink at the target is replaced, never followed. The readings kept for re-fusion are not in
it: after a resume, a rule change re-fuses only what came since. Readings still waiting for
their pose are not in it either (nor in its counters): a resumed mapper has none pending.

At a node's start (:func:`resume_at_start`), temporary files of an interrupted write are removed, and a
checkpoint that cannot be read, or is of another rule or grid, is moved aside (never overwritten
later) and the node starts empty.
"""
from __future__ import annotations

import json
import math
import os
import time
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from sonar_fusion_common.errors import SonarFusionError
from sonar_fusion_common.geometry import GridGeometry, grid_problem
from sonar_fusion_common.mapio import replacing

from .live import LiveMapper
from .npz_stream import npz_writer, write_layered, write_member, write_whole
from .tile_budget import tiles_for
from .tiles import TILE_CELLS, dense_used_tiles

VERSION = 1
_PER_TOPIC = ('received', 'fused', 'dropped', 'dropped_by_topic')          # Counter fields of Counters
_TOTALS = ('poses', 'no_echo', 'too_close', 'no_echo_ignored', 'off_map', 'over_max_cells', 'dead_points', 'clipped',
           'grown', 'time_jumps_back')
_REQUIRED = ('received', 'fused', 'poses', 'no_echo', 'too_close')      # in every version-1 checkpoint


class CheckpointError(SonarFusionError, ValueError):
    """A checkpoint that cannot be read (cut short, damaged, not a checkpoint at all)."""


class CheckpointMismatchError(SonarFusionError, ValueError):
    """A readable checkpoint of another rule or grid than the mapper's."""


class Logger(Protocol):
    """What :func:`resume_at_start` logs through (an rclpy or a logging logger)."""

    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...

    def error(self, message: str) -> Any: ...


def _pending_by_topic(live: LiveMapper) -> Counter:
    """Readings received but still waiting for a pose (Range queue and laser scans), per topic."""
    names = live.queue.topics
    pending = Counter(names[t] for t in live.queue.pending.arrays()['topic'].tolist())
    for scan in live.queue.scans:
        pending[names[scan.topic]] += scan.beams
    return pending


def save_checkpoint(live: LiveMapper, path: Path) -> Path:
    """Write the mapper's evidence to ``path`` (.npz), atomically."""
    g = live.geometry
    c = live.counters
    counters: dict[str, Any] = {k: dict(getattr(c, k)) for k in _PER_TOPIC}
    counters['received'] = dict(c.received - _pending_by_topic(live))     # not pending after a resume
    counters.update({k: int(getattr(c, k)) for k in _TOTALS})
    meta = {'version': VERSION, 'rule': live.rule, 'dombi_lambda': float(live.grid.lam),
            'geometry': [g.width, g.height, g.resolution, g.origin_x, g.origin_y], 'counters': counters}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        grid = live.grid      # the state 128 rows at a time: a campus map's is hundreds of MB dense
        with tmp.open('wb') as fh, npz_writer(fh, compress=False) as zf:
            write_whole(zf, 'meta', np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
            write_layered(zf, 'state', (grid.state_layers, *g.shape), np.float64,
                          (part._state for _, part in grid.parts()), path.parent)
            write_member(zf, 'count', g.shape, np.int32, grid.bands('count'))
            write_member(zf, 'visits', g.shape, np.int32, grid.bands('visits'))
    return path


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split()) or type(exc).__name__


def _read(path: Path) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """(meta, state, count, footprint visits) of a checkpoint file; CheckpointError if it does not
    parse, CheckpointMismatchError if it is of another version."""
    if not Path(path).is_file():           # a FIFO would block the read, a directory fail it
        raise CheckpointError(f'{path}: not a readable checkpoint (not a regular file)')
    try:
        with zipfile.ZipFile(path) as archive:       # np.load checks a member's CRC only if it reads to its end
            bad = archive.testzip()
        if bad is not None:
            raise ValueError(f'{bad} fails its CRC')
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(bytes(data['meta']).decode())
            state, count = np.asarray(data['state']), np.asarray(data['count'])
            # footprint visits (checkpoints written before footprint clearing have none)
            visits = np.asarray(data['visits']) if 'visits' in data else np.zeros_like(count)
    except Exception as exc:  # noqa: BLE001 -- BadZipFile, EOFError, KeyError, ValueError, OSError ...: unreadable
        raise CheckpointError(f'{path}: not a readable checkpoint ({_one_line(exc)})') from None
    if isinstance(meta, dict) and isinstance(meta.get('version'), int) and meta['version'] != VERSION:
        raise CheckpointMismatchError(f'{path}: checkpoint version {meta["version"]}, this mapper reads version '
                                      f'{VERSION}')
    problem = _meta_problem(meta)
    if problem is None and not (state.dtype == np.float64 and state.ndim == 3 and count.ndim == 2
                                and np.issubdtype(count.dtype, np.integer) and visits.shape == count.shape
                                and np.issubdtype(visits.dtype, np.integer)):
        problem = f'arrays of the wrong kind (state {state.dtype} {state.shape}, count {count.dtype} {count.shape}, ' \
                  f'visits {visits.dtype} {visits.shape})'
    if problem is not None:
        raise CheckpointError(f'{path}: not a readable checkpoint ({problem})')
    return meta, state, count, visits


def _is_count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _meta_problem(meta: object) -> str | None:
    """What is wrong with a checkpoint's metadata, or None."""
    if not isinstance(meta, dict):
        return f'its metadata is a JSON {type(meta).__name__}, not an object'
    if meta.get('version') != VERSION:
        return f'checkpoint version {meta.get("version")!r}, expected {VERSION}'
    missing = [k for k in ('rule', 'dombi_lambda', 'geometry', 'counters') if k not in meta]
    if missing:
        return f'its metadata lacks {", ".join(missing)}'
    geometry = meta['geometry']
    if not (isinstance(meta['rule'], str) and isinstance(meta['dombi_lambda'], (int, float))
            and isinstance(geometry, list) and len(geometry) == 5
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in geometry)
            and _is_count(geometry[0]) and _is_count(geometry[1])):
        return 'its rule, lambda or grid is not of the right type'
    if grid_problem(*geometry) is not None:
        return f'its grid: {grid_problem(*geometry)[1]}'      # type: ignore[index]  # not None: just checked
    return _counters_problem(meta['counters'])


def _counters_problem(c: object) -> str | None:
    if not isinstance(c, dict) or any(k not in c for k in _REQUIRED):
        return f'its counters lack {", ".join(k for k in _REQUIRED if not isinstance(c, dict) or k not in c)}'
    for key in _PER_TOPIC:
        if key in c and not (isinstance(c[key], dict) and all(isinstance(t, str) and _is_count(n)
                                                                for t, n in c[key].items())):
            return f'its counter {key} is not counts by name'
    if not all(_is_count(c[k]) for k in _TOTALS if k in c):
        return 'its counters are not counts'
    return None


def _check_fits(live: LiveMapper, meta: dict, state: np.ndarray, count: np.ndarray, path: Path
                ) -> tuple[GridGeometry, np.ndarray]:
    """The checkpoint's grid and state as this mapper holds them; CheckpointMismatchError if it is
    of another rule or grid, CheckpointError if its arrays do not match its grid."""
    rule, lam = meta['rule'], float(meta['dombi_lambda'])
    if rule != live.rule or (live.rule == 'fuzzy_dombi' and lam != live.grid.lam):
        raise CheckpointMismatchError(f'{path}: the checkpoint is of rule {rule} (lambda {lam:g}), this mapper\'s is '
                                      f'{live.rule} (lambda {live.grid.lam:g}); start with that rule to resume it')
    w, h, res, ox, oy = meta['geometry']
    geometry = GridGeometry(width=int(w), height=int(h), resolution=float(res), origin_x=float(ox),
                            origin_y=float(oy))
    mine = live.geometry
    if not math.isclose(geometry.resolution, mine.resolution, rel_tol=1e-12):
        raise CheckpointMismatchError(f'{path}: the checkpoint\'s grid has cells of {geometry.resolution:g} m, this '
                                      f'mapper\'s of {mine.resolution:g} m (resolution); start with its resolution to '
                                      'resume it')
    if live.extent == 'fixed' and geometry != mine:
        raise CheckpointMismatchError(f'{path}: the checkpoint\'s grid {geometry} is not the fixed grid {mine}')
    if geometry.width * geometry.height > live.max_extent_cells:
        raise CheckpointMismatchError(f'{path}: the checkpoint\'s grid of {geometry.width} x {geometry.height} '
                                      f'cells is larger than max_extent_cells = {live.max_extent_cells}')
    held = dense_used_tiles(np.asarray(count) != 0) * TILE_CELLS
    if held > tiles_for(live.max_cells) * TILE_CELLS:
        raise CheckpointMismatchError(f'{path}: the checkpoint\'s evidence lies in tiles of {held} cells, more than '
                                      f'max_cells = {live.max_cells}')
    layers = live.grid.state_layers
    if state.shape[0] < layers and min(live.grid._ONES, default=0) >= state.shape[0]:
        # a checkpoint from before the rule kept pending products (dempster_shafer's layers 3-5):
        # its sums are whole, so the products it lacks are 1
        state = np.concatenate([state, np.ones((layers - state.shape[0], *state.shape[1:]))])
    if state.shape != (layers, *geometry.shape) or count.shape != geometry.shape:
        raise CheckpointError(f'{path}: not a readable checkpoint (its arrays do not match its grid: state '
                              f'{state.shape}, count {count.shape} for {geometry.width} x {geometry.height} cells)')
    return geometry, state


def load_checkpoint(live: LiveMapper, path: Path) -> int:
    """Restore evidence and counters saved by :func:`save_checkpoint` into a fresh mapper of the
    same rule; returns the number of fused readings restored. CheckpointError (a ValueError) if
    it cannot be read, CheckpointMismatchError (a ValueError) if it is of another rule or grid."""
    meta, state, count, visits = _read(path)
    geometry, state = _check_fits(live, meta, state, count, path)
    if geometry != live.geometry:
        live.grid.move(geometry)          # a fresh mapper: its grid is empty
    live.grid.load(state, count, visits)
    c = meta['counters']
    for key in _PER_TOPIC:
        getattr(live.counters, key).update(c.get(key, {}))
    for key in _TOTALS:
        setattr(live.counters, key, getattr(live.counters, key) + c.get(key, 0))
    restored = sum(c['fused'].values())
    live.kept.forgotten += restored            # fused, but not kept for re-fusion
    live.version += 1
    return restored


def _utc_stamp() -> str:
    return time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())


def move_aside(path: Path, why: str) -> Path:
    """Rename ``path`` to ``<name>.<why>-<UTC time>`` beside it (``-1``, ``-2``... if taken)."""
    base = path.with_name(f'{path.name}.{why}-{_utc_stamp()}')
    target, n = base, 0
    while target.exists() or target.is_symlink():
        n += 1
        target = base.with_name(f'{base.name}-{n}')
    os.rename(path, target)
    return target


def remove_temporaries(path: Path) -> tuple[int, int]:
    """Remove the temporary files an interrupted atomic write of ``path`` left beside it (as
    sonar_fusion_common.mapio.replacing names them); (files, bytes) removed."""
    files, size = 0, 0
    if not path.parent.is_dir():
        return 0, 0
    for tmp in path.parent.glob(f'.{path.name}.*.tmp'):
        try:
            st = tmp.lstat()
            tmp.unlink()
        except OSError:
            continue
        files, size = files + 1, size + st.st_size
    return files, size


def resume_at_start(live: LiveMapper, path: Path, log: Logger, load: bool = True) -> int | None:
    """At a node's start: remove the temporary files of an interrupted write of ``path`` (one
    line), then with ``load`` restore ``path`` if it exists. A checkpoint that cannot be read, or
    of another rule or grid, is moved aside with one ERROR line and the mapper stays empty.
    Returns the readings restored, or None if nothing was."""
    files, size = remove_temporaries(path)
    if files:
        log.warning(f'removed {files} temporary file(s) of an interrupted checkpoint write ({size / 1e6:.1f} MB) '
                    f'beside {path}')
    if not load or not (path.exists() or path.is_symlink()):
        return None
    try:
        return load_checkpoint(live, path)
    except ValueError as exc:
        why = 'refused' if isinstance(exc, CheckpointMismatchError) else 'corrupt'
        _move_and_log(path, why, str(exc), log)
    return None


def _move_and_log(path: Path, why: str, text: str, log: Logger) -> None:
    try:
        aside = move_aside(path, why)
    except OSError as exc:
        log.error(f'{text}; it cannot be moved aside ({exc.strerror}): starting with an empty map')
        return
    log.error(f'{text}; moved it to {aside.name} (kept, never overwritten): starting with an empty map')
