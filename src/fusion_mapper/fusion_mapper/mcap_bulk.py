"""Rosbag2 MCAP files read a chunk at a time: every message record of a chunk found, and every
Range and pose message parsed, by compiled loops over the decompressed bytes (no Python per
message).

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


@njit(cache=True, inline='always')
def _f32(b, i, tmp):
    tmp[0] = np.uint32(_u32(b, i))
    return np.float64(tmp.view(np.float32)[0])


@njit(cache=True, inline='always')
def _f64(b, i, tmp):
    tmp[0] = np.uint64(_u64(b, i))
    return tmp.view(np.float64)[0]


@njit(cache=True, inline='always')
def _stamp(b, o, m):
    """The header stamp (ns) of the little-endian CDR message of m bytes at o; negative if it is
    not that layout (too short, not CDR little endian) or stamped before 1970: such messages
    are left to the one-message parsers."""
    if m < 16 or b[o + 1] != 1:
        return -1
    sec = _u32(b, o + 4)
    if sec >= 2 ** 31:
        sec -= 2 ** 32
    return sec * 1_000_000_000 + _u32(b, o + 8)


@njit(cache=True)
def parse_ranges(b, offset, length, topic):
    """Every row's sensor_msgs/Range fields, as cdr.parse_range reads them: (ok, stamp ns,
    frame_of: the row whose frame_id bytes this row's equal (the first of a run on its topic),
    frame start, frame length, fov, min_range, max_range, range). ``topic``: a small int per
    row (frames are compared with the topic's previous row)."""
    n = offset.shape[0]
    ok = np.zeros(n, dtype=np.bool_)
    stamp = np.zeros(n, dtype=np.int64)
    frame_of = np.full(n, -1, dtype=np.int64)
    f_start = np.zeros(n, dtype=np.int64)
    f_len = np.zeros(n, dtype=np.int64)
    vals = np.full((n, 4), np.nan)
    tmp = np.zeros(1, dtype=np.uint32)
    last = np.full(topic.max() + 1 if n else 1, -1, dtype=np.int64)
    for i in range(n):
        o = offset[i]
        m = length[i]
        ns = _stamp(b, o, m)
        if ns < 0:
            continue
        k = _u32(b, o + 12)
        end = 16 + k
        if k == 0 or end + 1 > m:
            continue
        tail = 4 + ((end + 1 - 4 + 3) & ~3)
        if tail + 20 > m:
            continue
        ok[i] = True
        stamp[i] = ns
        f_start[i] = o + 16
        f_len[i] = k - 1
        for j in range(4):
            vals[i, j] = _f32(b, o + tail + 4 * j, tmp)
        p = last[topic[i]]
        same = p >= 0 and f_len[p] == k - 1
        if same:
            for j in range(k - 1):
                if b[f_start[p] + j] != b[o + 16 + j]:
                    same = False
                    break
        frame_of[i] = frame_of[p] if same else i
        last[topic[i]] = i
    return ok, stamp, frame_of, f_start, f_len, vals


@njit(cache=True)
def parse_poses(b, offset, length, child_frame):
    """Every row's (ok, stamp ns, [x, y, qx, qy, qz, qw]) of a nav_msgs/Odometry
    (``child_frame``) or PoseWithCovarianceStamped, as cdr.parse_pose reads them."""
    n = offset.shape[0]
    ok = np.zeros(n, dtype=np.bool_)
    stamp = np.zeros(n, dtype=np.int64)
    vals = np.full((n, 6), np.nan)
    tmp = np.zeros(1, dtype=np.uint64)
    for i in range(n):
        o = offset[i]
        m = length[i]
        ns = _stamp(b, o, m)
        if ns < 0:
            continue
        pos = 12 + _u32(b, o + 12)
        if child_frame:
            pos = (pos + 3) & ~3
            if pos + 8 > m:
                continue
            pos += 4 + _u32(b, o + 4 + pos)
        pos = (pos + 7) & ~7
        if 4 + pos + 56 > m:
            continue
        ok[i] = True
        stamp[i] = ns
        base = o + 4 + pos
        vals[i, 0] = _f64(b, base, tmp)
        vals[i, 1] = _f64(b, base + 8, tmp)
        for j in range(4):
            vals[i, 2 + j] = _f64(b, base + 24 + 8 * j, tmp)
    return ok, stamp, vals
