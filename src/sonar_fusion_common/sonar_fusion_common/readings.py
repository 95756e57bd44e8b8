"""Range readings: what a ring measured (``Scans``) and, in the world frame, what the fusion
grids consume (``Readings``)."""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .geometry import compose
from .ring import Ring


@dataclass(frozen=True, eq=False)
class Scans:
    """What the ring measured: ``ranges[i, s]`` (float32, REP-117 infinities) at ``poses[i]``."""

    poses: np.ndarray      # (N, 3) robot x, y, yaw in the world frame
    ranges: np.ndarray     # (N, S) float32 metres; +inf no echo, -inf closer than min_range
    ring: Ring

    def __len__(self) -> int:
        return len(self.poses)

    def sensor_poses(self) -> np.ndarray:
        """(N, S, 3) world pose of every sensor at every sensing instant."""
        return compose(self.poses, self.ring.mounts)



class Kind(enum.IntEnum):
    """What a reading says, following REP-117."""

    ECHO = 0        # an echo at min_range <= r < max_range
    NO_ECHO = 1     # +inf, or r >= max_range: nothing within max_range
    TOO_CLOSE = 2   # -inf, or r < min_range: something closer than min_range
    INVALID = 3     # NaN range, or a non-finite pose / beam geometry


@dataclass(frozen=True, eq=False)
class Readings:
    """A batch of readings: sensor pose (x, y, yaw) in the map frame, range and beam geometry.

    Readings with equal ``scan`` ids were taken at the same instant (one firing of the ring);
    ids never decrease along the batch.
    """

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    range: np.ndarray
    fov: np.ndarray
    min_range: np.ndarray
    max_range: np.ndarray
    scan: np.ndarray

    def __post_init__(self) -> None:
        n = self.x.shape[0]
        for name in ('y', 'yaw', 'range', 'fov', 'min_range', 'max_range', 'scan'):
            if getattr(self, name).shape != (n,):
                raise ValueError(f'readings: {name} must have shape ({n},)')
        if n and np.any(np.diff(self.scan) < 0):
            raise ValueError('readings: scan ids must not decrease')

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @classmethod
    def build(cls, x, y, yaw, range_, fov, min_range, max_range, scan=None) -> Readings:
        """Broadcast and convert the columns to contiguous float64 (scan: int64, default 0..n-1)."""
        cols = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in
                                     (x, y, yaw, range_, fov, min_range, max_range)))
        x, y, yaw, range_, fov, min_range, max_range = (np.ascontiguousarray(c.ravel()) for c in cols)
        n = x.shape[0]
        scan_ids = np.arange(n, dtype=np.int64) if scan is None else \
            np.ascontiguousarray(np.broadcast_to(np.asarray(scan, dtype=np.int64), (n,)))
        return cls(x, y, yaw, range_, fov, min_range, max_range, scan=scan_ids)

    @classmethod
    def from_scans(cls, scans: Scans) -> Readings:
        """All readings of simulated scans, instant by instant, sensor by sensor."""
        poses = scans.sensor_poses()
        n, s = scans.ranges.shape
        ring = scans.ring
        return cls.build(poses[..., 0], poses[..., 1], poses[..., 2], scans.ranges,
                         np.broadcast_to(ring.fov, (n, s)), np.broadcast_to(ring.min_range, (n, s)),
                         np.broadcast_to(ring.max_range, (n, s)), np.repeat(np.arange(n), s))

    @classmethod
    def concatenate(cls, batches: list[Readings]) -> Readings:
        """One batch of several, in order (scan ids made increasing across batches)."""
        if not batches:
            return cls.build([], [], [], [], [], [], [], [])
        scans, base = [], 0
        for b in batches:
            if len(b):
                scans.append(b.scan - b.scan[0] + base)
                base = int(scans[-1][-1]) + 1
        cols = {f: np.concatenate([getattr(b, f) for b in batches]) for f in
                ('x', 'y', 'yaw', 'range', 'fov', 'min_range', 'max_range')}
        return cls(**cols, scan=np.concatenate(scans) if scans else np.zeros(0, dtype=np.int64))

    def subset(self, index: np.ndarray | slice) -> Readings:
        """The readings at ``index`` (a slice or an increasing index array)."""
        return Readings(*(getattr(self, f)[index] for f in
                          ('x', 'y', 'yaw', 'range', 'fov', 'min_range', 'max_range', 'scan')))

    def kinds(self) -> np.ndarray:
        """The :class:`Kind` of every reading."""
        r = self.range
        with np.errstate(invalid='ignore'):
            kind = np.full(r.shape, Kind.ECHO, dtype=np.int8)
            kind[(r >= self.max_range) | (r == np.inf)] = Kind.NO_ECHO
            kind[(r < self.min_range) | (r == -np.inf)] = Kind.TOO_CLOSE
        geometry_ok = np.isfinite(self.x) & np.isfinite(self.y) & np.isfinite(self.yaw) & \
            np.isfinite(self.fov) & (self.fov > 0) & np.isfinite(self.max_range) & (self.max_range > 0)
        kind[np.isnan(r) | ~geometry_ok] = Kind.INVALID
        return kind
