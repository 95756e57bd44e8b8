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
