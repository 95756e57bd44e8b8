"""Bags of a fleet made from one bag (rosbags): its scans shared out between robots, whole scans
each, optionally under a namespace and with odometry in the robot's own odom frame."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from fusion_mapper.bag_replay import typestore
from sonar_fusion_common.geometry import quaternion_to_yaw, yaw_to_quaternion

ODOM = 'nav_msgs/msg/Odometry'
SCANNED = (ODOM, 'sensor_msgs/msg/Range', 'sensor_msgs/msg/LaserScan')    # shared out by stamp


def scan_owner(stamps: np.ndarray, parts: int, interleaved: bool) -> dict[int, int]:
    """Which robot (0 .. parts-1) gets the scan (the readings of one stamp) at each stamp."""
    unique = np.unique(stamps)
    index = np.arange(len(unique))
    owner = index % parts if interleaved else np.minimum(index * parts // len(unique), parts - 1)
    return dict(zip(unique.tolist(), owner.tolist(), strict=True))


def odom_from_map(pose: tuple[float, float, float], map_from_odom: Sequence[float]) -> tuple[float, float, float]:
    """A map-frame pose in the odom frame whose pose in the map is ``map_from_odom``."""
    tx, ty, tyaw = map_from_odom
    c, s = np.cos(tyaw), np.sin(tyaw)
    dx, dy = pose[0] - tx, pose[1] - ty
    return float(c * dx + s * dy), float(-s * dx + c * dy), float(pose[2] - tyaw)


def split_bag(src: Path, out: Path, parts: int, *, interleaved: bool = False,
              namespaces: Sequence[str] | None = None,
              transforms: Sequence[Sequence[float] | None] | None = None) -> list[Path]:
    """``parts`` MCAP bags under ``out``: robot i gets the scans :func:`scan_owner` gives it (its
    odometry at those stamps too), its topics under ``namespaces[i]`` (e.g. '/robot1'), its
    odometry in an odom frame at ``transforms[i]`` (x, y, yaw) of the map; every bag keeps the
    latched map."""
    store = typestore()
    paths = [out / f'robot{i}' for i in range(parts)]
    spaces = list(namespaces or [''] * parts)
    moves = list(transforms or [None] * parts)
    with AnyReader([src], default_typestore=store) as reader:
        stamps = np.array([t for c, t, _ in reader.messages() if c.msgtype == ODOM])
        owner = scan_owner(stamps, parts, interleaved)
        writers = [Writer(p, version=9, storage_plugin=StoragePlugin.MCAP) for p in paths]
        for w in writers:
            w.open()
        try:
            conns = [{c.id: w.add_connection(spaces[i] + c.topic, c.msgtype, typestore=store,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                      for c in reader.connections} for i, w in enumerate(writers)]
            for c, t, raw in reader.messages():
                robots = [owner[t]] if c.msgtype in SCANNED else range(parts)
                for i in robots:
                    data = raw
                    if c.msgtype == ODOM and moves[i] is not None:
                        data = _moved_odom(store, raw, moves[i])
                    writers[i].write(conns[i][c.id], t, data)
        finally:
            for w in writers:
                w.close()
    return paths


def _moved_odom(store, raw: bytes, map_from_odom: Sequence[float]) -> bytes:
    """An Odometry message's pose re-expressed in the odom frame at ``map_from_odom``."""
    msg = store.deserialize_cdr(raw, ODOM)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    x, y, yaw = odom_from_map((p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)), map_from_odom)
    p.x, p.y = x, y
    q.x, q.y, q.z, q.w = yaw_to_quaternion(yaw)
    return bytes(store.serialize_cdr(msg, ODOM))
