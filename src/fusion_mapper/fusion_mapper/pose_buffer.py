"""A short history of robot poses, interpolated at each reading's stamp."""
from __future__ import annotations

import bisect
import math

import numpy as np

TWO_PI = 2.0 * math.pi
OK, WAIT, TOO_OLD = 0, 1, 2  # lookup codes: a pose; not yet (newer than every pose); never (older than all)
JUMP_NS = 5_000_000_000     # a gap in the pose stream this long is suspect when an older pose follows
REORDER_NS = 1_000_000_000  # a pose this much older than the newest is put in order (a logger's clock stepping back)


class PoseBuffer:
    """Poses (x, y, yaw) by stamp (integer ns), kept for ``horizon_ns`` behind the newest one.

    ``hold_ns`` (set by the owner) is the stamp of the oldest reading still waiting: poses it
    needs are kept whatever the horizon, so waiting never turns a reading stale. The pose just
    before the cut is kept too, so a stamp after it can still be interpolated.
    """

    def __init__(self, horizon_ns: int = 10_000_000_000):
        self.horizon_ns = int(horizon_ns)
        self._stamps: list[int] = []
        self._poses: list[tuple[float, float, float]] = []
        self.frame_id = ''
        self.hold_ns: int | None = None

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def newest_ns(self) -> int | None:
        """The stamp of the newest pose, None while there is none."""
        return self._stamps[-1] if self._stamps else None

    def drop_after(self, stamp_ns: int) -> int:
        """Forget the poses stamped after ``stamp_ns`` (time went back: they belong to another
        timeline); returns how many."""
        keep = bisect.bisect_right(self._stamps, stamp_ns)
        gone = len(self._stamps) - keep
        del self._stamps[keep:]
        del self._poses[keep:]
        return gone

    def add(self, stamp_ns: int, pose: tuple[float, float, float]) -> tuple[bool, int]:
        """Store a pose: (stored, poses withdrawn). A pose up to ``REORDER_NS`` older than the
        newest is put in order (real loggers' clocks step back a little; a reading at exactly its
        stamp then gets exactly this pose). An older one is not stored, with one exception: the
        stream jumped more than ``JUMP_NS`` ahead (one stamp an hour off, say) and this pose falls
        inside that jump. Then the poses after the jump are withdrawn and this one is stored, so
        one bad stamp cannot refuse every later pose. A non-finite pose is not stored."""
        if not all(math.isfinite(v) for v in pose):
            return False, 0
        withdrawn = 0
        if self._stamps and stamp_ns < self._stamps[-1]:
            jump = self._last_jump()
            if jump is not None and self.inside_jump(stamp_ns, jump):
                withdrawn = len(self._stamps) - jump
                del self._stamps[jump:]
                del self._poses[jump:]
            elif self._stamps[-1] - stamp_ns <= REORDER_NS:
                i = bisect.bisect_left(self._stamps, stamp_ns)
                if self._stamps[i] == stamp_ns:
                    self._poses[i] = pose
                else:
                    self._stamps.insert(i, int(stamp_ns))
                    self._poses.insert(i, pose)
                return True, 0
            else:
                return False, 0
        if self._stamps and stamp_ns == self._stamps[-1]:
            self._poses[-1] = pose
            return True, withdrawn
        self._stamps.append(int(stamp_ns))
        self._poses.append(pose)
        floor = self._stamps[-1] - self.horizon_ns
        if self.hold_ns is not None:
            floor = min(floor, self.hold_ns)
        cut = bisect.bisect_left(self._stamps, floor) - 1     # keep the pose just before the floor
        if cut > 0:
            del self._stamps[:cut]
            del self._poses[:cut]
        return True, withdrawn

    def extend(self, stamps: np.ndarray, poses: np.ndarray) -> bool:
        """Append many finite poses (n, 3) whose stamps rise strictly from beyond the newest:
        the same buffer as adding them one by one. False (nothing done) if they are not that."""
        n = len(stamps)
        if n == 0 or not np.isfinite(poses).all() or (n > 1 and (np.diff(stamps) <= 0).any()) or \
                (self._stamps and stamps[0] <= self._stamps[-1]):
            return False
        self._stamps.extend(stamps.tolist())
        self._poses.extend(map(tuple, poses.tolist()))
        floor = self._stamps[-1] - self.horizon_ns       # the cuts of single adds only ever rise
        if self.hold_ns is not None:
            floor = min(floor, self.hold_ns)
        cut = bisect.bisect_left(self._stamps, floor) - 1
        if cut > 0:
            del self._stamps[:cut]
            del self._poses[:cut]
        return True

    def inside_jump(self, stamp_ns: int, jump: int | None = None) -> bool:
        """True if ``stamp_ns`` falls inside a recent jump of the stream ahead (see :meth:`add`):
        the poses after the jump, not this one, are the strays."""
        jump = self._last_jump() if jump is None else jump
        return jump is not None and self._stamps[jump - 1] < stamp_ns < self._stamps[jump]

    def _last_jump(self) -> int | None:
        """Index of the newest pose that came more than JUMP_NS after the one before it."""
        for i in range(len(self._stamps) - 1, 0, -1):
            if self._stamps[i] - self._stamps[i - 1] > JUMP_NS:
                return i
            if self._stamps[-1] - self._stamps[i] > JUMP_NS:
                return None                   # only a recent jump is suspect
        return None

    def lookup_many(self, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose at each stamp: exact at a stored stamp, linear in between (yaw the short way).

        Returns (codes, poses (n, 3)); codes are OK, WAIT (newer than every pose: one may still
        come) or TOO_OLD (older than the buffer holds); poses are NaN where not OK."""
        stamps = np.asarray(stamps, dtype=np.int64)
        codes = np.full(stamps.shape, WAIT, dtype=np.int8)
        poses = np.full((len(stamps), 3), np.nan)
        if not self._stamps or not len(stamps):
            return codes, poses
        ts = np.array(self._stamps, dtype=np.int64)
        ps = np.array(self._poses, dtype=np.float64)
        i = np.searchsorted(ts, stamps)
        codes[stamps < ts[0]] = TOO_OLD
        ok = (stamps >= ts[0]) & (stamps <= ts[-1])
        codes[ok] = OK
        at = np.minimum(i, len(ts) - 1)
        exact = ok & (ts[at] == stamps)
        poses[exact] = ps[at[exact]]
        between = ok & ~exact
        j = i[between]
        w = (stamps[between] - ts[j - 1]) / (ts[j] - ts[j - 1])
        p0, p1 = ps[j - 1], ps[j]
        da = _remainder(p1[:, 2] - p0[:, 2])
        poses[between] = np.stack([p0[:, 0] + w * (p1[:, 0] - p0[:, 0]), p0[:, 1] + w * (p1[:, 1] - p0[:, 1]),
                                   _remainder(p0[:, 2] + w * da)], axis=1)
        return codes, poses



def _remainder(a: np.ndarray) -> np.ndarray:
    """IEEE remainder by 2 pi (as math.remainder: the result in [-pi, pi])."""
    return a - TWO_PI * np.round(a / TWO_PI)


class FixedPose:
    """The pose of a stationary rig: the same (x, y, yaw) at every stamp."""

    def __init__(self, pose: tuple[float, float, float]):
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ValueError(f'fixed_pose must be three finite numbers [x, y, yaw], got {list(pose)}')
        self.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        self.frame_id = ''
        self.hold_ns: int | None = None

    def __len__(self) -> int:
        return 1

    newest_ns: int | None = None           # no pose stream

    def inside_jump(self, stamp_ns: int, jump: int | None = None) -> bool:
        """No pose stream, no jumps."""
        return False

    def add(self, stamp_ns: int, pose: tuple[float, float, float]) -> tuple[bool, int]:
        """Pose messages are ignored: the rig does not move."""
        return False, 0

    def drop_after(self, stamp_ns: int) -> int:
        """Nothing to forget: the rig's pose holds at every stamp."""
        return 0

    def lookup_many(self, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fixed pose for every stamp (codes all OK)."""
        n = len(stamps)
        return np.zeros(n, dtype=np.int8), np.tile(np.array(self.pose, dtype=np.float64), (n, 1))
