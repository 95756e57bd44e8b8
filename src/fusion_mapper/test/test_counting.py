"""What the live mapper counts and keeps: transport gaps, bounded memory for re-fusion."""
from __future__ import annotations

import math

import numpy as np

from fusion_mapper.gaps import GapCounter
from fusion_mapper.live import LiveMapper
from fusion_mapper.sensor_ring import load_ring
from sonar_sim.geometry import GridGeometry

G = GridGeometry(width=100, height=100, resolution=0.1)


def test_gaps_in_a_steady_stream_are_counted_per_topic():
    gaps = GapCounter()
    period = 50_000_000                               # 20 Hz
    stamps = [k * period for k in range(40) if k not in (10, 20, 21, 22)]
    jitter = np.random.default_rng(0).integers(-2_000_000, 2_000_000, len(stamps))
    for s, j in zip(stamps, jitter, strict=True):
        gaps.note('/a', int(s + j))
    for k in range(40):
        gaps.note('/b', k * period)
    gaps.note('/b', 39 * period)                      # a duplicate is not a gap
    gaps.note('/b', 30 * period)                      # nor is a late one
    assert gaps.missing == {'/a': 4, '/b': 0} and gaps.total == 4


def test_readings_kept_for_refusion_are_bounded():
    live = LiveMapper(G, load_ring('sim_ring8'), scan_hold_ns=0, max_kept_readings=50)
    for k in range(20):
        live.add_pose(k, (5.0, 5.0, 0.1 * k))
        for i in range(8):
            live.add_range('/r', f'sonar_{i}_link', k, 1.5, math.radians(30), 0.15, 10.0, 0)
        live.process(0)
    assert live.counters.summary()['fused'] == 160
    assert live.kept_readings <= 50 and live.forgotten_readings == 160 - live.kept_readings
    before = live.occupancy()
    missing = live.set_rule('dempster_shafer', 4.0)
    assert missing == live.forgotten_readings > 0
    assert (live.occupancy() >= 0).sum() < (before >= 0).sum()      # only what was kept is in the new map
