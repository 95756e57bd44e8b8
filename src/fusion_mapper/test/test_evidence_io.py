"""Evidence files read back for merging: bag_to_map's .npz and the mapper's checkpoints."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.checkpoint import save_checkpoint
from fusion_mapper.evidence_io import EvidenceFileError, grid_outputs, load_evidence
from fusion_mapper.live import LiveMapper
from fusion_mapper.merge import evidence_of
from fusion_mapper.rules import RULES
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ring import load_ring

G = GridGeometry(width=128, height=128, resolution=0.1, origin_x=-6.4, origin_y=0.0)


def mapped(rule: str) -> LiveMapper:
    live = LiveMapper(G, load_ring('nomad200'), rule=rule, dombi_lambda=2.0)
    for i in range(5):
        live.add_pose(i * 10**8, (0.5 * i, 5.0, 0.3 * i))
        for s in range(16):
            live.add_range(f'/s{s}', f'sonar_{s}', i * 10**8, 1.0 + 0.2 * s, math.radians(30), 0.15, 10.0, 0)
    live.process(10**10, flush=True)
    assert live.grid.count.sum() > 0
    return live


def same(a, b) -> None:
    assert (a.rule, a.geometry, a.dombi_lambda) == (b.rule, b.geometry, b.dombi_lambda)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.count, b.count)
    assert np.array_equal(a.visits, b.visits)


@pytest.mark.parametrize('rule', RULES)
def test_evidence_files_and_checkpoints_read_back_as_the_grid(rule, tmp_path):
    live = mapped(rule)
    want = evidence_of(live.grid)
    _, npz = grid_outputs(live.grid, tmp_path / 'map')
    same(load_evidence(npz), want)
    same(load_evidence(save_checkpoint(live, tmp_path / 'map.checkpoint.npz')), want)


def test_bad_evidence_files_are_named(tmp_path):
    junk = tmp_path / 'junk.npz'
    junk.write_bytes(b'not an npz at all')
    with pytest.raises(EvidenceFileError, match='junk.npz: not a readable evidence file'):
        load_evidence(junk)
    _, npz = grid_outputs(mapped('bayes').grid, tmp_path / 'map')
    with np.load(npz) as data:
        fields = {k: data[k] for k in data.files}
    np.savez(tmp_path / 'short.npz', **{**fields, 'state': fields['state'][:1]})
    with pytest.raises(EvidenceFileError, match='short.npz: a state of 1 layers'):
        load_evidence(tmp_path / 'short.npz')
    np.savez(tmp_path / 'shape.npz', **{**fields, 'count': fields['count'][:5]})
    with pytest.raises(EvidenceFileError, match='shape.npz: arrays do not fit'):
        load_evidence(tmp_path / 'shape.npz')
    np.savez(tmp_path / 'rule.npz', **{**fields, 'rule': 'voting'})
    with pytest.raises(EvidenceFileError, match='unknown rule "voting"'):
        load_evidence(tmp_path / 'rule.npz')


def test_a_layered_member_written_in_one_pass_over_its_bands_reads_back_whole(tmp_path):
    from fusion_mapper.npz_stream import npz_writer, write_layered
    rng = np.random.default_rng(3)
    whole = rng.random((3, 70, 41))
    bands = [whole[:, r0:r0 + 16] for r0 in range(0, 70, 16)]          # the last band is short
    seen = []

    def one_pass():
        for band in bands:
            seen.append(len(band[0]))
            yield band
    (tmp_path / 'out').mkdir()
    with npz_writer(tmp_path / 'out' / 'x.npz', compress=True) as zf:
        write_layered(zf, 'state', whole.shape, np.float64, one_pass(), tmp_path / 'out')
    assert seen == [16, 16, 16, 16, 6]                                   # each band computed once
    with np.load(tmp_path / 'out' / 'x.npz') as data:
        assert np.array_equal(data['state'], whole)
    assert [p.name for p in (tmp_path / 'out').iterdir()] == ['x.npz']  # the layers put aside leave nothing
