"""Fixed-layout CDR messages parsed straight from their bytes (no message objects, no ROS import).

Used for the hot paths: the node's raw subscriptions and bag_to_map. Each parser returns None
when the bytes are not the expected little-endian layout; callers then fall back to a full
deserialiser.
"""
from __future__ import annotations

import struct

_RANGE_HEAD = struct.Struct('<iII')
_RANGE_TAIL = struct.Struct('<5f')


def parse_range(raw: bytes | memoryview) -> tuple[int, str, float, float, float, float] | None:
    """(stamp ns, frame_id, field_of_view, min_range, max_range, range) of a little-endian CDR
    sensor_msgs/Range, without building a message object; None if it is not that layout."""
    buf = memoryview(raw)
    if len(buf) < 16 or buf[1] != 0x01:        # encapsulation: CDR little endian
        return None
    sec, nsec, n = _RANGE_HEAD.unpack_from(buf, 4)
    end = 16 + n
    if n == 0 or end + 1 > len(buf):
        return None
    try:
        frame = bytes(buf[16:end - 1]).decode()
    except UnicodeDecodeError:
        return None
    off = 4 + ((end + 1 - 4 + 3) & ~3)        # radiation_type (uint8), then 4-byte alignment
    if off + 20 > len(buf):
        return None
    fov, lo, hi, rng, _ = _RANGE_TAIL.unpack_from(buf, off)
    return sec * 1_000_000_000 + nsec, frame, fov, lo, hi, rng


_U32 = struct.Struct('<I')
_POSE = struct.Struct('<7d')


def parse_pose(raw: bytes | memoryview, child_frame: bool) -> tuple[int, float, float, float, float, float, float] \
        | None:
    """(stamp ns, x, y, qx, qy, qz, qw) of a little-endian CDR nav_msgs/Odometry
    (``child_frame``) or geometry_msgs/PoseWithCovarianceStamped, without building a message
    object; None if it is not that layout."""
    buf = memoryview(raw)
    if len(buf) < 16 or buf[1] != 0x01:
        return None
    sec, nsec, n = _RANGE_HEAD.unpack_from(buf, 4)
    pos = 12 + n                                  # offsets from the end of the encapsulation header
    if child_frame:
        pos = (pos + 3) & ~3
        if pos + 8 > len(buf):
            return None
        pos += 4 + _U32.unpack_from(buf, 4 + pos)[0]
    pos = (pos + 7) & ~7
    if 4 + pos + 56 > len(buf):
        return None
    x, y, _, qx, qy, qz, qw = _POSE.unpack_from(buf, 4 + pos)
    return sec * 1_000_000_000 + nsec, x, y, qx, qy, qz, qw




_GRID_INFO = struct.Struct('<8xfII')


def parse_grid_info(raw: bytes | memoryview) -> tuple[float, int, int, float, float] | None:
    """(resolution as float32, width, height, origin x, origin y) of a little-endian CDR
    nav_msgs/OccupancyGrid's info, without building a message object; None if it is not that
    layout."""
    buf = memoryview(raw)
    if len(buf) < 16 or buf[1] != 0x01:
        return None
    n = _U32.unpack_from(buf, 12)[0]
    pos = (12 + n + 3) & ~3                       # map_load_time, resolution, width, height
    if 4 + pos + _GRID_INFO.size > len(buf):
        return None
    res, width, height = _GRID_INFO.unpack_from(buf, 4 + pos)
    pos = (pos + _GRID_INFO.size + 7) & ~7        # origin: Pose (Point, then Quaternion)
    if 4 + pos + 16 > len(buf):
        return None
    x, y = struct.unpack_from('<2d', buf, 4 + pos)
    return res, width, height, x, y
