"""Sensor mounts and robot poses from TF, where tf2_ros exists (a full ROS 2 install).

tf2 is not on PyPI, so here the mapper reads mounts from the ring YAML and poses from a pose
topic; on a full install ``use_tf`` makes it ask TF first and fall back to those. The lookups
go through any object with tf2_ros.Buffer's ``lookup_transform(target, source, time)``.
"""
from __future__ import annotations

from sonar_fusion_common.geometry import quaternion_to_yaw
from sonar_fusion_common.ring import Mount


def tf2_available() -> bool:
    """True where tf2_ros can be imported."""
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        return False
    return True


def _xy_yaw(transform) -> tuple[float, float, float]:
    t = transform.transform
    q = t.rotation
    return float(t.translation.x), float(t.translation.y), quaternion_to_yaw(q.x, q.y, q.z, q.w)


class TfSource:
    """Mounts (base -> sensor frame) and poses (map/odom -> base at a stamp) from a TF buffer."""

    def __init__(self, buffer, base_frame: str = 'base_link', map_frame: str = 'odom'):
        self.buffer = buffer
        self.base_frame = base_frame
        self.map_frame = map_frame

    def mount(self, frame_id: str) -> Mount | None:
        """The sensor's mount from the latest transform, or None if TF does not know it."""
        from rclpy.time import Time
        try:
            x, y, yaw = _xy_yaw(self.buffer.lookup_transform(self.base_frame, frame_id, Time()))
        except Exception:  # tf2's LookupException, ExtrapolationException, ...: fall back to the YAML
            return None
        return Mount(x, y, yaw)

    def pose(self, stamp) -> tuple[float, float, float] | None:
        """The robot's pose at ``stamp`` (a builtin_interfaces/Time), or None if TF has none."""
        from rclpy.time import Time
        try:
            return _xy_yaw(self.buffer.lookup_transform(self.map_frame, self.base_frame, Time.from_msg(stamp)))
        except Exception:
            return None


def make_tf_source(node, base_frame: str, map_frame: str) -> TfSource | None:
    """A TfSource listening on /tf and /tf_static, or None where tf2_ros is missing."""
    if not tf2_available():
        return None
    import tf2_ros
    buffer = tf2_ros.Buffer()
    node._tf_listener = tf2_ros.TransformListener(buffer, node)
    return TfSource(buffer, base_frame, map_frame)
