"""The mapper's sensors: the ring (sonars by frame_id, lasers apart) as rows and arrays the
queues and kernels index, the YAML's beam overrides, and mounts learnt later (e.g. from TF)."""
from __future__ import annotations

import numpy as np

from sonar_fusion_common.ring import Mount, SensorRing


class Sensors:
    """Rows of the ring's sonars and lasers, their mounts (x, y, yaw arrays) and overrides."""

    def __init__(self, ring: SensorRing):
        self.set_ring(ring)

    def set_ring(self, ring: SensorRing) -> None:
        """Take ``ring`` (its rows in file order)."""
        self.ring = ring
        self._index = ring.index()
        self.mounts = ring.mount_array()
        self.overrides = [(m.fov, m.min_range, m.max_range) for m in ring.mounts.values()]
        self.override_array = np.array([[np.nan if v is None else v for v in o] for o in self.overrides],
                                       dtype=np.float64).reshape(-1, 3)
        self._laser_index = ring.index(lasers=True)
        self.laser_mounts = ring.mount_array(lasers=True)

    def set_mount(self, frame_id: str, mount: Mount) -> None:
        """Add or move a sonar."""
        mounts = dict(self.ring.mounts)
        mounts[frame_id] = mount
        r = self.ring
        self.set_ring(SensorRing(mounts=mounts, robot_radius=r.robot_radius, source=r.source, topics=r.topics,
                                 lasers=r.lasers))

    def set_laser_mount(self, frame_id: str, mount: Mount) -> None:
        """Add or move a laser scanner."""
        lasers = dict(self.ring.lasers)
        lasers[frame_id] = mount
        r = self.ring
        self.set_ring(SensorRing(mounts=r.mounts, robot_radius=r.robot_radius, source=r.source, topics=r.topics,
                                 lasers=lasers))

    def row(self, topic: str, frame_id: str, lasers: bool = False) -> int | None:
        """The sonar's (or laser's) row for a message: by frame_id (with or without a leading
        '/'), else by topic (drivers that leave frame_id empty)."""
        index = self._laser_index if lasers else self._index
        sensor = index.get(frame_id)
        if sensor is None:
            sensor = index.get(frame_id.lstrip('/'))
        if sensor is None and topic in self.ring.topics:
            sensor = index.get(self.ring.topics[topic])
        return sensor

    def laser_row(self, topic: str, frame_id: str) -> int | None:
        """The laser's row for a scan; a frame the ring lists as a sonar is taken as a laser (the
        message type decides)."""
        laser = self.row(topic, frame_id, lasers=True)
        if laser is None:
            sonar = self.row(topic, frame_id)
            if sonar is not None:
                frame, mount = list(self.ring.mounts.items())[sonar]
                self.set_laser_mount(frame, Mount(mount.x, mount.y, mount.yaw))
                laser = self.row(topic, frame_id, lasers=True)
        return laser

    def beams(self, rows: np.ndarray, fov: np.ndarray, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fov, min_range, max_range) of readings of sonar ``rows``, the ring's overrides over the
        messages' values (NaN in an override: the message's)."""
        over = self.override_array[rows]
        return (np.where(np.isnan(over[:, 0]), fov, over[:, 0]), np.where(np.isnan(over[:, 1]), lo, over[:, 1]),
                np.where(np.isnan(over[:, 2]), hi, over[:, 2]))
