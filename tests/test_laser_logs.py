"""Laser logs shaped like real corrected ones (bench/laser_logs.py, small versions): sparse scans,
no returns as +inf, poses at every scan's stamp. The walls are kept, the occupied cells lie at end
points, the path is free, and the map grows no more than laser_max_range beyond the drive."""
from __future__ import annotations

import sys

import pytest
from ros_harness import ROOT

from fusion_mapper.bag_to_map import replay

sys.path.insert(0, str(ROOT / 'bench'))
import laser_metrics as metrics  # noqa: E402
from laser_logs import ensure_log  # noqa: E402


@pytest.fixture(scope='module')
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp('laser_logs')
    return {shape: ensure_log(shape, out / shape, scale=scale)
            for shape, scale in (('building', 0.25), ('campus', 0.06))}


@pytest.mark.parametrize('shape,walls', [('building', 0.85), ('campus', 0.65)])
def test_walls_kept_precise_path_free_and_the_map_bounded(logs, shape, walls):
    bag, log = logs[shape]
    assert log.no_return > 0.01 and log.beams > 5000
    for rule in ('bayes', 'dempster_shafer'):
        live = replay(bag, scan_topics=['/scan'], range_topics=[], rule=rule)
        c = live.counters.summary()
        assert c['fused'] == c['received'] == log.beams, c
        g = live.geometry
        s = metrics.score(live.occupancy(), g, log.sensor_poses, log.angles, log.ranges, log.odom_poses[:, :2])
        assert s.walls_kept >= walls and s.precision >= 0.85 and s.path_free == 1.0, (shape, rule, s)
        # at most laser_max_range (30 m) and a growth chunk (6.4 m) beyond the drive, each side
        span = log.odom_poses[:, :2].max(axis=0) - log.odom_poses[:, :2].min(axis=0)
        assert g.width * g.resolution <= span[0] + 2 * (30 + 6.4) + 1 and \
            g.height * g.resolution <= span[1] + 2 * (30 + 6.4) + 1, (g, span)


def test_a_laser_beam_weighs_a_quarter_of_a_reading_in_a_batch_and_the_map_is_the_same(tmp_path):
    """100 scans of 751 beams: 18,775 readings' weight, one batch at the default size (the whole log
    at once, as a sparse log's scans come), and the same map, bitwise, as batches of 1,000. With the
    800 sonar readings too, each batch fuses its sonar first: the sums' order, and so their last
    bits, follow the batches, the map does not."""
    import numpy as np

    from fusion_mapper.bag_feed import BATCH, BEAMS_PER_READING
    from sonar_sim.bag_record import main as record_bag
    assert BEAMS_PER_READING == 4 and BATCH == 65536
    bag = tmp_path / 'laser_bag'
    assert record_bag(['--points', '100', '--laser', '--out', str(bag)]) == 0
    calls: list[int] = []
    whole = replay(bag, scan_topics=['/scan'], range_topics=[''], on_batch=lambda intake, t: calls.append(t))
    assert len(calls) == 1                        # 75,100 beams: one batch, closed at the end
    pieces = replay(bag, scan_topics=['/scan'], range_topics=[''], batch=1000)
    assert np.array_equal(whole.grid._state, pieces.grid._state)
    assert whole.counters.summary()['fused'] == pieces.counters.summary()['fused'] > 70_000
    both, both_pieces = (replay(bag, scan_topics=['/scan'], batch=size) for size in (BATCH, 1000))
    assert np.array_equal(both.occupancy(), both_pieces.occupancy())
    assert np.allclose(both.grid._state, both_pieces.grid._state, rtol=1e-12, atol=1e-12)
