"""Rosbag2 MCAP files read a chunk at a time: every message record of a chunk found by a compiled
loop over the decompressed bytes, and every Range and pose message parsed by vectorised numpy
over all of them (no Python per message; nothing to compile but the record walk).

Used by bag_to_map when a file has an intact summary (chunk index); anything else (a recording
cut short, ROS 1 bags, sqlite3) goes through rosbags message by message. Messages come in
log-time order: chunks whose time spans overlap are merged and sorted (stable) before use.
"""
from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from sonar_fusion_common.errors import SonarFusionError

_CHUNK = 0x06
_MESSAGE = 0x05
_CHUNK_HEAD = struct.Struct('<BQQQQI')      # opcode, length, start, end, uncompressed size, crc


class DamagedChunkError(SonarFusionError):
    """A chunk that cannot be decompressed or fails its CRC."""


@dataclass(frozen=True)
class Block:
    """Messages of one or more chunks in log-time order; ``data[offset:offset + length]`` is the
    serialised message of row i, ``channel`` its MCAP channel id."""

    data: np.ndarray        # uint8
    channel: np.ndarray     # int64
    log_time: np.ndarray    # int64 ns
    offset: np.ndarray      # int64
    length: np.ndarray      # int64

    def __len__(self) -> int:
        return len(self.log_time)


@dataclass(frozen=True)
class McapSummary:
    """What the summary section says: channel id -> (topic, schema name), and the chunks."""

    path: Path
    channels: dict[int, tuple[str, str]]     # the CDR channels
    chunks: list  # mcap.records.ChunkIndex, in file order
    foreign: bool = False                     # some channel is not CDR
    counts: dict[int, int] | None = None      # messages per channel, if the file's statistics say


def read_summary(path: Path) -> McapSummary | None:
    """The file's summary, or None if it has none that indexes every chunk (then read it with
    rosbags or the streaming reader)."""
    try:
        from mcap.reader import make_reader
        with path.open('rb') as fh:
            summary = make_reader(fh).get_summary()
    except Exception:  # no footer, a damaged summary: the slow readers know what to do
        return None
    if summary is None or not summary.chunk_indexes:
        return None
    schemas = {sid: s.name for sid, s in summary.schemas.items()}
    channels = {cid: (c.topic, schemas.get(c.schema_id, '')) for cid, c in summary.channels.items()
                if c.message_encoding == 'cdr'}
    if any(ci.compression not in ('', 'zstd', 'lz4') for ci in summary.chunk_indexes):
        return None
    counts = dict(summary.statistics.channel_message_counts) if summary.statistics is not None else None
    return McapSummary(path, channels, sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset),
                       foreign=len(channels) < len(summary.channels), counts=counts)


