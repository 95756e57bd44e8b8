"""Messages a best-effort transport lost, estimated from each topic's stamp cadence.

A sensor topic carries one reading per firing, at a steady period. The period is the median of
the last intervals between stamps; an interval of about k periods (k >= 2) means k - 1 messages
never arrived. Only an estimate (a driver that skips firings looks the same), reported as
``dropped_transport`` beside the counts of what did arrive.
"""
from __future__ import annotations

from collections import deque

WINDOW = 16


class GapCounter:
    """Per topic: the last stamp, recent intervals, and the messages estimated missing."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self._intervals: dict[str, deque] = {}
        self.missing: dict[str, int] = {}

    def note(self, topic: str, stamp_ns: int) -> int:
        """Account for a message of ``topic`` stamped ``stamp_ns``; returns the messages missing before it."""
        last = self._last.get(topic)
        if last is None or stamp_ns <= last:
            if last is None:
                self._last[topic] = stamp_ns
                self._intervals[topic] = deque(maxlen=WINDOW)
                self.missing.setdefault(topic, 0)
            return 0                       # duplicates and reordering: not a gap
        dt = stamp_ns - last
        self._last[topic] = stamp_ns
        intervals = self._intervals[topic]
        lost = 0
        if len(intervals) >= 4:
            period = sorted(intervals)[len(intervals) // 2]
            k = round(dt / period) if period > 0 else 1
            if k >= 2 and dt > 1.5 * period:
                lost = k - 1
                self.missing[topic] += lost
                return lost                # a gap is not a sample of the period
        intervals.append(dt)
        return lost

    @property
    def total(self) -> int:
        """Messages estimated missing on every topic."""
        return sum(self.missing.values())
