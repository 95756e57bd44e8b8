"""Readings waiting for their pose, stored column by column (cheap to append, vectorised to sort)."""
from __future__ import annotations

import numpy as np

COLUMNS = ('topic', 'sensor', 'stamp', 'arrival', 'value', 'fov', 'min_range', 'max_range')
_INTS = ('topic', 'sensor', 'stamp', 'arrival')


class PendingReadings:
    """Columns of queued readings: topic id, sensor index, stamp and arrival (ns), range and beam."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Forget every queued reading."""
        self.topic: list[int] = []
        self.sensor: list[int] = []
        self.stamp: list[int] = []
        self.arrival: list[int] = []
        self.value: list[float] = []
        self.fov: list[float] = []
        self.min_range: list[float] = []
        self.max_range: list[float] = []

    def __len__(self) -> int:
        return len(self.stamp)

    def append(self, topic: int, sensor: int, stamp: int, arrival: int, value: float, fov: float,
               min_range: float, max_range: float) -> None:
        """Queue one reading."""
        self.topic.append(topic)
        self.sensor.append(sensor)
        self.stamp.append(stamp)
        self.arrival.append(arrival)
        self.value.append(value)
        self.fov.append(fov)
        self.min_range.append(min_range)
        self.max_range.append(max_range)

    def extend(self, topic: int, sensor: np.ndarray, stamp: np.ndarray, arrival: np.ndarray, value: np.ndarray,
               fov: np.ndarray, min_range: np.ndarray, max_range: np.ndarray) -> None:
        """Queue many readings of one topic (columns of equal length)."""
        self.topic.extend([topic] * len(stamp))
        for name, column in (('sensor', sensor), ('stamp', stamp), ('arrival', arrival), ('value', value),
                             ('fov', fov), ('min_range', min_range), ('max_range', max_range)):
            getattr(self, name).extend(column.tolist())

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column as an array (int64 ids and times, float64 values)."""
        return {c: np.array(getattr(self, c), dtype=np.int64 if c in _INTS else np.float64) for c in COLUMNS}

    def retain(self, columns: dict[str, np.ndarray], keep: np.ndarray) -> None:
        """Keep only the rows of ``columns`` (this queue's arrays) where ``keep`` is true."""
        for c in COLUMNS:
            setattr(self, c, columns[c][keep].tolist())
