"""Reading bags in passes: a damaged bag that is not MCAP ends in a BagError, not a traceback."""
from __future__ import annotations

import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from fusion_mapper.bag_replay import BagError, inspect_bag, messages, typestore

UINT64 = 'std_msgs/msg/UInt64'


def test_a_damaged_sqlite3_bag_reads_up_to_the_damage_then_raises_bag_error(tmp_path):
    ts = typestore()
    writer = Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.SQLITE3)
    with writer:
        conn = writer.add_connection('/x', UINT64, typestore=ts)
        writer.write(conn, 1, ts.serialize_cdr(ts.types[UINT64](data=7), UINT64))
        writer.write(conn, 2, b'\x00\x01')          # not CDR: the reader stops here
    stream = inspect_bag(tmp_path / 'bag')
    try:
        first = list(messages(stream, {'/x'}))
        assert [(topic, t, msg.data) for topic, t, msg in first] == [('/x', 1, 7)]
        assert len(stream.warnings) == 1 and 'damaged record' in stream.warnings[0]
        with pytest.raises(BagError, match='cannot be read again past its damage'):
            list(messages(stream, {'/x'}))        # a second pass has no MCAP file to salvage from
    finally:
        stream.close()
