"""Streaming sensor data out of bags: rosbag2 MCAP / sqlite3 and ROS 1 .bag (rosbags' AnyReader).

Messages come one at a time in log-time order (constant memory). An MCAP bag that is cut short or
has a corrupt chunk is read with the ``mcap`` library's non-seeking reader up to the last
complete record, a ROS 1 bag record by record (:mod:`fusion_mapper.ros1_salvage`), with a warning
that says how many messages were read. A FIFO, a device or a directory where a bag file belongs
is refused before anything reads it. Every other problem is a
:class:`BagError` whose message names the file and the problem in one line.
"""
from __future__ import annotations

import functools
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sonar_fusion_common.bagfiles import bag_path_problem
from sonar_fusion_common.errors import SonarFusionError

from . import ros1_salvage
from .mcap_bulk import McapSummary, read_summary

if TYPE_CHECKING:
    from mcap.records import Message

RANGE = 'sensor_msgs/msg/Range'
SCAN = 'sensor_msgs/msg/LaserScan'
ODOMETRY = 'nav_msgs/msg/Odometry'
POSE_COV = 'geometry_msgs/msg/PoseWithCovarianceStamped'
GRID = 'nav_msgs/msg/OccupancyGrid'


@functools.cache
def typestore():
    """rosbags' Jazzy message types (imported on first use: an MCAP file with an intact
    summary is read without rosbags)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _any_reader(path: Path):
    from rosbags.highlevel import AnyReader
    reader = AnyReader([path], default_typestore=typestore())
    reader.open()
    return reader


class BagError(SonarFusionError):
    """A bag that cannot be used; the message names the file and the problem."""


@dataclass
class BagStream:
    """The topics of a bag and a way to iterate its messages."""

    path: Path
    topics: dict[str, str]                     # topic -> message type
    warnings: list[str] = field(default_factory=list)
    messages_read: int = 0
    reader: Any = None                         # rosbags' AnyReader, open while the bag is read through it
    cdr: bool = True                           # messages are CDR (rosbag2, MCAP); False for ROS 1 bags
    summary: McapSummary | None = None         # an MCAP file's intact summary (then it is read in blocks)

    def message_count(self, topics: set[str]) -> int | None:
        """Messages of ``topics`` in the bag, if its index says (for progress bars)."""
        if self.summary is not None and self.summary.counts is not None:
            return sum(n for c, n in self.summary.counts.items() if self.summary.channels.get(c, ('',))[0] in topics)
        if self.reader is not None:
            return sum(c.msgcount for c in self.reader.connections if c.topic in topics)
        return None

    def close(self) -> None:
        """Close the bag."""
        if self.reader is not None:
            self.reader.close()
            self.reader = None


def _mcap_file(path: Path) -> Path | None:
    if path.is_file() and path.suffix == '.mcap':
        return path
    if path.is_dir():
        files = sorted(path.glob('*.mcap'))
        return files[0] if files else None
    return None


def inspect_bag(path: str | Path) -> BagStream:
    """Open a bag far enough to list its topics; BagError if it is not a usable bag."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    problem = bag_path_problem(path)       # a FIFO would block every reader, a device never end
    if problem is not None:
        raise BagError(problem)
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        mcap = _mcap_file(path)
        if mcap is None:
            raise BagError(f'{path}: not a rosbag2 directory (no metadata.yaml, no .mcap file)')
        # a recorder that was killed never wrote metadata.yaml: its MCAP file holds the data
        return BagStream(path, _mcap_topics(mcap), warnings=[
            f'{path}: no metadata.yaml (a recording that did not end cleanly?); reading {mcap.name} directly'])
    summary = _summary(path)
    if summary is not None:
        return BagStream(path, {t: ty for t, ty in summary.channels.values()}, summary=summary)
    try:
        reader = _any_reader(path)
        return BagStream(path, {c.topic: c.msgtype for c in reader.connections}, reader=reader, cdr=reader.is2)
    except Exception as exc:  # rosbags raises several types; all mean "cannot open"
        if ros1_salvage.is_ros1_bag(path):
            return _ros1_stream(path, exc)
        mcap = _mcap_file(path)
        if mcap is None:
            raise BagError(f'{path}: not a readable bag ({_one_line(exc)})') from None
        topics = _mcap_topics(mcap)
        return BagStream(path, topics, warnings=[f'{mcap}: {_one_line(exc)}; reading what is readable'])


def _ros1_stream(path: Path, exc: Exception) -> BagStream:
    """A ROS 1 bag rosbags cannot open (no index: cut short), read record by record."""
    found, _ = ros1_salvage.topics(path)
    if not found:
        raise BagError(f'{path}: not a readable bag ({_one_line(exc)}; no complete connection record in it)')
    return BagStream(path, found, cdr=False, warnings=[
        f'{path}: rosbags cannot open it ({_one_line(exc)}); reading its records in order'])


