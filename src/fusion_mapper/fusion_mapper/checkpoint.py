"""Checkpoints of a live mapper's evidence: written atomically, reloaded after a crash.

A checkpoint holds the rule, the grid's geometry, its evidence state, per-cell counts and
footprint visits, and the counters; it is written to a temporary file, fsynced and renamed onto the target, so a
crash at any moment leaves either the previous checkpoint or the new one, never half of one, and
a symlink at the target is replaced, never followed. The readings kept for re-fusion are not in
it: after a resume, a rule change re-fuses only what came since.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.mapio import replacing

from .live import LiveMapper

VERSION = 1


def save_checkpoint(live: LiveMapper, path: Path) -> Path:
    """Write the mapper's evidence to ``path`` (.npz), atomically."""
    g = live.geometry
    c = live.counters
    meta = {'version': VERSION, 'rule': live.rule, 'dombi_lambda': float(live.grid.lam),
            'geometry': [g.width, g.height, g.resolution, g.origin_x, g.origin_y],
            'counters': {'received': dict(c.received), 'fused': dict(c.fused), 'poses': c.poses,
                         'no_echo': c.no_echo, 'too_close': c.too_close}}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        with tmp.open('wb') as fh:
            np.savez(fh, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), state=live.grid._state,
                     count=live.grid.count, visits=live.grid.visits)
    return path


def load_checkpoint(live: LiveMapper, path: Path) -> int:
    """Restore evidence and counters saved by :func:`save_checkpoint` into a fresh mapper of the
    same rule; returns the number of fused readings restored. ValueError if it does not fit."""
    try:
        with np.load(Path(path)) as data:
            meta = json.loads(bytes(data['meta']).decode())
            state, count = data['state'], data['count']
            visits = data['visits'] if 'visits' in data else np.zeros_like(count)   # footprint visits (newer)
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f'{path}: not a readable checkpoint ({" ".join(str(exc).split())})') from None
    if meta.get('version') != VERSION:
        raise ValueError(f'{path}: checkpoint version {meta.get("version")}, expected {VERSION}')
    if meta['rule'] != live.rule or (live.rule == 'fuzzy_dombi' and meta['dombi_lambda'] != live.grid.lam):
        raise ValueError(f'{path}: the checkpoint is of rule {meta["rule"]} (lambda {meta["dombi_lambda"]:g}); '
                         f'start with that rule to resume, or without resume')
    w, h, res, ox, oy = meta['geometry']
    geometry = GridGeometry(width=int(w), height=int(h), resolution=float(res), origin_x=float(ox),
                            origin_y=float(oy))
    layers = live.grid._state.shape[0]
    if 0 < state.ndim and state.shape[0] < layers and min(live.grid._ONES, default=0) >= state.shape[0]:
        # a checkpoint from before the rule kept pending products (dempster_shafer's layers 3-5):
        # its sums are whole, so the products it lacks are 1
        state = np.concatenate([state, np.ones((layers - state.shape[0], *state.shape[1:]))])
    if state.shape != live.grid._state.shape[:1] + geometry.shape or count.shape != geometry.shape or \
            visits.shape != geometry.shape:
        raise ValueError(f'{path}: the checkpoint\'s arrays do not match its grid')
    if geometry != live.geometry:
        if live.extent == 'fixed':
            raise ValueError(f'{path}: the checkpoint\'s grid {geometry} is not the fixed grid {live.geometry}')
        live.grid.move(geometry)          # a fresh mapper: its grid is empty
    live.grid._state[...] = state
    live.grid.count[...] = count
    live.grid.visits[...] = visits
    c = meta['counters']
    live.counters.received.update(c['received'])
    live.counters.fused.update(c['fused'])
    live.counters.poses += c['poses']
    live.counters.no_echo += c['no_echo']
    live.counters.too_close += c['too_close']
    restored = sum(c['fused'].values())
    live.forgotten_readings += restored        # fused, but not kept for re-fusion
    live.version += 1
    return restored
