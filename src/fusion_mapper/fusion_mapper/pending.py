"""Readings waiting for their pose, stored column by column (cheap to append one at a time or
many at once, vectorised to sort)."""
from __future__ import annotations

import numpy as np

COLUMNS = ('topic', 'sensor', 'stamp', 'arrival', 'value', 'fov', 'min_range', 'max_range')
_INTS = ('topic', 'sensor', 'stamp', 'arrival')


def _dtype(column: str) -> type:
    return np.int64 if column in _INTS else np.float64


class PendingReadings:
    """Columns of queued readings: topic id, sensor index, stamp and arrival (ns), range and beam.

    Single readings go to Python lists, batches to array chunks; :meth:`arrays` joins both in
    the order they were queued."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Forget every queued reading."""
        self._chunks: list[dict[str, np.ndarray]] = []
        self._rows: list[tuple] = []           # single readings not yet in a chunk
        self._length = 0

    def __len__(self) -> int:
        return self._length

    def append(self, topic: int, sensor: int, stamp: int, arrival: int, value: float, fov: float,
               min_range: float, max_range: float) -> None:
        """Queue one reading."""
        self._rows.append((topic, sensor, stamp, arrival, value, fov, min_range, max_range))
        self._length += 1

    def extend(self, topic: np.ndarray, sensor: np.ndarray, stamp: np.ndarray, arrival: np.ndarray,
               value: np.ndarray, fov: np.ndarray, min_range: np.ndarray, max_range: np.ndarray) -> None:
        """Queue many readings (columns of equal length)."""
        if not len(stamp):
            return
        self._flush_rows()
        self._chunks.append({c: np.asarray(v, dtype=_dtype(c)) for c, v in zip(
            COLUMNS, (topic, sensor, stamp, arrival, value, fov, min_range, max_range), strict=True)})
        self._length += len(stamp)

    def _flush_rows(self) -> None:
        if self._rows:
            cols = list(zip(*self._rows, strict=True))
            self._chunks.append({c: np.array(v, dtype=_dtype(c)) for c, v in zip(COLUMNS, cols, strict=True)})
            self._rows = []

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column as an array (int64 ids and times, float64 values), in queue order."""
        self._flush_rows()
        if not self._chunks:
            return {c: np.zeros(0, dtype=_dtype(c)) for c in COLUMNS}
        if len(self._chunks) > 1:
            self._chunks = [{c: np.concatenate([ch[c] for ch in self._chunks]) for c in COLUMNS}]
        return dict(self._chunks[0])

    def stamps(self) -> np.ndarray:
        """The queued readings' stamps."""
        return self.arrays()['stamp']

    def retain(self, columns: dict[str, np.ndarray], keep: np.ndarray) -> None:
        """Keep only the rows of ``columns`` (this queue's arrays) where ``keep`` is true."""
        kept = {c: columns[c][keep] for c in COLUMNS}
        self._chunks = [kept] if len(kept['stamp']) else []
        self._rows = []
        self._length = len(kept['stamp'])
