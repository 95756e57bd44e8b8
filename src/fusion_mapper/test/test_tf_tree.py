"""TF without tf2: mounts through chains of static, constant and dynamic edges; poses at a stamp
through two dynamic edges, interpolated (values worked by hand)."""
from __future__ import annotations

import math
from types import SimpleNamespace as Ns

import pytest

from fusion_mapper.tf_tree import TfBuffer, TfPoses, constant_edges


def tf(parent: str, child: str, x: float, y: float, yaw: float, sec: float = 0.0):
    """A TransformStamped-like object (only the fields the buffer reads)."""
    ns = round(sec * 1e9)
    return Ns(header=Ns(frame_id=parent, stamp=Ns(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)),
              child_frame_id=child,
              transform=Ns(translation=Ns(x=x, y=y, z=0.0),
                           rotation=Ns(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))


def test_a_mount_through_a_chain_of_static_and_dynamic_edges():
    b = TfBuffer()
    b.add([tf('base_footprint', 'base_link', 0.0, 0.0, 0.0), tf('/base_link', 'ring', 0.1, 0.0, math.pi / 2)],
          static=True)
    b.add([tf('ring', 'sonar_0', 0.2, 0.0, 0.0, sec=1.0)])        # a dynamic edge: its newest value
    x, y, yaw = b.mount('base_link', 'sonar_0')
    # ring at (0.1, 0) turned 90 degrees: its +x (0.2 m) is base_link's +y
    assert (x, y, yaw) == pytest.approx((0.1, 0.2, math.pi / 2))
    assert b.mount('base_footprint', 'sonar_0')[:2] == pytest.approx((0.1, 0.2))
    assert b.mount('base_link', 'nowhere') is None and b.mount('sonar_0', 'base_link') is None
    b.add([tf('ring', 'sonar_0', 0.3, 0.0, 0.0, sec=2.0)])
    assert b.mount('base_link', 'sonar_0')[:2] == pytest.approx((0.1, 0.3))


def test_poses_through_two_dynamic_edges_interpolated_at_each_stamp():
    b = TfBuffer()
    b.add([tf('base_footprint', 'base_link', 0.0, 0.0, 0.0)], static=True)
    poses = TfPoses(b, 'map', 'base_link')
    assert poses.poses(b.add([tf('map', 'odom', 0.0, 0.0, 0.0, sec=0.0)])) == []   # no odom -> base yet
    out = []
    for k in range(5):                                              # odometry at 10 Hz: x = k * 0.1
        out += poses.poses(b.add([tf('odom', 'base_footprint', 0.1 * k, 0.0, 0.0, sec=0.1 * k)]))
    # map -> odom is held at its newest value (0) beyond its last stamp: poses are the odometry
    assert [p[0] for _, p in out] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert poses.lowest_dynamic() == 'base_footprint'
    # a localiser's correction at 0.4 s: map -> odom (1, 0); at 0.2 s it is interpolated halfway
    b.add([tf('map', 'odom', 1.0, 0.0, 0.0, sec=0.4)])
    assert b.chain('map', 'base_link', 200_000_000)[0] == pytest.approx(0.2 + 0.5)
    (stamp, pose), = poses.poses(b.add([tf('odom', 'base_footprint', 0.5, 0.0, 0.0, sec=0.5)]))
    assert stamp == 500_000_000 and pose[0] == pytest.approx(1.5)


def test_constant_edges_of_a_ros1_bag_are_mounts_but_not_poses():
    msgs = [Ns(transforms=[tf('base_link', 'laser', 0.2, 0.0, 0.0, sec=t), tf('odom', 'base_link', t, 0.0, 0.0, sec=t)])
            for t in (0.0, 0.5, 1.0)]
    edges = constant_edges(msgs)
    assert set(edges) == {'laser'} and edges['laser'][0] == 'base_link'
    b = TfBuffer()
    b.set_constant(edges)
    assert b.mount('base_link', 'laser') == pytest.approx((0.2, 0.0, 0.0))
    # an edge that never changes is still a pose stream for pose_source tf (a parked robot)
    parked = constant_edges([Ns(transforms=[tf('odom', 'base_link', 1.0, 2.0, 0.0, sec=t)]) for t in (0, 1)])
    b.set_constant(parked)
    poses = TfPoses(b, 'odom', 'base_link')
    (stamp, pose), = poses.poses(b.add([tf('odom', 'base_link', 1.0, 2.0, 0.0, sec=3.0)]))
    assert pose[:2] == pytest.approx((1.0, 2.0))


def test_transforms_before_the_static_chain_give_their_poses_once_it_is_complete():
    """Live, /tf can come before the latched /tf_static: no pose is lost."""
    b = TfBuffer()
    poses = TfPoses(b, 'odom', 'base_link')
    early = []
    for k in range(3):
        early += poses.poses(b.add([tf('odom', 'base_footprint', 0.1 * k, 0.0, 0.0, sec=0.1 * k)]))
    assert early == []                                   # base_footprint -> base_link not known yet
    late = poses.poses(b.add([tf('base_footprint', 'base_link', 0.0, 0.0, 0.0)], static=True))
    assert [s for s, _ in late] == [0, 100_000_000, 200_000_000]
    assert [p[0] for _, p in late] == pytest.approx([0.0, 0.1, 0.2])
    nxt = poses.poses(b.add([tf('odom', 'base_footprint', 0.3, 0.0, 0.0, sec=0.3)]))
    assert [s for s, _ in nxt] == [300_000_000]          # each pose given once
