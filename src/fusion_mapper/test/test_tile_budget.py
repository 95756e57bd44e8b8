"""max_cells counts the cells a map holds (its tiles reached), not its box."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.live import LiveMapper
from fusion_mapper.tile_budget import grant, tiles_for
from fusion_mapper.tiles import TILE, TILE_CELLS, used_tiles
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ring import parse_ring

G = GridGeometry(width=128, height=128, resolution=0.1)
RING = parse_ring({'sensors': [{'frame_id': 's0', 'x': 0.1, 'y': 0.0, 'yaw': 0.0},
                               {'frame_id': 's1', 'x': 0.0, 'y': 0.1, 'yaw': math.pi / 2}],
                   'lasers': [{'frame_id': 'laser', 'x': 0.2, 'y': 0.0, 'yaw': 0.0}]})
FOV = math.radians(25)


def drive(live: LiveMapper, corners: list[tuple[float, float]], steps: int = 60, seed: int = 0,
          period_ns: int = 100_000_000, blind_every: int = 0) -> None:
    """Drive through ``corners``: at each step (``period_ns`` apart) a pose, two sonar readings and
    a 181-beam scan with 20 % no returns (every ``blind_every``-th scan all no returns)."""
    rng = np.random.default_rng(seed)
    t = 0
    for (x0, y0), (x1, y1) in zip(corners, corners[1:], strict=False):
        yaw = math.atan2(y1 - y0, x1 - x0)
        for f in np.linspace(0.0, 1.0, steps, endpoint=False):
            t += period_ns
            live.add_pose(t, (x0 + f * (x1 - x0), y0 + f * (y1 - y0), yaw))
            for frame in ('s0', 's1'):
                live.add_range('/sonar', frame, t, float(rng.uniform(0.3, 4.0)), FOV, 0.15, 5.0, t)
            ranges = rng.uniform(0.5, 6.0, 181).astype(np.float32)
            ranges[rng.random(181) < 0.2] = np.inf
            if blind_every and (t // period_ns) % blind_every == 0:
                ranges[:] = np.inf
            live.add_scan('/scan', 'laser', t, -math.pi / 2, math.pi / 180, ranges, 0.05, 6.0, t)
            live.process(t)
    live.process(t + 1, flush=True)


DRIVE = [(1.0, 1.0), (60.0, 1.0), (60.0, 50.0)]


def held_tiles(live: LiveMapper) -> np.ndarray:
    return used_tiles(live.grid._tcount, live.grid._tvisits)


def test_a_box_larger_than_max_cells_holds_all_its_readings_when_its_tiles_fit():
    """The L-shaped drive's box is 704 x 640 cells; the tiles it reaches hold 40 % of them: with
    max_cells between the two every reading is fused, bitwise as with no limit (a limit on the box
    would have clipped them)."""
    free = LiveMapper(G, RING, footprint_radius=0.3)
    drive(free, DRIVE)
    held = len(held_tiles(free)) * TILE_CELLS
    box = free.geometry.width * free.geometry.height
    assert held < box / 2
    limited = LiveMapper(G, RING, footprint_radius=0.3, max_cells=(held + box) // 2)
    drive(limited, DRIVE)
    assert limited.geometry == free.geometry and limited.counters.over_max_cells == 0
    assert not limited.budget_reached and not limited.limit_reached
    assert np.array_equal(limited.grid._state, free.grid._state)
    assert np.array_equal(limited.grid.count, free.grid.count)
    assert np.array_equal(limited.grid.visits, free.grid.visits)


@pytest.mark.parametrize('rule', ['bayes', 'dempster_shafer', 'fuzzy_max'])
def test_max_cells_bounds_the_tiles_written_and_refusals_are_counted(rule):
    free = LiveMapper(G, RING, rule=rule, footprint_radius=0.3)
    drive(free, DRIVE)
    limit = len(held_tiles(free)) * TILE_CELLS // 3
    live = LiveMapper(G, RING, rule=rule, footprint_radius=0.3, max_cells=limit)
    drive(live, DRIVE)
    c = live.counters.summary()
    assert c['received'] == c['handled'] == free.counters.summary()['received']
    assert c['over_max_cells'] > 0 and live.budget_reached
    assert c['fused'] + c['over_max_cells'] == free.counters.summary()['fused']     # the same box: refused, not off
    assert live.geometry == free.geometry
    assert 0 < live.grid.allocated_cells() <= tiles_for(limit) * TILE_CELLS
    # every tile written was granted, and the grant stayed within the budget
    granted = np.flatnonzero(live.growth.budget._held)
    assert set(held_tiles(live).tolist()) <= set(granted.tolist())
    assert len(granted) <= tiles_for(limit)


def test_the_budget_holds_at_utm_coordinates_with_scans_seconds_apart_and_blind_scans():
    """Poses at UTM-like coordinates (x 512,345 m, y -4,100,000 m), a scan every 3 s, every third
    scan all no returns: the same bound, every tile written granted."""
    x0, y0 = 512_345.7, -4_100_000.3
    corners = [(x0 + x, y0 + y) for x, y in DRIVE]
    free = LiveMapper(G, RING, footprint_radius=0.3, pose_timeout_ns=None)
    drive(free, corners, period_ns=3_000_000_000, blind_every=3)
    assert free.geometry.origin_x > 512_000 and free.geometry.origin_y < -4_099_000
    limit = len(held_tiles(free)) * TILE_CELLS // 2
    live = LiveMapper(G, RING, footprint_radius=0.3, pose_timeout_ns=None, max_cells=limit)
    drive(live, corners, period_ns=3_000_000_000, blind_every=3)
    c = live.counters.summary()
    assert c['received'] == c['handled'] and c['over_max_cells'] > 0
    assert c['fused'] + c['over_max_cells'] == free.counters.summary()['fused']
    assert set(held_tiles(live).tolist()) <= set(np.flatnonzero(live.growth.budget._held).tolist())
    assert 0 < live.grid.allocated_cells() <= tiles_for(limit) * TILE_CELLS


def test_a_rule_switch_and_a_reset_keep_the_budget():
    live = LiveMapper(G, RING, max_cells=40 * TILE_CELLS)
    drive(live, DRIVE)
    assert live.budget_reached and live.grid.allocated_cells() <= 40 * TILE_CELLS
    before = live.grid.allocated_cells()
    live.start_rule('dempster_shafer', 4.0)
    while not live.refuse_step():
        pass
    assert live.rule == 'dempster_shafer' and live.grid.allocated_cells() == before
    drive(live, [(60.0, 50.0), (10.0, 50.0)], seed=3)          # new ground: refused, the budget is spent
    assert live.grid.allocated_cells() <= 40 * TILE_CELLS
    live.reset()
    drive(live, [(10.0, 50.0), (0.0, 50.0)], steps=10, seed=4)   # after a reset the budget is free again
    assert 0 < live.grid.allocated_cells() <= 40 * TILE_CELLS


def _oracle_tiles(x0, y0, x1, y1, w, g: GridGeometry) -> set[int]:
    """Tiles holding a cell centre within ``w`` of the segment, by brute force over every cell."""
    rows, cols = np.meshgrid(np.arange(g.height), np.arange(g.width), indexing='ij')
    px, py = g.origin_x + (cols + 0.5) * g.resolution, g.origin_y + (rows + 0.5) * g.resolution
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((px - x0) * dx + (py - y0) * dy) / max(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
    near = np.hypot(px - x0 - t * dx, py - y0 - t * dy) <= w
    tcols = -(-g.width // TILE)
    return set(((rows[near] // TILE) * tcols + cols[near] // TILE).tolist())


def _grant_one(x0, y0, x1, y1, w, g: GridGeometry) -> tuple[bool, set[int]]:
    held = np.zeros(-(-g.height // TILE) * -(-g.width // TILE), dtype=np.bool_)
    admit = np.zeros(1, dtype=np.bool_)
    grant(np.array([x0]), np.array([y0]), np.array([x1]), np.array([y1]), np.array([w]), g.origin_x,
          g.origin_y, g.resolution, g.height, g.width, held, 0, len(held), admit)
    return bool(admit[0]), set(np.flatnonzero(held).tolist())


def test_a_cone_wider_than_the_map_takes_every_tile_and_a_non_finite_one_none():
    g = GridGeometry(width=150, height=110, resolution=0.1, origin_x=-3.0, origin_y=2.0)
    ok, got = _grant_one(0.0, 5.0, 1e6, 5.0, 1e5, g)                 # a 1e5 m wide cone, 1e6 m long: at once
    assert ok and got == set(range(5 * 4))
    assert _grant_one(0.0, 5.0, math.nan, 5.0, 1.0, g) == (False, set())
    assert _grant_one(math.inf, 5.0, 1.0, 5.0, 1.0, g) == (False, set())


def test_the_grant_holds_every_tile_a_capsule_touches():
    g = GridGeometry(width=150, height=110, resolution=0.1, origin_x=-3.0, origin_y=2.0)
    rng = np.random.default_rng(7)
    for k in range(200):
        x0, y0 = rng.uniform(-6, 14), rng.uniform(-1, 15)
        a, far, w = rng.uniform(-math.pi, math.pi), rng.uniform(0, 30), rng.uniform(0, 1.5)
        w = w if k % 20 else 30.0 * w             # some cones wider than 8 tiles: laid as one square
        x1, y1 = x0 + far * math.cos(a), y0 + far * math.sin(a)
        ok, got = _grant_one(x0, y0, x1, y1, w, g)
        want = _oracle_tiles(x0, y0, x1, y1, w, g)
        assert ok and want <= got, (x0, y0, x1, y1, w)
        if w < 8 * TILE * g.resolution:
            # conservative, not wasteful: no tile farther than a tile's side beyond the capsule
            assert got <= _oracle_tiles(x0, y0, x1, y1, w + 1.5 * TILE * g.resolution, g), (x0, y0, x1, y1, w)
