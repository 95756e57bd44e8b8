"""What happened to every reading and pose the mapper was given, in total and per topic."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

READING_DROPS = ('unknown_frame', 'no_pose', 'stale_pose', 'invalid')
DROP_REASONS = (*READING_DROPS, 'out_of_order_pose', 'invalid_pose', 'future_pose')   # the rest count poses


@dataclass
class Counters:
    """What happened to every message, in total and per topic.

    Every reading received ends in exactly one of: ``fused`` (it changed the evidence of at least
    one cell), ``too_close`` (-inf or below min_range: nothing to fuse, REP-117),
    ``no_echo_ignored`` (a no-echo reading with clear_on_max_reading off), ``off_map`` (its cone
    misses a map that may not grow), ``over_max_cells`` (its cone needs tiles beyond what
    ``max_cells`` lets the map hold: refused whole), ``dead_points`` (a cloud point at exactly (0, 0, 0), RosAria's
    sonar that is not fitted or not fired) or a reading's ``dropped_*`` reason; ``handled`` is their sum,
    ``pending`` what still waits for a pose, so received == handled + pending.
    """

    received: Counter = field(default_factory=Counter)     # per topic
    fused: Counter = field(default_factory=Counter)        # per topic
    dropped: Counter = field(default_factory=Counter)      # per reason
    dropped_by_topic: Counter = field(default_factory=Counter)
    no_echo: int = 0            # fused no-echo readings (they cleared their cone)
    too_close: int = 0
    no_echo_ignored: int = 0
    off_map: int = 0
    dead_points: int = 0        # cloud points at exactly (0, 0, 0): a sonar not fitted or not fired
    time_jumps_back: int = 0    # times the stamps went back beyond the pose horizon (a looped bag, a restart)
    poses: int = 0
    clipped: int = 0            # fused, but the cone reaches off the map (fixed extent or max_extent_cells)
    over_max_cells: int = 0     # not fused: the cone needs tiles beyond max_cells
    grown: int = 0              # times the map grew

    def summary(self) -> dict[str, int]:
        """Flat totals for logs and diagnostics."""
        fused = sum(self.fused.values())
        dropped = sum(self.dropped[r] for r in READING_DROPS)
        out = {'received': sum(self.received.values()), 'fused': fused,
               'handled': fused + self.too_close + self.no_echo_ignored + self.off_map + self.over_max_cells
               + self.dead_points + dropped,
               'no_echo': self.no_echo, 'too_close': self.too_close, 'no_echo_ignored': self.no_echo_ignored,
               'off_map': self.off_map, 'over_max_cells': self.over_max_cells, 'dead_points': self.dead_points,
               'poses': self.poses,
               'clipped': self.clipped, 'grown': self.grown, 'time_jumps_back': self.time_jumps_back}
        out['pending'] = out['received'] - out['handled']
        out.update({f'dropped_{r}': self.dropped[r] for r in DROP_REASONS})
        return out

    def drop(self, topic: str, reason: str, n: int = 1) -> str:
        """Count ``n`` readings of ``topic`` dropped for ``reason``; returns the reason."""
        self.dropped[reason] += n
        self.dropped_by_topic[topic] += n
        return reason

    def drop_ids(self, names: list[str], topic_ids: np.ndarray, reason: str) -> None:
        """Count readings dropped for ``reason``, by their topics' ids into ``names``."""
        if len(topic_ids):
            self.dropped[reason] += len(topic_ids)
            add_by_topic(self.dropped_by_topic, names, topic_ids)


def add_by_topic(counter: Counter, names: list[str], topic_ids: np.ndarray) -> None:
    """Add readings (by their topics' ids into ``names``) to a per-topic counter."""
    for tid, n in enumerate(np.bincount(topic_ids, minlength=len(names)).tolist()):
        if n:
            counter[names[tid]] += n
