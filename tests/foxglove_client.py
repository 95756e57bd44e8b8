"""A Foxglove WebSocket client for the view tests (``websockets``, a maintained client package):
connect, wait for the channels to be advertised, subscribe to all, then receive (topic, payload)
pairs; and readers of the protobuf messages it gets (the wire format, the field numbers checked
against foxglove-sdk's encoder in tests/test_view.py)."""
from __future__ import annotations

import asyncio
import json
import re
import struct
from collections.abc import Iterable

import numpy as np

TIMEOUT = 300.0                  # a loaded machine, a cold numba cache: generous, and never a fixed wait
# the Foxglove WebSocket protocol's subprotocols: the published one, and the name foxglove-sdk 0.30's
# server insists on (it refuses a handshake offering only foxglove.websocket.v1); the frames are the same
SUBPROTOCOLS = ('foxglove.websocket.v1', 'foxglove.sdk.v1')
GRID_FIELDS = {'frame_id': 2, 'column_count': 4, 'row_stride': 6, 'cell_stride': 7, 'data': 9}
# SceneUpdate.entities 2; SceneEntity.metadata 6, lines 11; LinePrimitive points 5, color 6, colors 7; Point3 x 1 y 2;
# Color r 1 g 2 b 3 a 4 (fixed64 doubles)
SCENE_FIELDS = {'entities': 2, 'metadata': 6, 'lines': 11, 'points': 5, 'color': 6, 'colors': 7}


class FoxgloveClient:
    """One connection: ``async with FoxgloveClient(url, wanted) as client`` connects, waits until
    every topic of ``wanted`` is advertised and subscribes to every advertised channel;
    :meth:`receive` gives the next message as (topic, payload)."""

    def __init__(self, url: str, wanted: Iterable[str]) -> None:
        self.url, self.wanted = url, set(wanted)
        self.channels: dict[int, dict] = {}       # channel id -> its advertisement
        self._subs: dict[int, dict] = {}          # subscription id -> channel
        self._ws = None
        self._connection = None

    async def __aenter__(self) -> FoxgloveClient:
        import websockets
        self._connection = websockets.connect(self.url, subprotocols=list(SUBPROTOCOLS), max_size=None,
                                              open_timeout=TIMEOUT, proxy=None)
        self._ws = await self._connection.__aenter__()
        assert self._ws.subprotocol in SUBPROTOCOLS
        while self.wanted - self.topics():
            msg = json.loads(await asyncio.wait_for(self._ws.recv(), TIMEOUT))
            if msg['op'] == 'advertise':
                self.channels.update({c['id']: c for c in msg['channels']})
        self._subs = dict(enumerate(self.channels.values()))
        await self._ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': k, 'channelId': c['id']} for k, c in self._subs.items()]}))
        return self

    async def __aexit__(self, *exc) -> None:
        assert self._connection is not None
        await self._connection.__aexit__(*exc)

    def topics(self) -> set[str]:
        """The topics advertised so far."""
        return {c['topic'] for c in self.channels.values()}

    def schemas(self) -> dict[str, str]:
        """Topic -> schema name of every advertised channel."""
        return {c['topic']: c['schemaName'] for c in self.channels.values()}

    async def receive(self) -> tuple[str, bytes]:
        """The next MessageData frame's (topic, payload); text frames (status, advertisements
        of others) are skipped. Waits at most TIMEOUT."""
        assert self._ws is not None
        while True:
            data = await asyncio.wait_for(self._ws.recv(), TIMEOUT)
            if isinstance(data, str):
                continue
            assert data[0] == 0x01                       # MessageData: subscription id, receive time, payload
            sub, = struct.unpack_from('<I', data, 1)
            return self._subs[sub]['topic'], bytes(data[13:])


async def line(proc: asyncio.subprocess.Process, pattern: str, seen: list[str]) -> re.Match:
    """The first line of the process's stdout matching ``pattern`` (every line read goes to ``seen``)."""
    assert proc.stdout is not None
    while True:
        raw = await proc.stdout.readline()
        if not raw:
            raise AssertionError(f'the process ended before printing {pattern!r}:\n' + ''.join(seen))
        seen.append(raw.decode())
        match = re.search(pattern, seen[-1])
        if match:
            return match


# -- a minimal protobuf reader ------------------------------------------------------------------
def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def protobuf_fields(buf: bytes) -> dict[int, list]:
    """Field number -> its values (ints for varints and fixed32, bytes for the others)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 5:                                  # fixed32 (the Grid's counts and strides)
            value, i = int.from_bytes(buf[i:i + 4], 'little'), i + 4
        else:
            raise ValueError(f'wire type {wire}')
        out.setdefault(number, []).append(value)
    return out


def grid_cells(payload: bytes) -> tuple[str, np.ndarray]:
    """A foxglove.Grid's frame and its int8 cells as rows."""
    f = protobuf_fields(payload)
    width = f[GRID_FIELDS['column_count']][0]
    assert f[GRID_FIELDS['row_stride']][0] == width and f[GRID_FIELDS['cell_stride']][0] == 1
    cells = np.frombuffer(f[GRID_FIELDS['data']][0], dtype=np.int8)
    return f[GRID_FIELDS['frame_id']][0].decode(), cells.reshape(-1, width)


def _double(fields: dict[int, list], number: int) -> float:
    raw = fields.get(number)
    return float(np.frombuffer(raw[0], dtype='<f8')[0]) if raw else 0.0


def _rgba(buf: bytes) -> tuple[float, float, float, float]:
    f = protobuf_fields(buf)
    r, g, b, a = (_double(f, k) for k in (1, 2, 3, 4))
    return r, g, b, a


def scene_metadata(payload: bytes) -> dict[str, str]:
    """A foxglove.SceneUpdate's entities' metadata (SceneEntity.metadata 6: KeyValuePair key 1, value 2)."""
    out = {}
    for entity in protobuf_fields(payload).get(SCENE_FIELDS['entities'], []):
        for raw in protobuf_fields(entity).get(SCENE_FIELDS['metadata'], []):
            f = protobuf_fields(raw)
            out[f[1][0].decode()] = f.get(2, [b''])[0].decode()
    return out


def scene_lines(payload: bytes) -> list[dict]:
    """A foxglove.SceneUpdate's line primitives (of every entity): each its ``points`` (n, 2),
    its ``color`` (r, g, b, a; None if it has per-point colours) and ``colors`` (one per point)."""
    out = []
    for entity in protobuf_fields(payload).get(SCENE_FIELDS['entities'], []):
        for raw in protobuf_fields(entity).get(SCENE_FIELDS['lines'], []):
            f = protobuf_fields(raw)
            points = [protobuf_fields(p) for p in f.get(SCENE_FIELDS['points'], [])]
            xy = np.array([[_double(p, 1), _double(p, 2)] for p in points]).reshape(-1, 2)
            color = f.get(SCENE_FIELDS['color'])
            out.append({'points': xy, 'color': _rgba(color[0]) if color else None,
                        'colors': [_rgba(c) for c in f.get(SCENE_FIELDS['colors'], [])]})
    return out
