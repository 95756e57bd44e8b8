"""What the live mapper counts and keeps: transport gaps, bounded memory for re-fusion."""
from __future__ import annotations

import math

import numpy as np

from fusion_mapper.gaps import GapCounter
from fusion_mapper.live import LiveMapper
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ring import load_ring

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
    live.start_rule('dempster_shafer', 4.0)
    live.refuse_step()
    missing = live.switch_missing
    assert missing == live.forgotten_readings > 0
    assert (live.occupancy() >= 0).sum() < (before >= 0).sum()      # only what was kept is in the new map


def scans(live: LiveMapper, first: int, last: int, x0: float = 2.0) -> None:
    """Scans first..last-1 of a robot driving along x, each processed on its own (one batch each)."""
    for k in range(first, last):
        live.add_pose(k, (x0 + 0.05 * k, 5.0, 0.1 * k))
        for i in range(8):
            live.add_range('/r', f'sonar_{i}_link', k, 1.0 + 0.1 * i, math.radians(30), 0.15, 10.0, 0)
        live.process(0)


def test_a_rule_switch_is_re_fused_a_slice_at_a_time_and_equals_an_immediate_one():
    ring = load_ring('sim_ring8')
    now = LiveMapper(G, ring, scan_hold_ns=0)
    scans(now, 0, 40)
    now.start_rule('dempster_shafer', 4.0)
    now.refuse_step()                             # all at once
    scans(now, 40, 60, x0=-3.0)                   # the map grows to the west after the switch
    sliced = LiveMapper(G, ring, scan_hold_ns=0)
    scans(sliced, 0, 40)
    old_map, version = sliced.occupancy(), sliced.version
    sliced.start_rule('dempster_shafer', 4.0)
    assert sliced.changing and sliced.rule == 'bayes'
    assert not sliced.refuse_step(0.0)            # one batch per step: far from done
    assert sliced.rule == 'bayes' and sliced.version == version and np.array_equal(sliced.occupancy(), old_map)
    scans(sliced, 40, 60, x0=-3.0)                # readings keep coming (and growing the map) meanwhile
    steps = 1
    while not sliced.refuse_step(0.0):
        steps += 1
    assert steps > 40 and not sliced.changing and sliced.rule == 'dempster_shafer'
    assert sliced.geometry == now.geometry and now.counters.grown > 0
    assert np.array_equal(sliced.grid._state, now.grid._state) and np.array_equal(sliced.grid.count, now.grid.count)


def test_a_rule_switch_survives_a_reset_and_forgotten_batches():
    ring = load_ring('sim_ring8')
    live = LiveMapper(G, ring, scan_hold_ns=0, max_kept_readings=80)
    scans(live, 0, 20)
    live.start_rule('fuzzy_max', 4.0)
    for _ in range(3):
        live.refuse_step(0.0)
    scans(live, 20, 40)                          # older batches are given up while the switch runs
    while not live.refuse_step(0.0):
        pass
    # it lacks only the batches given up before it got them; those it got before they were
    # given up stay in it, as they stay in the old grid
    all_in = LiveMapper(G, ring, scan_hold_ns=0, rule='fuzzy_max')
    scans(all_in, 0, 40)
    assert 0 < live.switch_missing < live.forgotten_readings
    assert live.grid.stats.fused == all_in.grid.stats.fused - live.switch_missing
    immediate = LiveMapper(G, ring, scan_hold_ns=0, max_kept_readings=80)
    scans(immediate, 0, 40)
    immediate.start_rule('fuzzy_max', 4.0)
    assert immediate.refuse_step() and immediate.switch_missing == immediate.forgotten_readings
    live.start_rule('bayes', 4.0)
    live.refuse_step(0.0)
    live.reset()
    assert live.refuse_step(0.0) and live.rule == 'bayes' and (live.occupancy() == -1).all()
