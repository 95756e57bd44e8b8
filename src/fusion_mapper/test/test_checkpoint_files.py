"""Checkpoint files that cannot be used: damaged ones, others' (rule, resolution), temporaries of
a killed write; and the counters a resume brings back (no phantom pending readings)."""
from __future__ import annotations

import json
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fusion_mapper.checkpoint import (
    CheckpointError,
    CheckpointMismatchError,
    load_checkpoint,
    resume_at_start,
    save_checkpoint,
)
from fusion_mapper.live import LiveMapper
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ring import load_ring

G = GridGeometry(width=64, height=64, resolution=0.1)
FOV = math.radians(30)


class Log:
    """Collects what resume_at_start logs, by level."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(('info', message))

    def warning(self, message: str) -> None:
        self.lines.append(('warning', message))

    def error(self, message: str) -> None:
        self.lines.append(('error', message))


def fresh(rule: str = 'bayes', geometry: GridGeometry = G, **kw) -> LiveMapper:
    return LiveMapper(geometry, load_ring('sim_ring8'), scan_hold_ns=0, rule=rule, **kw)


def busy(rule: str = 'bayes') -> LiveMapper:
    """A mapper whose readings ended every way there is, and some still waiting for their pose."""
    live = fresh(rule)
    live.add_range('/r', 'sonar_0_link', 5, 1.0, FOV, 0.15, 10.0, 0)          # before every pose: stale
    for k in range(10, 20):
        live.add_pose(k, (3.0, 3.0, 0.3 * k))
        for i in range(8):
            live.add_range(f'/r{i % 2}', f'sonar_{i}_link', k, 1.0 + 0.1 * i, FOV, 0.15, 10.0, 0)
    live.add_pose(-2_000_000_000, (0.0, 0.0, 0.0))                              # 2 s out of order
    live.add_range('/r0', 'nowhere', 12, 1.0, FOV, 0.15, 10.0, 0)               # unknown frame
    live.add_range('/r0', 'sonar_0_link', 12, math.nan, FOV, 0.15, 10.0, 0)     # invalid
    live.add_range('/r1', 'sonar_1_link', 12, 0.05, FOV, 0.15, 10.0, 0)         # too close
    live.process(0)
    for i in range(8):                                                          # no pose at or after 50 yet
        live.add_range('/r0', f'sonar_{i}_link', 50, 2.0, FOV, 0.15, 10.0, 0)
    live.process(0)
    return live


def test_a_resume_brings_back_every_counter_and_no_phantom_pending_readings(tmp_path):
    live = busy()
    before = live.counters.summary()
    assert before['pending'] == 8 and before['fused'] == 80
    assert all(before[k] for k in ('too_close', 'dropped_stale_pose', 'dropped_unknown_frame', 'dropped_invalid',
                                   'dropped_out_of_order_pose', 'poses'))
    back = fresh()
    assert load_checkpoint(back, save_checkpoint(live, tmp_path / 'm.checkpoint.npz')) == 80
    after = back.counters.summary()
    assert after['pending'] == 0 and after['handled'] == after['received'] == before['handled']
    assert {k: v for k, v in after.items() if k not in ('received', 'pending')} == \
        {k: v for k, v in before.items() if k not in ('received', 'pending')}
    assert back.counters.received == {'/r': 1, '/r0': 42, '/r1': 41}                     # the 8 pending went
    assert back.counters.dropped_by_topic == live.counters.dropped_by_topic
    assert np.array_equal(back.occupancy(), live.occupancy())


def damaged_copies(good: bytes, tmp_path: Path) -> dict[str, Path]:
    """The issue's damaged checkpoints, and some more, as files."""
    with zipfile.ZipFile(tmp_path / 'good.npz') as z, np.load(tmp_path / 'good.npz') as data:
        meta = json.loads(bytes(data['meta']).decode())
        arrays = {k: data[k] for k in data.files}
        # each member's .npy header length (a damage np.load alone does not see): its local header, 30 bytes
        # with the lengths of name and extra field at 26 and 28, then the name and the field, then b'\x93NUMPY', 1, 0
        header_bytes = [i.header_offset + 30 + int.from_bytes(good[i.header_offset + 26:i.header_offset + 28], 'little')
                        + int.from_bytes(good[i.header_offset + 28:i.header_offset + 30], 'little') + 8
                        for i in z.infolist()]
    cases: dict[str, bytes | dict] = {'half': good[:len(good) // 2], 'hundred_bytes': good[:100], 'empty': b''}
    for n, pos in enumerate([len(good) // 2, len(good) - 30, *header_bytes]):   # data, directory, npy header lengths
        cases[f'flipped_{n}'] = good[:pos] + bytes([good[pos] ^ 0x10]) + good[pos + 1:]
    for key in ('rule', 'counters', 'geometry'):
        cases[f'no_{key}'] = {**arrays, 'meta': {k: v for k, v in meta.items() if k != key}}
    cases['meta_list'] = {**arrays, 'meta': [meta]}
    cases['meta_not_json'] = {**arrays, 'meta': b'{"version": 1, '}
    cases['counters_not_counts'] = {**arrays, 'meta': {**meta, 'counters': {**meta['counters'], 'received': [1]}}}
    cases['nan_origin'] = {**arrays, 'meta': {**meta, 'geometry': [64, 64, 0.1, math.nan, 0.0]}}
    cases['state_wrong_shape'] = {**arrays, 'state': arrays['state'][:, :10]}
    cases['count_wrong_shape'] = {**arrays, 'count': arrays['count'][:10]}
    cases['state_of_ints'] = {**arrays, 'state': arrays['state'].astype(np.int64)}
    cases['no_state'] = {k: v for k, v in arrays.items() if k != 'state'}
    paths = {}
    for name, content in cases.items():
        path = tmp_path / name / 'map.checkpoint.npz'
        path.parent.mkdir()
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            m = content.get('meta')
            if not isinstance(m, np.ndarray):
                m = np.frombuffer(m if isinstance(m, bytes) else json.dumps(m).encode(), dtype=np.uint8)
            np.savez(path, **{**content, 'meta': m} if 'meta' in content else content)
        paths[name] = path
    return paths


def test_damaged_checkpoints_are_moved_aside_and_the_mapper_starts_empty(tmp_path):
    live = busy()
    good = save_checkpoint(live, tmp_path / 'good.npz').read_bytes()
    (tmp_path / 'directory' / 'map.checkpoint.npz').mkdir(parents=True)       # not even a file
    paths = damaged_copies(good, tmp_path) | {'directory': tmp_path / 'directory' / 'map.checkpoint.npz'}
    assert len(paths) == 21                    # one flipped header per member: meta, state, count, visits
    for name, path in paths.items():
        with pytest.raises(CheckpointError, match='not a readable checkpoint'):
            load_checkpoint(fresh(), path)
        back, log = fresh(), Log()
        assert resume_at_start(back, path, log) is None, name
        assert len(log.lines) == 1 and log.lines[0][0] == 'error', (name, log.lines)
        moved = [p.name for p in path.parent.iterdir()]
        assert len(moved) == 1 and re.fullmatch(r'map\.checkpoint\.npz\.corrupt-\d{8}T\d{6}Z', moved[0]), moved
        assert moved[0] in log.lines[0][1] and str(path) in log.lines[0][1] and '\n' not in log.lines[0][1]
        assert back.counters.summary()['received'] == 0 and (back.occupancy() == -1).all()
    # bytes all over the file flipped: refused, never a map or counters other than the saved ones
    path = tmp_path / 'flips.npz'
    for pos in range(7, len(good), len(good) // 150):
        path.write_bytes(good[:pos] + bytes([good[pos] ^ 0x04]) + good[pos + 1:])
        back = fresh()
        try:
            load_checkpoint(back, path)
        except CheckpointError:
            continue
        assert np.array_equal(back.occupancy(), live.occupancy()), pos
        assert back.counters.summary()['handled'] == live.counters.summary()['handled'], pos


def test_checkpoints_of_another_rule_or_resolution_are_refused_and_kept(tmp_path):
    path = save_checkpoint(busy(), tmp_path / 'map.checkpoint.npz')
    with pytest.raises(CheckpointMismatchError, match='rule bayes .* fuzzy_max'):
        load_checkpoint(fresh('fuzzy_max'), path)
    fine = fresh(geometry=GridGeometry(width=64, height=64, resolution=0.05))
    with pytest.raises(CheckpointMismatchError, match='cells of 0.1 m, this mapper\'s of 0.05 m'):
        load_checkpoint(fine, path)
    with pytest.raises(CheckpointMismatchError, match='fixed grid'):
        load_checkpoint(fresh(geometry=GridGeometry(width=100, height=64, resolution=0.1), extent='fixed'), path)
    with pytest.raises(CheckpointMismatchError, match='evidence lies in tiles of .* cells, more than max_cells = 1000'):
        load_checkpoint(fresh(geometry=GridGeometry(width=10, height=10, resolution=0.1), max_cells=1000), path)
    with pytest.raises(CheckpointMismatchError, match='larger than max_extent_cells = 1000'):
        load_checkpoint(fresh(geometry=GridGeometry(width=10, height=10, resolution=0.1), max_extent_cells=1000),
                        path)
    log = Log()
    assert resume_at_start(fine, path, log) is None and not path.exists()
    moved = [p for p in tmp_path.iterdir()]
    assert len(moved) == 1 and moved[0].name.startswith('map.checkpoint.npz.refused-')
    level, line = log.lines[0]
    assert len(log.lines) == 1 and level == 'error' and '0.1 m' in line and '0.05 m' in line and moved[0].name in line
    assert load_checkpoint(fresh(), moved[0]) == 80                            # kept whole: resumable by hand


def test_temporaries_of_an_interrupted_write_are_removed_at_the_next_start(tmp_path):
    path = save_checkpoint(busy(), tmp_path / 'map.checkpoint.npz')
    for suffix in ('a1b2c3', 'x_y9z8'):
        (tmp_path / f'.map.checkpoint.npz.{suffix}.tmp').write_bytes(b'\0' * 1000)
    others = [tmp_path / '.other.checkpoint.npz.a1b2c3.tmp', tmp_path / 'map.yaml', tmp_path / '.map.yaml.abc.tmp']
    for other in others:
        other.write_text('not ours')
    back, log = fresh(), Log()
    assert resume_at_start(back, path, log) == 80
    assert len(log.lines) == 1 and log.lines[0][0] == 'warning' and '2 temporary file(s)' in log.lines[0][1]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, *(o.name for o in others)])
    log = Log()
    assert resume_at_start(fresh(), path, log, load=False) is None and log.lines == []   # nothing left to remove
