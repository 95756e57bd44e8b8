"""Robot, ring and random sensing: reproducibility, REP-117 ranges, parameter checks."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from sonar_fusion_common.geometry import compose
from sonar_fusion_common.ring import Ring, make_ring
from sonar_fusion_common.world import load_world
from sonar_sim.raytrace import trace
from sonar_sim.simulate import Noise, sample_poses, simulate


def test_default_ring_is_eight_polaroids_on_the_perimeter():
    ring = make_ring()
    assert len(ring) == 8
    assert ring.frame_ids == tuple(f'sonar_{i}_link' for i in range(8))
    assert np.allclose(np.hypot(ring.mounts[:, 0], ring.mounts[:, 1]), 0.25)
    assert np.allclose(np.diff(ring.mounts[:, 2]), math.pi / 4)
    assert np.allclose(ring.fov, math.radians(30)) and np.allclose(ring.min_range, 0.15)
    assert np.allclose(ring.max_range, 10.0)
    assert len(make_ring(16, mount_radius=0.225)) == 16
    back = Ring.from_dict(ring.to_dict())
    assert np.array_equal(back.mounts, ring.mounts) and back.frame_ids == ring.frame_ids


def test_same_seed_same_scans_and_different_seed_differs():
    world = load_world('lab')
    a = simulate(world, num_points=300, seed=7)
    b = simulate(world, num_points=300, seed=7)
    c = simulate(world, num_points=300, seed=8)
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.ranges, b.ranges)
    assert not np.array_equal(a.poses, c.poses)
    assert a.ranges.dtype == np.float32 and a.ranges.shape == (300, 8)


def test_poses_keep_the_robot_clear_of_obstacles():
    world = load_world('hospital')
    poses = sample_poses(world, 2000, np.random.default_rng(1), clearance=0.25)
    # exact check: distance from each pose to the nearest obstacle cell's square >= 0.25 m
    dist = ndimage.distance_transform_edt(world.free) * 0.1
    row, col = world.geometry.world_to_cell(poses[:, 0], poses[:, 1])
    assert world.free[row, col].all()
    assert (dist[row, col] - 0.1 * math.sqrt(2) / 2 >= 0.25).all()
    assert (poses[:, 2] >= -math.pi).all() and (poses[:, 2] < math.pi).all()


def test_noise_free_ranges_are_the_traced_distances():
    world = load_world('lab')
    scans = simulate(world, num_points=200, seed=3, noise=Noise(0.0, 0.0))
    sensors = compose(scans.poses, scans.ring.mounts)
    dist = trace(world.occupied, world.geometry, sensors[..., 0], sensors[..., 1], sensors[..., 2],
                 10.0).reshape(200, 8)
    expect = dist.astype(np.float32)
    expect[dist >= 10.0] = np.inf
    expect[dist < 0.15] = -np.inf
    assert np.array_equal(scans.ranges, expect)


def test_noise_has_the_requested_spread():
    world = load_world('lab')
    clean = simulate(world, num_points=3000, seed=5, noise=Noise(0.0, 0.0)).ranges
    # same seed: same poses; bearing noise 0 keeps the same rays, so the difference is range noise
    noisy = simulate(world, num_points=3000, seed=5, noise=Noise(0.1, 0.0)).ranges
    both = np.isfinite(clean) & np.isfinite(noisy)
    diff = noisy[both] - clean[both]
    assert abs(diff.std() - 0.1) < 0.005 and abs(diff.mean()) < 0.005


def test_bad_parameters_name_the_parameter():
    with pytest.raises(ValueError, match='range_std'):
        Noise(range_std=-0.1)
    with pytest.raises(ValueError, match='bearing_std'):
        Noise(bearing_std=float('nan'))
    with pytest.raises(ValueError, match='count'):
        make_ring(0)
    with pytest.raises(ValueError, match='empty'):
        make_ring(yaws=[])
    with pytest.raises(ValueError, match='num_points'):
        simulate(load_world('lab'), num_points=-1)
