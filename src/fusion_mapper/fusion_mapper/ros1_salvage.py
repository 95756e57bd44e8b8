"""ROS 1 bags that rosbags cannot open, read record by record from the start.

A ROS 1 bag (format 2.0) keeps its index at its end, so a bag cut short (a recorder killed, a
copy interrupted) has none, and rosbags' reader refuses it. Its records are in order though:
after the magic line, each is a header (length-prefixed ``name=value`` fields, ``op`` the
record type) and length-prefixed data. Chunks (op 5, compressed ``none``, ``bz2`` or ``lz4``)
hold connection records (op 7: topic, type and message definition) and message records (op 2:
connection id, time, the serialised message). This module walks them in file order up to the
first record that cannot be read whole, and decodes the messages with the message definitions the
bag carries (as rosbags' AnyReader does).
"""
from __future__ import annotations

import bz2
import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

MAGIC = b'#ROSBAG V2.0\n'
_MSGDATA, _CHUNK, _CONNECTION = 2, 5, 7


class _CutError(Exception):
    """The read cannot go on: a record cut short or damaged (the message says which)."""


@dataclass(frozen=True)
class Connection:
    """A connection record: its topic, ROS 2 style message type and the bag's definition of it."""

    topic: str
    msgtype: str
    msgdef: str


def is_ros1_bag(path: Path) -> bool:
    """True if ``path`` is a file starting with the ROS 1 bag format 2.0 magic line."""
    try:
        with Path(path).open('rb') as fh:
            return fh.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def _header(data: bytes) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header (each prefixed by its uint32 length)."""
    from rosbags.rosbag1.reader import Header
    try:
        return dict(Header.read(io.BytesIO(struct.pack('<I', len(data)) + data)))
    except Exception as exc:  # noqa: BLE001 -- rosbags' ReaderError, a bad encoding: a damaged header
        raise _CutError(f'a damaged record header ({exc})') from None


def _records(src: BinaryIO) -> Iterator[tuple[dict[str, bytes], bytes, bool, int]]:
    """(header fields, data, whole, byte offset) of each record from the current position to the
    end; ``whole`` is False for a last record whose data is cut short (then _CutError follows), and
    _CutError at a header that cannot be read whole."""
    while True:
        at = src.tell()
        head = src.read(4)
        if not head:
            return
        if len(head) < 4:
            raise _CutError(f'a record cut short at byte {at}')
        (n,) = struct.unpack('<I', head)
        header = src.read(n)
        size = src.read(4)
        if len(header) < n or len(size) < 4:
            raise _CutError(f'a record cut short at byte {at}')
        (m,) = struct.unpack('<I', size)
        data = src.read(m)
        yield _header(header), data, len(data) == m, at
        if len(data) < m:
            raise _CutError(f'a record cut short at byte {at}')


def _op(fields: dict[str, bytes]) -> int:
    op = fields.get('op', b'')
    if len(op) != 1:
        raise _CutError('a record without its op code')
    return op[0]


def _decompress(data: bytes, compression: bytes, whole: bool) -> bytes:
    """A chunk's records; for a chunk cut short, as much as decompresses."""
    if compression == b'none':
        return data
    try:
        if compression == b'bz2':
            return bz2.BZ2Decompressor().decompress(data)
        if compression == b'lz4':
            import lz4.frame
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except Exception as exc:  # noqa: BLE001 -- OSError, RuntimeError ...: damaged compressed data
        if whole:
            raise _CutError(f'a chunk that does not decompress ({exc})') from None
        return b''
    raise _CutError(f'a chunk compressed with {compression.decode(errors="replace")!r}')


@dataclass
class Ros1Salvage:
    """One pass over a ROS 1 bag, in file order: its connections as they come, and where and why
    the read stopped if it did not reach the end of the file."""

    path: Path
    connections: dict[int, Connection] = field(default_factory=dict)
    messages_read: int = 0
    undecodable: int = 0
    stopped: str | None = None       # why the read ended before the end of the file

    def raw(self) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, time ns, serialised ROS 1 message) of every readable message record."""
        with self.path.open('rb') as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                self.stopped = 'no ROS 1 bag (format 2.0) magic line'
                return
            try:
                for fields, data, whole, at in _records(fh):
                    if _op(fields) == _CHUNK:
                        yield from self._chunk(fields, data, whole, at)
                    else:
                        yield from self._record(fields, data, whole)
            except _CutError as stop:
                self.stopped = str(stop)

    def _chunk(self, fields: dict[str, bytes], data: bytes, whole: bool, at: int
               ) -> Iterator[tuple[Connection, int, bytes]]:
        """The records of a chunk (of one cut short: those it holds whole)."""
        records = _decompress(data, fields.get('compression', b'none'), whole)
        try:
            for inner, body, complete, _ in _records(io.BytesIO(records)):
                if complete:
                    yield from self._record(inner, body, True)
        except _CutError as stop:
            if whole:
                raise _CutError(f'a damaged chunk at byte {at} ({stop})') from None
            # a chunk cut short ends inside a record: the outer read says where

    def _record(self, fields: dict[str, bytes], data: bytes, whole: bool) -> Iterator[tuple[Connection, int, bytes]]:
        op = _op(fields)
        if op == _CONNECTION and whole:
            self._connection(fields, data)
        elif op == _MSGDATA and whole:
            conn = self.connections.get(_uint32(fields, 'conn'))
            if conn is not None:
                time = fields.get('time', b'')
                if len(time) != 8:
                    raise _CutError('a message record without its time')
                sec, nsec = struct.unpack('<II', time)
                self.messages_read += 1
                yield conn, sec * 1_000_000_000 + nsec, data

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        from rosbags.rosbag1.reader import normalize
        from rosbags.typesys.msg import normalize_msgtype
        info = _header(data)
        try:
            topic = normalize(fields['topic'].decode())
            conn = Connection(topic, normalize_msgtype(info['type'].decode()), info['message_definition'].decode())
        except (KeyError, UnicodeDecodeError, IndexError):
            raise _CutError('a damaged connection record') from None
        self.connections.setdefault(_uint32(fields, 'conn'), conn)

    def messages(self, topics: set[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic, time ns, decoded message) of the readable messages of ``topics``, in file order;
        a message its definition cannot decode is skipped and counted (``undecodable``)."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.EMPTY)
        known: set[str] = set()
        for conn, t, data in self.raw():
            if conn.topic not in topics:
                continue
            try:
                if conn.msgtype not in known:
                    store.register(get_types_from_msg(conn.msgdef, conn.msgtype))
                    known.add(conn.msgtype)
                msg = store.deserialize_ros1(data, conn.msgtype)
            except Exception:  # noqa: BLE001 -- a damaged definition or message: skipped, counted
                self.undecodable += 1
                continue
            yield conn.topic, t, msg


def _uint32(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b'')
    if len(value) != 4:
        raise _CutError(f'a record without its {name}')
    return struct.unpack('<I', value)[0]


def topics(path: Path) -> tuple[dict[str, str], Ros1Salvage]:
    """topic -> message type of every connection a pass over the bag reads, and the pass."""
    salvage = Ros1Salvage(Path(path))
    for _ in salvage.raw():
        pass
    return {c.topic: c.msgtype for c in salvage.connections.values()}, salvage
