"""A Pioneer 3-DX's ROS 1 bag as RosAria records it, offline (bag_to_map) and live (bag_player into
fusion_mapper_node), with the README's RosAria lines as written: 16-point sonar clouds with the
rear ring's 8 points at (0, 0, 0), /tf, /rosout, a vendor message type, a 20 m corridor drive."""
from __future__ import annotations

import re
import shlex
import subprocess

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid
from robot_logs import trajectory_cells as path_cells
from robot_logs import write_pioneer_bag
from ros_harness import ROOT, executable, mapper_counters

from sonar_fusion_common.extent import window
from sonar_fusion_common.mapio import load_map
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values

README = (ROOT / 'README.md').read_text()


def readme_line(start: str) -> list[str]:
    """The README's command line that starts with ``start`` (its words, as a shell splits them)."""
    lines = [line.strip() for line in README.splitlines() if line.strip().startswith(start)]
    assert lines, f'the README has no line starting with {start!r}'
    return shlex.split(lines[0])


@pytest.fixture(scope='module')
def pioneer(tmp_path_factory):
    return write_pioneer_bag(tmp_path_factory.mktemp('pioneer') / 'pioneer')


def offline(pioneer, out):
    """The README's bag_to_map line for a RosAria bag, run as installed; (counters, map file)."""
    words = readme_line('bag_to_map --bag pioneer.bag')
    words = [str(pioneer.path) if w == 'pioneer.bag' else str(out) if w == 'maps/pioneer' else w for w in words]
    res = subprocess.run([str(executable('fusion_mapper', 'bag_to_map')), *words[1:]], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0 and 'Traceback' not in res.stderr, res.stderr
    fused, received = map(int, re.search(r'(\d+) readings fused of (\d+)', res.stdout).groups())
    dead = int(re.search(r'(\d+) dead cloud points', res.stdout).group(1))
    return {'fused': fused, 'received': received, 'dead_points': dead}, load_map(out.with_suffix('.yaml'))


def check_the_map(values: np.ndarray, geometry, pioneer) -> None:
    """The driven path free, the corridor's walls marked (but at the doorway)."""
    rows, cols = path_cells(geometry, pioneer.trajectory, pioneer.duration)
    assert len(rows) > 300 and (values[rows, cols] == 0).all(), np.unique(values[rows, cols], return_counts=True)
    corridor = pioneer.corridor
    for wall in (corridor.half_width, -corridor.half_width):
        xs = np.array([x for x in np.arange(1.05, 19.0, 0.1) if corridor.is_wall(x, wall)])
        r, c = geometry.world_to_cell(xs, np.full_like(xs, wall + np.sign(wall) * 0.05))
        assert (values[r, c] == 100).mean() >= 0.95, (wall, values[r, c])
    door = np.arange(9.25, 10.8, 0.1)
    r, c = geometry.world_to_cell(door, np.full_like(door, corridor.half_width + 0.05))
    assert (values[r, c] == 0).mean() >= 0.8         # the doorway was seen through: free


def test_bag_to_map_maps_a_rosaria_bag_as_recorded(pioneer, tmp_path):
    counters, saved = offline(pioneer, tmp_path / 'pioneer')
    assert counters == {'received': 16 * pioneer.clouds, 'dead_points': pioneer.dead_points,
                        'fused': 16 * pioneer.clouds - pioneer.dead_points}
    check_the_map(saved.data, saved.geometry, pioneer)


@pytest.mark.nodes
def test_the_same_bag_played_live_gives_the_same_counters_and_map(pioneer, ros, tmp_path):
    procs, client = ros
    expected, saved = offline(pioneer, tmp_path / 'offline')
    words = readme_line('ros2 run fusion_mapper fusion_mapper_node --ros-args -p "pointcloud_topics')
    params = {}
    for i, w in enumerate(words):
        if w == '-p':
            key, value = words[i + 1].split(':=', 1)
            params[key] = value.strip('[]').strip("'").split("','") if value.startswith('[') else value
    params['range_topics'] = ['']
    counters = mapper_counters(client)
    procs.start('fusion_mapper', 'fusion_mapper_node', params={**params, 'publish_rate': 5.0})
    client.spin_until(lambda: 'ready (kernel loaded' in procs.logs(), 120, lambda: 'the mapper\n' + procs.logs())
    player = procs.start('sonar_sim', 'bag_player', '--bag', str(pioneer.path), '--rate', '4', '--wait-for',
                         '/RosAria/sonar,/RosAria/pose', '--linger', '300')
    total = 16 * pioneer.clouds
    client.spin_until(lambda: counters.get('handled') == str(total), 120,
                      lambda: f'every point handled (counters {counters})\n' + procs.logs())
    for key, value in expected.items():
        assert counters[key] == str(value), (key, counters)
    assert counters['dropped_unknown_frame'] == '0' and counters['pending'] == '0'
    maps: list[OccupancyGrid] = []
    client.node.create_subscription(OccupancyGrid, 'map', maps.append, MAP_QOS)

    def live_map():
        values, g = grid_values(maps[-1])
        trinary = np.where(values < 0, -1, np.where(values >= 65, 100, np.where(values <= 25, 0, -1)))
        return window(trinary, g, saved.geometry)
    client.spin_until(lambda: maps and np.array_equal(live_map(), saved.data), 30,
                      lambda: f'the live map to equal bag_to_map\'s ({counters})')
    check_the_map(live_map(), saved.geometry, pioneer)
    log = procs.logs()
    # the player skipped what this installation has no type for, one line each, and went on
    assert 'skipping /RosAria/bumper_state (rosaria/msg/BumperState)' in log
    assert 'skipping /RosAria/parameter_updates (dynamic_reconfigure/msg/Config)' in log
    assert player.poll() is None or player.returncode == 0
