"""Checkpoint and resume: a mapper killed with SIGKILL comes back with its evidence; one started on a
corrupt checkpoint moves it aside and maps."""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import Range

from fusion_mapper.checkpoint import load_checkpoint, save_checkpoint
from fusion_mapper.live import LiveMapper
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.ring import load_ring, make_ring
from sonar_fusion_common.ros_messages import (
    MAP_QOS,
    grid_values,
    ns_to_stamp,
    odometry,
    publish_lossless,
    range_message,
    sensor_qos,
)

SCANS = 300


def ten_scans(g: GridGeometry, rule: str = 'bayes') -> LiveMapper:
    """A live mapper that fused ten scans of the ring turning on the spot."""
    live = LiveMapper(g, load_ring('sim_ring8'), scan_hold_ns=0, rule=rule)
    for k in range(10):
        live.add_pose(k, (2.5, 2.5, 0.3 * k))
        for i in range(8):
            live.add_range('/r', f'sonar_{i}_link', k, 1.0 + 0.1 * i, 0.5, 0.15, 10.0, 0)
    live.process(0)
    return live


def test_checkpoint_round_trip_and_refusals(tmp_path):
    g = GridGeometry(width=50, height=50, resolution=0.1)
    live = ten_scans(g)
    path = save_checkpoint(live, tmp_path / 'm.checkpoint.npz')
    back = LiveMapper(g, load_ring('sim_ring8'))
    assert load_checkpoint(back, path) == 80
    assert back.geometry == live.geometry and np.array_equal(back.occupancy(), live.occupancy())
    with pytest.raises(ValueError, match='rule bayes'):
        load_checkpoint(LiveMapper(g, load_ring('sim_ring8'), rule='fuzzy_max'), path)
    (tmp_path / 'junk.npz').write_bytes(b'not a checkpoint')
    with pytest.raises(ValueError, match='not a readable checkpoint'):
        load_checkpoint(back, tmp_path / 'junk.npz')


def test_a_dempster_shafer_checkpoint_of_three_layers_still_loads(tmp_path):
    """Checkpoints written before dempster_shafer kept pending products (3 layers of sums) load
    with products of 1: the same map to rounding."""
    g = GridGeometry(width=50, height=50, resolution=0.1)
    live = ten_scans(g, 'dempster_shafer')
    path = save_checkpoint(live, tmp_path / 'm.checkpoint.npz')
    with np.load(path) as data:
        old = dict(data)
    old['state'] = np.stack(live.grid.log_commonalities())
    np.savez(tmp_path / 'old.npz', **old)
    back = LiveMapper(g, load_ring('sim_ring8'), rule='dempster_shafer')
    assert load_checkpoint(back, tmp_path / 'old.npz') == 80
    assert np.allclose(back.grid.map(), live.grid.map(), atol=1e-12, rtol=0)


@pytest.mark.nodes
def test_a_mapper_killed_with_sigkill_resumes_from_its_checkpoint(ros, tmp_path):
    procs, client = ros
    params = {'sensor_qos': 'reliable', 'publish_rate': 5.0, 'checkpoint_period': 0.5, 'resume': True,
              'save_dir': str(tmp_path / 'maps'), 'range_topics': [f'/sonar/range_{i}' for i in range(8)],
              'odom_topic': '/odom'}
    mapper = procs.start('fusion_mapper', 'fusion_mapper_node', params=params)
    qos = sensor_qos(True)
    pubs = [client.node.create_publisher(Range, f'/sonar/range_{i}', qos) for i in range(8)]
    odom = client.node.create_publisher(Odometry, '/odom', qos)
    counters: dict = {}
    client.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: counters.update(
        {kv.key: kv.value for s in m.status if s.hardware_id == 'fusion_mapper' for kv in s.values}), 10)
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, '/map', maps.append, MAP_QOS)
    procs.wait_ready(client)
    client.spin_until(lambda: all(p.get_subscription_count() for p in [*pubs, odom]), 60, 'the mapper')
    ring = make_ring()
    rng = np.random.default_rng(3)
    for k in range(SCANS):
        stamp = ns_to_stamp(1_000_000_000 + k * 20_000_000)
        publish_lossless(odom, odometry(np.array([rng.uniform(3, 17), rng.uniform(3, 12), rng.uniform(-3, 3)]), stamp))
        for i, pub in enumerate(pubs):
            publish_lossless(pub, range_message(float(rng.uniform(0.5, 4.0)), stamp, ring.frame_ids[i], ring.fov[i],
                                                ring.min_range[i], ring.max_range[i]))
    client.spin_until(lambda: counters.get('handled') == str(SCANS * 8), 60,
                      lambda: f'all fused (counters {counters})\n' + procs.logs())
    checkpoint = tmp_path / 'maps' / 'map.checkpoint.npz'
    probe = LiveMapper(GridGeometry(200, 150, 0.1), load_ring('sim_ring8'))

    restored: list = []

    def checkpointed_all() -> bool:
        try:
            restored.append(load_checkpoint(LiveMapper(GridGeometry(200, 150, 0.1), load_ring('sim_ring8')),
                                            checkpoint))
        except ValueError as exc:
            restored.append(str(exc))
        return restored[-1] == SCANS * 8
    client.spin_until(checkpointed_all, 30, lambda: f'a checkpoint holding every reading (last {restored[-1:]}, '
                      f'counters {counters})\n' + procs.logs())
    load_checkpoint(probe, checkpoint)
    before = probe.occupancy()          # every reading: wait for the map that shows them all
    client.spin_until(lambda: maps and grid_values(maps[-1])[1] == probe.geometry and
                      np.array_equal(grid_values(maps[-1])[0], before), 30, 'the map of every reading')
    os.killpg(mapper.pid, signal.SIGKILL)
    mapper.wait(timeout=30)
    assert not list((tmp_path / 'maps').glob('.*.tmp'))            # no half-written file left behind
    counters.clear()
    maps.clear()
    procs.start('fusion_mapper', 'fusion_mapper_node', params=params)
    procs.wait_ready(client)
    client.spin_until(lambda: counters.get('handled') == str(SCANS * 8), 60,
                      lambda: f'the resumed counters (counters {counters})\n' + procs.logs())
    client.spin_until(lambda: maps and np.array_equal(grid_values(maps[-1])[0], before), 30, 'the resumed map')
    assert 'resumed 2400 fused readings' in procs.logs()