def _summary(path: Path) -> McapSummary | None:
    """The summary of a rosbag2 MCAP bag of one file (a directory with metadata.yaml, or the
    file), if it is intact and every channel is CDR; else None (rosbags reads the bag)."""
    if path.is_dir():
        files = sorted(path.glob('*.mcap'))
        if len(files) != 1 or not (path / 'metadata.yaml').exists():
            return None
        path = files[0]
    elif path.suffix != '.mcap':
        return None
    summary = read_summary(path)
    if summary is None or not summary.channels or summary.foreign:
        return None
    return summary


def _one_line(exc: Exception) -> str:
    return ' '.join(str(exc).split()) or type(exc).__name__


def _mcap_records(path: Path, stream: BagStream | None = None) -> Iterator[tuple[str, str, Message]]:
    """(topic, schema name, message record) straight off the file, stopping at the first damage."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with path.open('rb') as fh:
        records = StreamReader(fh, validate_crcs=True).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception as exc:
                if stream is not None:
                    stream.warnings.append(f'{path}: stopped at a damaged or missing record '
                                           f'({_one_line(exc)}); used the {stream.messages_read} messages before it')
                return
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ''))
            elif isinstance(rec, Message) and rec.channel_id in channels:
                topic, schema = channels[rec.channel_id]
                yield topic, schema, rec


def _mcap_topics(path: Path) -> dict[str, str]:
    topics: dict[str, str] = {}
    for topic, schema, _ in _mcap_records(path):
        topics.setdefault(topic, schema)
        if len(topics) >= 64:
            break
    if not topics:
        raise BagError(f'{path}: not a readable MCAP file (no complete message in it)')
    return topics


def messages(stream: BagStream, topics: set[str], raw_topics: frozenset[str] = frozenset()
             ) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, deserialised message) of the chosen topics, in order.

    Messages of ``raw_topics`` come as their serialised bytes (for a faster parser)."""
    if not stream.warnings and stream.reader is None:
        try:
            stream.reader = _any_reader(stream.path)
        except Exception as exc:  # noqa: BLE001 -- a damaged schema or index: read what is readable
            stream.warnings.append(f'{stream.path}: {_one_line(exc)}; reading what is readable')
    if not stream.warnings:
        reader = stream.reader              # opened once (its metadata parse is slow), read in passes
        conns = [c for c in reader.connections if c.topic in topics]
        it = reader.messages(connections=conns)
        while True:
            try:
                conn, t, raw = next(it)
                msg = raw if conn.topic in raw_topics else reader.deserialize(raw, conn.msgtype)
            except StopIteration:
                return
            except Exception as exc:  # a damaged chunk or message: keep what came before it
                stream.warnings.append(f'{stream.path}: stopped at a damaged record ({_one_line(exc)}); '
                                       f'used the {stream.messages_read} messages before it')
                return
            stream.messages_read += 1
            yield conn.topic, t, msg
    yield from _salvage(stream, topics, raw_topics)


def _salvage(stream: BagStream, topics: set[str], raw_topics: frozenset[str]) -> Iterator[tuple[str, int, Any]]:
    if not stream.cdr and ros1_salvage.is_ros1_bag(stream.path):
        yield from _ros1_messages(stream, topics)
        return
    path = _mcap_file(stream.path)
    if path is None:    # a damaged sqlite3 or ROS 1 bag: no MCAP file to read up to its last complete record
        raise BagError(f'{stream.path}: cannot be read again past its damage (only an MCAP file can be): '
                       f'{stream.warnings[0]}')
    for topic, schema, rec in _mcap_records(path, stream):
        if topic in topics:
            stream.messages_read += 1
            data = rec.data if topic in raw_topics else typestore().deserialize_cdr(rec.data, schema)
            yield topic, rec.log_time, data


def _ros1_messages(stream: BagStream, topics: set[str]) -> Iterator[tuple[str, int, Any]]:
    """The readable messages of a ROS 1 bag, record by record up to its first damage; where it
    stopped is one warning (the same in every pass over the bag)."""
    salvage = ros1_salvage.Ros1Salvage(stream.path)
    for message in salvage.messages(topics):
        stream.messages_read += 1
        yield message
    notes = []
    if salvage.stopped:
        notes.append(f'{stream.path}: stopped at {salvage.stopped}; used the {salvage.messages_read} messages '
                     'before it')
    if salvage.undecodable:
        notes.append(f'{stream.path}: {salvage.undecodable} messages of {", ".join(sorted(topics))} do not decode '
                     'with the bag\'s message definitions; skipped')
    stream.warnings.extend(n for n in notes if n not in stream.warnings)


def warn(text: str) -> None:
    """One warning line on stderr."""
    print(f'warning: {text}', file=sys.stderr)

