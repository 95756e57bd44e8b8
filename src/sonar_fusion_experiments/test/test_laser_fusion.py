"""Laser scans: beams fused by the same rules (as rays by default), offline and through the live mapper."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_mapper.grids import make_grid
from fusion_mapper.laser import laser_model, scan_readings
from fusion_mapper.live import LiveMapper
from fusion_mapper.rules import RULES
from sonar_fusion_common.geometry import GridGeometry, compose
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.ring import load_ring, parse_ring
from sonar_fusion_common.world import World, load_world
from sonar_fusion_experiments.pipeline import fuse_readings
from sonar_sim.laser import Laser, measure_laser
from sonar_sim.simulate import simulate

G = GridGeometry(width=100, height=100, resolution=0.1)


def box_world() -> World:
    occ = np.zeros(G.shape, dtype=bool)
    occ[:2] = occ[-2:] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[40:60, 70:72] = True                            # a wall 2 m in front of (5, 5)
    return World('box', G, occ, np.ones_like(occ))


def laser_ring():
    return parse_ring({'lasers': [{'frame_id': 'laser_link', 'x': 0.0, 'y': 0.0, 'yaw': 0.0}]}, 'test')


def test_the_simulated_scanner_traces_exact_axes_with_rep117_infinities():
    world = box_world()
    laser = Laser(x=0.0, range_std=0.0, angle_min=-0.1, angle_max=0.1, angle_increment=0.1)
    ranges = measure_laser(world, laser, np.array([[5.0, 5.05, 0.0]]), np.random.default_rng(0))
    assert laser.beams == 3 and ranges.shape == (1, 3) and ranges.dtype == np.float32
    assert ranges[0, 1] == pytest.approx(2.0, abs=1e-6)                 # to the wall's face at x = 7.0
    assert ranges[0, 0] == pytest.approx(2.0 / math.cos(0.1), abs=1e-5)
    far = measure_laser(world, Laser(x=0.0, range_std=0.0, range_max=1.0), np.array([[5.0, 5.05, 0.0]]),
                        np.random.default_rng(0))
    assert np.isposinf(far).all()                                       # nothing within 1 m: +inf
    assert Laser().beams == 751
    with pytest.raises(ValueError, match='angle_increment'):
        Laser(angle_increment=0.0)


def test_a_scan_with_nan_inf_too_close_and_a_clockwise_increment_maps_as_rep117_says():
    ring = laser_ring()
    maps = []
    for angle_min, inc, ranges in ((0.5, -0.25, [2.0, math.nan, math.inf, 0.01, -math.inf]),
                                   (-0.5, 0.25, [-math.inf, 0.01, math.inf, math.nan, 2.0])):
        live = LiveMapper(G, ring, rule='bayes', extent='fixed', pose_timeout_ns=None)
        live.add_pose(1_000, (5.0, 5.0, 0.0))
        assert live.add_scan('scan', 'laser_link', 1_000, angle_min, inc, np.array(ranges), 0.02, 5.6, 0) is None
        live.process(0, flush=True)
        c = live.counters.summary()
        assert (c['received'], c['fused'], c['dropped_invalid'], c['too_close']) == (5, 2, 1, 2), c
        assert c['handled'] == 5 and c['pending'] == 0
        maps.append(live.grid.map())
        seen = live.grid.seen()
        r, col = G.world_to_cell(5.0 + 2.0 * math.cos(0.5), 5.0 + 2.0 * math.sin(0.5))
        assert maps[-1][r, col] > 0.5                                   # the echo at 2 m, bearing +0.5 rad
        r, col = G.world_to_cell(7.0, 5.05)
        assert maps[-1][r, col] < 0.5                                   # +inf at bearing 0 clears
        r, col = G.world_to_cell(5.0 + 2.0 * math.cos(0.25), 5.0 + 2.0 * math.sin(0.25))
        assert not seen[r, col]                                         # NaN beam: nothing
        r, col = G.world_to_cell(5.0 + 1.0 * math.cos(-0.25), 5.0 + 1.0 * math.sin(-0.25))
        assert not seen[r, col]                                         # too close: nothing
    np.testing.assert_allclose(maps[0], maps[1], rtol=0, atol=1e-12)   # clockwise or not, one map


def test_an_unknown_scanner_is_counted_and_named():
    live = LiveMapper(G, laser_ring(), pose_timeout_ns=None)
    assert live.add_scan('scan', 'lidar_front', 0, -1.0, 0.01, np.ones(201), 0.02, 5.6, 0) == 'unknown_frame'
    assert live.counters.dropped['unknown_frame'] == 201 and live.unknown_frames == {'lidar_front'}
    assert live.add_scan('scan', 'laser_link', 0, -1.0, 0.0, np.ones(201), 0.02, 5.6, 0) == 'invalid'
    assert live.counters.summary()['handled'] == 402


def test_live_scans_give_the_offline_map_bitwise_with_a_stride():
    world = load_world('lab')
    laser = Laser()
    poses = simulate(world, num_points=60, seed=3).poses
    ranges = measure_laser(world, laser, poses, np.random.default_rng(5))
    sensor = compose(poses, laser.mount)[:, 0]
    offline = scan_readings(sensor, laser.angle_min, laser.angle_increment, ranges, laser.range_min,
                            laser.range_max, stride=3)
    want = fuse_readings(None, world, ('bayes', 'dempster_shafer'), laser=offline)
    ring = load_ring('sim_ring8')
    for rule in ('bayes', 'dempster_shafer'):
        live = LiveMapper(world.geometry, ring, rule=rule, extent='fixed', pose_timeout_ns=None, beam_stride=3)
        for k, (pose, scan) in enumerate(zip(poses, ranges, strict=True)):
            stamp = 1_000_000 * (k + 1)
            live.add_pose(stamp, tuple(pose))
            live.add_scan('scan', 'laser_link', stamp, laser.angle_min, laser.angle_increment, scan,
                          laser.range_min, laser.range_max, 0)
            if k % 7 == 0:
                live.process(0)
        live.process(0, flush=True)
        c = live.counters.summary()
        assert c['received'] == len(offline) == 60 * 251 and c['handled'] == c['received']
        np.testing.assert_array_equal(live.grid.map(), want[rule].map)
        # a rule change re-fuses the kept laser beams with the laser's model
        live.start_rule('fuzzy_max', 4.0)
        live.refuse_step()
        np.testing.assert_array_equal(live.grid.map(), fuse_readings(None, world, ('fuzzy_max',),
                                                                      laser=offline)['fuzzy_max'].map)


@pytest.mark.parametrize('rule', RULES)
def test_sonar_and_laser_in_one_grid_commute(rule):
    world = load_world('lab')
    scans = simulate(world, num_points=40, seed=2)
    sonar = Readings.from_scans(scans)
    laser = Laser()
    ranges = measure_laser(world, laser, scans.poses, np.random.default_rng(1))
    beams = scan_readings(compose(scans.poses, laser.mount)[:, 0], laser.angle_min, laser.angle_increment, ranges,
                          laser.range_min, laser.range_max, stride=4)
    a = make_grid(rule, world.geometry)
    a.fuse(sonar)
    a.fuse(beams, laser_model(), neighbour_safe=False)
    b = make_grid(rule, world.geometry)
    b.fuse(beams, laser_model(), neighbour_safe=False)
    b.fuse(sonar)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.map(), b.map(), rtol=0, atol=1e-12)
    alone = make_grid(rule, world.geometry)
    alone.fuse(sonar)
    assert not np.array_equal(alone.map(), a.map())                  # the laser changed the map


def test_ring_yaml_lasers_are_apart_from_the_sonars():
    ring = load_ring('sim_ring8')
    assert list(ring.lasers) == ['laser_link'] and 'laser_link' not in ring.mounts and len(ring.mounts) == 8
    with pytest.raises(ValueError, match='both a sensor and a laser'):
        parse_ring({'sensors': [{'frame_id': 'a', 'x': 0, 'y': 0, 'yaw': 0}],
                    'lasers': [{'frame_id': 'a', 'x': 0, 'y': 0, 'yaw': 0}]}, 'test')