def _decompress(raw: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return raw
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(raw, max_output_size=size)
    import lz4.frame
    return lz4.frame.decompress(raw)


def _chunk_records(fh, index) -> np.ndarray:
    """The decompressed, CRC-checked record bytes of one chunk."""
    fh.seek(index.chunk_start_offset)
    raw = fh.read(index.chunk_length)
    if len(raw) < _CHUNK_HEAD.size + 4:
        raise DamagedChunkError(f'chunk at byte {index.chunk_start_offset} is cut short')
    op, _, _, _, size, crc = _CHUNK_HEAD.unpack_from(raw, 0)
    pos = _CHUNK_HEAD.size
    (n,) = struct.unpack_from('<I', raw, pos)
    compression = raw[pos + 4:pos + 4 + n].decode(errors='replace')
    pos += 4 + n
    if op != _CHUNK or pos + 8 > len(raw):
        raise DamagedChunkError(f'no chunk record at byte {index.chunk_start_offset}')
    (m,) = struct.unpack_from('<Q', raw, pos)
    body = raw[pos + 8:pos + 8 + m]
    if len(body) != m:
        raise DamagedChunkError(f'chunk at byte {index.chunk_start_offset} is cut short')
    try:
        records = _decompress(body, compression, size)
    except Exception as exc:
        raise DamagedChunkError(f'chunk at byte {index.chunk_start_offset} does not decompress ({exc})') from None
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise DamagedChunkError(f'chunk at byte {index.chunk_start_offset} fails its CRC')
    return np.frombuffer(records, dtype=np.uint8)


@njit(cache=True, inline='always')
def _u16(b, i):
    return np.int64(b[i]) | (np.int64(b[i + 1]) << 8)


@njit(cache=True, inline='always')
def _u32(b, i):
    return np.int64(b[i]) | (np.int64(b[i + 1]) << 8) | (np.int64(b[i + 2]) << 16) | (np.int64(b[i + 3]) << 24)


@njit(cache=True, inline='always')
def _u64(b, i):
    return _u32(b, i) | (_u32(b, i + 4) << 32)


@njit(cache=True)
def _messages(b, wanted):
    """(channel, log_time, data offset, data length) of the message records of ``wanted``
    channels (a 0/1 array by channel id), and whether the records fill the bytes exactly."""
    n = 0
    pos = 0
    end = b.shape[0]
    while pos + 9 <= end:
        length = _u64(b, pos + 1)
        if length < 0 or pos + 9 + length > end:
            break
        if b[pos] == _MESSAGE and length >= 22:
            cid = _u16(b, pos + 9)
            if cid < wanted.shape[0] and wanted[cid]:
                n += 1
        pos += 9 + length
    whole = pos == end
    stop = pos
    channel = np.empty(n, dtype=np.int64)
    log_time = np.empty(n, dtype=np.int64)
    offset = np.empty(n, dtype=np.int64)
    size = np.empty(n, dtype=np.int64)
    k = 0
    pos = 0
    while pos < stop:
        length = _u64(b, pos + 1)
        if b[pos] == _MESSAGE and length >= 22:
            cid = _u16(b, pos + 9)
            if cid < wanted.shape[0] and wanted[cid]:
                channel[k] = cid
                log_time[k] = _u64(b, pos + 15)
                offset[k] = pos + 31
                size[k] = length - 22
                k += 1
        pos += 9 + length
    return channel, log_time, offset, size, whole


def warm_up() -> None:
    """Compile (or load from numba's cache) the record walk, with the types blocks() gives it."""
    _messages(np.frombuffer(bytes(9), dtype=np.uint8), np.zeros(1, dtype=np.uint8))


def blocks(summary: McapSummary, channels: set[int]) -> Iterator[Block]:
    """The messages of ``channels`` a block at a time in log-time order; DamagedChunkError at the
    first chunk that cannot be read (the blocks before it are good)."""
    wanted = np.zeros(max([*channels, 0]) + 1, dtype=np.uint8)
    wanted[list(channels)] = 1
    order = sorted(summary.chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    with summary.path.open('rb') as fh:
        group: list = []
        group_end = None
        for index in [*order, None]:
            if group and (index is None or index.message_start_time >= group_end):
                yield _block(fh, group, wanted)
                group = []
            if index is not None:
                group.append(index)
                group_end = index.message_end_time if len(group) == 1 else max(group_end, index.message_end_time)


def _block(fh, group: list, wanted: np.ndarray) -> Block:
    parts = []
    base = 0
    for index in group:
        data = _chunk_records(fh, index)
        channel, log_time, offset, size, whole = _messages(data, wanted)
        if not whole:
            raise DamagedChunkError(f'chunk at byte {index.chunk_start_offset} has a damaged record')
        parts.append((data, channel, log_time, offset + base, size))
        base += len(data)
    if len(parts) == 1:
        data, channel, log_time, offset, size = parts[0]
    else:
        data = np.concatenate([p[0] for p in parts])
        channel, log_time, offset, size = (np.concatenate([p[i] for p in parts]) for i in range(1, 5))
    if len(log_time) > 1 and (np.diff(log_time) < 0).any():
        order = np.argsort(log_time, kind='stable')
        channel, log_time, offset, size = channel[order], log_time[order], offset[order], size[order]
    return Block(data, channel, log_time, offset, size)


def _gather(b: np.ndarray, at: np.ndarray, size: int) -> np.ndarray:
    """The ``size`` bytes from each offset of ``at`` (n, size), offsets clipped to the data:
    rows whose layout checks fail read garbage that is never used."""
    idx = np.minimum(at.astype(np.int64)[:, None] + np.arange(size), max(b.shape[0] - 1, 0))
    return b[idx] if b.shape[0] else np.zeros((at.shape[0], size), dtype=np.uint8)


def _u32s(b: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The little-endian uint32 at each offset of ``at``, as int64."""
    return np.ascontiguousarray(_gather(b, at, 4)).view('<u4')[:, 0].astype(np.int64)


def _f32s(b: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The little-endian float32 at each offset of ``at``, as float64 (exact)."""
    with np.errstate(invalid='ignore'):         # a signalling NaN's bits, quieted as the compiled parser did
        return np.ascontiguousarray(_gather(b, at, 4)).view('<f4')[:, 0].astype(np.float64)


def _f64s(b: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The little-endian float64 at each offset of ``at``."""
    return np.ascontiguousarray(_gather(b, at, 8)).view('<f8')[:, 0].copy()


def _stamps(b: np.ndarray, o: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The header stamp (ns) of the little-endian CDR message of m bytes at o, per row; negative
    if it is not that layout (too short, not CDR little endian) or stamped before 1970: such
    messages are left to the one-message parsers."""
    ok = m >= 16
    ok &= _gather(b, o + 1, 1)[:, 0] == 1
    sec = _u32s(b, o + 4)
    sec = np.where(sec >= 2 ** 31, sec - 2 ** 32, sec)
    return np.where(ok, sec * 1_000_000_000 + _u32s(b, o + 8), -1)


def _same_frames(b: np.ndarray, a: np.ndarray, c: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Per pair, are the ``length`` bytes at a and at c equal?"""
    same = np.ones(a.shape[0], dtype=bool)
    for j in range(int(length.max()) if length.shape[0] else 0):
        live = np.flatnonzero(same & (j < length))
        same[live] = b[a[live] + j] == b[c[live] + j]
    return same


def _frame_runs(b: np.ndarray, ok: np.ndarray, topic: np.ndarray, f_start: np.ndarray, f_len: np.ndarray
                ) -> np.ndarray:
    """frame_of: for each good row, the first row of its run of rows with equal frame_id bytes
    among the good rows of its topic (-1 for the others)."""
    n = ok.shape[0]
    frame_of = np.full(n, -1, dtype=np.int64)
    rows = np.flatnonzero(ok)
    if not rows.shape[0]:
        return frame_of
    rows = rows[np.argsort(topic[rows], kind='stable')]      # by topic, in order within each
    first = np.ones(rows.shape[0], dtype=bool)
    first[1:] = topic[rows[1:]] != topic[rows[:-1]]
    prev = np.concatenate([rows[:1], rows[:-1]])
    same = ~first & (f_len[rows] == f_len[prev])
    pairs = np.flatnonzero(same)
    same[pairs] = _same_frames(b, f_start[rows[pairs]], f_start[prev[pairs]], f_len[rows[pairs]])
    group = np.cumsum(first) - 1             # a topic's first row always starts a run
    key = np.maximum.accumulate(group * (n + 1) + np.where(same, 0, rows + 1))
    frame_of[rows] = key - group * (n + 1) - 1
    return frame_of


def parse_ranges(b: np.ndarray, offset: np.ndarray, length: np.ndarray, topic: np.ndarray
                 ) -> tuple[np.ndarray, ...]:
    """Every row's sensor_msgs/Range fields, as cdr.parse_range reads them: (ok, stamp ns,
    frame_of: the row whose frame_id bytes this row's equal (the first of a run on its topic),
    frame start, frame length, fov, min_range, max_range, range). ``topic``: a small int per
    row (frames are compared with the topic's previous row). Vectorised: nothing to compile."""
    o = offset.astype(np.int64)
    m = length.astype(np.int64)
    ns = _stamps(b, o, m)
    k = _u32s(b, o + 12)
    end = 16 + k
    tail = 4 + ((end + 1 - 4 + 3) & ~3)
    ok = (ns >= 0) & (k != 0) & (end + 1 <= m) & (tail + 20 <= m)
    stamp = np.where(ok, ns, 0)
    f_start = np.where(ok, o + 16, 0)
    f_len = np.where(ok, k - 1, 0)
    vals = np.full((o.shape[0], 4), np.nan)
    for j in range(4):
        vals[:, j] = np.where(ok, _f32s(b, o + tail + 4 * j), np.nan)
    return ok, stamp, _frame_runs(b, ok, topic, f_start, f_len), f_start, f_len, vals


def parse_poses(b: np.ndarray, offset: np.ndarray, length: np.ndarray, child_frame: bool
                ) -> tuple[np.ndarray, ...]:
    """Every row's (ok, stamp ns, [x, y, qx, qy, qz, qw]) of a nav_msgs/Odometry
    (``child_frame``) or PoseWithCovarianceStamped, as cdr.parse_pose reads them. Vectorised."""
    o = offset.astype(np.int64)
    m = length.astype(np.int64)
    ns = _stamps(b, o, m)
    ok = ns >= 0
    pos = 12 + _u32s(b, o + 12)
    if child_frame:
        pos = (pos + 3) & ~3
        ok &= pos + 8 <= m
        pos = pos + 4 + _u32s(b, o + 4 + pos)
    pos = (pos + 7) & ~7
    ok &= 4 + pos + 56 <= m
    base = o + 4 + pos
    vals = np.full((o.shape[0], 6), np.nan)
    for j, at in enumerate((0, 8, 24, 32, 40, 48)):
        vals[:, j] = np.where(ok, _f64s(b, base + at), np.nan)
    return ok, np.where(ok, ns, 0), vals
