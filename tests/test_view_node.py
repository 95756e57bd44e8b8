"""fusion_mapper_node's own Foxglove view (foxglove_port): a Foxglove WebSocket client gets the map
the node publishes on /map, as a foxglove.Grid, without foxglove_bridge."""
from __future__ import annotations

import asyncio
import json
import socket

import numpy as np
import pytest
from foxglove_client import TIMEOUT, FoxgloveClient, grid_cells
from nav_msgs.msg import OccupancyGrid

pytest.importorskip('foxglove')
pytest.importorskip('websockets')
pytestmark = pytest.mark.nodes

NODE_CHANNELS = {'/map': 'foxglove.Grid', '/cones': 'foxglove.SceneUpdate', '/robot': 'foxglove.PoseInFrame',
                 '/robot/path': 'foxglove.PosesInFrame', '/counters': 'sonar_fusion.Counters'}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def _grids(url: str, until) -> tuple[dict, list[np.ndarray], list[dict]]:
    """Connect, subscribe to every channel; the channels, the /map grids and the counters received
    until ``until(grids, counters)``."""
    async with FoxgloveClient(url, NODE_CHANNELS) as client:
        grids: list[np.ndarray] = []
        counters: list[dict] = []
        while not until(grids, counters):
            topic, payload = await client.receive()
            if topic == '/map':
                frame, cells = grid_cells(payload)
                assert frame == 'odom'
                grids.append(cells)
            elif topic == '/counters':
                counters.append(json.loads(payload))
        return client.channels, grids, counters


def test_the_node_serves_its_map_to_a_foxglove_client(ros):
    procs, client = ros
    port = free_port()
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 300, 'rate': 50.0, 'wait_for_subscribers': 1})
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'sensor_qos': 'reliable', 'foxglove_port': port})
    procs.wait_ready(client)
    assert f'Foxglove view on ws://127.0.0.1:{port}' in procs.logs()
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, '/map', maps.append, 10)

    def all_fused(grids, counters) -> bool:          # the simulator's 2400 readings are all in
        return bool(grids) and bool(counters) and counters[-1]['handled'] == 2400

    channels, grids, counters = asyncio.run(_grids(f'ws://127.0.0.1:{port}', all_fused))
    assert {c['topic']: c['schemaName'] for c in channels.values()} == NODE_CHANNELS
    assert (grids[-1] >= 0).sum() > 1000 and counters[-1]['fused'] > 2000
    # the same map as the node's /map (once the ROS topic has caught up with the last fused reading)
    client.spin_until(lambda: maps and np.array_equal(
        np.array(maps[-1].data, dtype=np.int8).reshape(maps[-1].info.height, maps[-1].info.width), grids[-1]),
        TIMEOUT, lambda: 'the ROS map equal to the view\'s\n' + procs.logs())