@pytest.mark.nodes
def test_a_mapper_resumed_on_a_corrupt_checkpoint_moves_it_aside_and_maps(ros, tmp_path):
    procs, client = ros
    maps_dir = tmp_path / 'maps'
    good = save_checkpoint(ten_scans(GridGeometry(200, 150, 0.1)), maps_dir / 'map.checkpoint.npz').read_bytes()
    (maps_dir / 'map.checkpoint.npz').write_bytes(good[:len(good) // 2])      # cut short
    for suffix in ('k1l2m3', 'n4o5p6'):                                         # a killed write's leftovers
        (maps_dir / f'.map.checkpoint.npz.{suffix}.tmp').write_bytes(good[:1000])
    params = {'sensor_qos': 'reliable', 'publish_rate': 5.0, 'checkpoint_period': 0.5, 'resume': True,
              'save_dir': str(maps_dir), 'range_topics': [f'/sonar/range_{i}' for i in range(8)],
              'odom_topic': '/odom'}
    mapper = procs.start('fusion_mapper', 'fusion_mapper_node', params=params)
    client.spin_until(lambda: 'ready' in procs.logs() or mapper.poll() is not None, 60,
                      lambda: 'the mapper to start\n' + procs.logs())
    log = procs.logs()
    assert mapper.poll() is None, log
    errors = [line for line in log.splitlines() if '[ERROR]' in line]
    assert len(errors) == 1 and 'not a readable checkpoint' in errors[0] and 'Traceback' not in log, log
    moved = [p.name for p in maps_dir.glob('map.checkpoint.npz.corrupt-*')]
    assert len(moved) == 1 and moved[0] in errors[0] and (maps_dir / moved[0]).read_bytes() == good[:len(good) // 2]
    assert '2 temporary file(s)' in log and not list(maps_dir.glob('.*.tmp')) and 'fused readings from' not in log
    qos = sensor_qos(True)
    pubs = [client.node.create_publisher(Range, f'/sonar/range_{i}', qos) for i in range(8)]
    odom = client.node.create_publisher(Odometry, '/odom', qos)
    counters: dict = {}
    client.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: counters.update(
        {kv.key: kv.value for s in m.status if s.hardware_id == 'fusion_mapper' for kv in s.values}), 10)
    client.spin_until(lambda: all(p.get_subscription_count() for p in [*pubs, odom]), 60, 'the mapper')
    ring = make_ring()
    for k in range(20):
        stamp = ns_to_stamp(1_000_000_000 + k * 20_000_000)
        publish_lossless(odom, odometry(np.array([10.0, 7.0, 0.3 * k]), stamp))
        for i, pub in enumerate(pubs):
            publish_lossless(pub, range_message(2.0, stamp, ring.frame_ids[i], ring.fov[i], ring.min_range[i],
                                                ring.max_range[i]))
    client.spin_until(lambda: counters.get('fused') == '160', 60,
                      lambda: f'the new readings fused (counters {counters})\n' + procs.logs())

    def checkpointed() -> bool:       # the new map's checkpoint, beside the one moved aside
        try:
            return load_checkpoint(LiveMapper(GridGeometry(200, 150, 0.1), load_ring('sim_ring8')),
                                   maps_dir / 'map.checkpoint.npz') == 160
        except ValueError:
            return False
    client.spin_until(checkpointed, 30, lambda: 'a checkpoint of the new map\n' + procs.logs())
    assert mapper.poll() is None
