"""What a viewer gets from the mapper: the newest scan's cones as a MarkerArray on ~/cones."""
from __future__ import annotations

import math

import numpy as np
import pytest
from visualization_msgs.msg import Marker, MarkerArray

pytestmark = pytest.mark.nodes


def test_the_mapper_publishes_the_newest_scans_cones(ros):
    procs, client = ros
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 200, 'rate': 50.0, 'wait_for_subscribers': 1})
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'sensor_qos': 'reliable', 'publish_rate': 5.0},
                ros_args=('-r', '__node:=mapper'))
    got: list[MarkerArray] = []
    client.node.create_subscription(MarkerArray, '/mapper/cones', got.append, 5)

    def cones():
        return [m for a in got for m in a.markers if m.ns == 'sonar' and m.type == Marker.LINE_STRIP]
    procs.wait_ready(client)
    client.spin_until(lambda: len(cones()) >= 8, 60, lambda: 'eight sonar cones\n' + procs.logs())
    array = next(a for a in got if sum(m.type == Marker.LINE_STRIP for m in a.markers) == 8)
    assert array.markers[0].action == Marker.DELETEALL            # the previous scan's cones go
    strips = [m for m in array.markers if m.type == Marker.LINE_STRIP]
    assert {m.header.frame_id for m in strips} == {'odom'} and sorted(m.id for m in strips) == list(range(8))
    apex = np.array([[m.points[0].x, m.points[0].y] for m in strips])
    centre = apex.mean(axis=0)
    assert np.allclose(np.hypot(*(apex - centre).T), 0.25, atol=0.02)      # the ring's sonars, 0.25 m out
    for m in strips:
        pts = np.array([[p.x, p.y] for p in m.points])
        d = np.hypot(*(pts[1:-1] - pts[0]).T)
        assert np.allclose(d, d[0]) and np.allclose(pts[-1], pts[0])   # apex, an arc at one range, apex
        if d[0] > 0:
            a = np.arctan2(*(pts[[1, -2]] - pts[0])[:, ::-1].T)
            assert math.isclose(abs(math.remainder(a[1] - a[0], 2 * math.pi)), math.radians(30), abs_tol=1e-3)


def test_cones_can_be_switched_off(ros):
    procs, client = ros
    procs.start('fusion_mapper', 'fusion_mapper_node', params={'publish_cones': False},
                ros_args=('-r', '__node:=quiet'))
    procs.wait_ready(client)
    client.spin_until(lambda: client.node.get_publishers_info_by_topic('/map'), 60, 'the mapper')
    assert not client.node.get_publishers_info_by_topic('/quiet/cones')


RVIZ_TYPES = {'rviz_default_plugins/Map': 'nav_msgs/msg/OccupancyGrid',
              'rviz_default_plugins/MarkerArray': 'visualization_msgs/msg/MarkerArray',
              'rviz_default_plugins/Path': 'nav_msgs/msg/Path',
              'rviz_default_plugins/Odometry': 'nav_msgs/msg/Odometry'}


def test_the_rviz_and_foxglove_configs_name_what_the_nodes_publish(ros):
    """Both bundled views (installed with sonar_fusion_experiments) show topics the three nodes, started as
    the launch file starts them, really publish, with the types the displays expect."""
    import json

    import yaml
    from ros_harness import INSTALL, ROOT
    config = ROOT / 'src' / 'sonar_fusion_experiments' / 'config'
    rviz = yaml.safe_load((config / 'sonar_fusion.rviz').read_text())
    displays = {d['Topic']['Value']: RVIZ_TYPES[d['Class']] for d in rviz['Visualization Manager']['Displays']
                if 'Topic' in d}
    assert rviz['Visualization Manager']['Global Options']['Fixed Frame'] == 'odom'
    fox = json.loads((config / 'sonar_fusion.foxglove.json').read_text())
    fox_topics = set(fox['configById']['3D!sonarfusion']['topics'])
    assert fox_topics == set(displays) and fox['layout']['first'] == '3D!sonarfusion'
    for name in ('sonar_fusion.rviz', 'sonar_fusion.foxglove.json'):
        share = INSTALL / 'sonar_fusion_experiments' / 'share' / 'sonar_fusion_experiments'
        assert (share / 'config' / name).exists(), name
    procs, client = ros
    procs.start('sonar_sim', 'sonar_sim_node', params={'num_points': 100, 'wait_for_subscribers': 1})
    procs.start('fusion_mapper', 'fusion_mapper_node')
    procs.start('astar_planner', 'astar_planner_node')

    def graph() -> dict[str, set[str]]:
        return {t: set(ty) for t, ty in client.node.get_topic_names_and_types()}
    procs.wait_ready(client)
    client.spin_until(lambda: all(t in graph() and ty in graph()[t] for t, ty in displays.items()), 60,
                      lambda: f'topics {displays} in the graph {graph()}')


def test_the_readme_picture_is_made_from_the_bundled_bag(tmp_path):
    import runpy

    from PIL import Image
    from ros_harness import ROOT
    script = runpy.run_path(str(ROOT / 'scripts' / 'view_figure.py'))
    out = script['main'](['--out', str(tmp_path / 'views.png')])
    rgb = np.asarray(Image.open(out).convert('RGB')).astype(int)
    assert rgb.shape == (620, 800, 3)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    assert ((g > 120) & (r < 90) & (b < 90)).sum() > 200      # the cones (tab:green)
    assert ((b > 150) & (r < 60) & (g > 90) & (g < 140)).sum() > 200      # the plan (tab:blue)
