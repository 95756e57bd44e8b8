"""sonar_fusion_msgs/EvidenceTiles to and from :mod:`fusion_mapper.evidence_tiles` (the mapper's sender and
the merger share it), and the QoS of the evidence topic."""
from __future__ import annotations

import array
import zlib
from dataclasses import dataclass

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS, DEFAULT_MAX_EXTENT_CELLS
from sonar_fusion_common.geometry import GridGeometry

from ..evidence_tiles import Snapshot, TileLayout, cells_of, check_rule, pack, unpack_into
from ..merge import MergeError

#: Reliable, volatile, the last 64 messages: a reader that falls that far behind loses messages,
#: which its sequence numbers show, and it asks for the full state (a KEEP_ALL writer would instead
#: slow the mapper down to the slowest merger).
EVIDENCE_QOS = QoSProfile(depth=64, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def _doubles(values: np.ndarray) -> array.array:
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def _ints(values: np.ndarray) -> array.array:
    out = array.array('i')
    out.frombytes(np.ascontiguousarray(values, dtype=np.int32).tobytes())
    return out


@dataclass
class Header:
    """Who sent a message and which of its messages it is."""

    robot: str
    session: int
    sequence: int
    full_state: bool


ENCODING_RAW, ENCODING_ZLIB = 0, 1      # EvidenceTiles.ENCODING_*


def to_message(msg, layout: TileLayout, snap: Snapshot, rows: np.ndarray, cols: np.ndarray, head: Header,
               compress: bool = False):
    """Fill an EvidenceTiles with the tiles (rows, cols) of ``snap`` (``compress``: zlib-packed,
    level 1); returns it."""
    g = layout.geometry
    msg.robot, msg.session, msg.sequence, msg.full_state = head.robot, head.session, head.sequence, head.full_state
    msg.rule, msg.dombi_lambda = snap.rule, float(snap.dombi_lambda)
    msg.resolution, msg.width, msg.height = float(g.resolution), int(g.width), int(g.height)
    msg.origin_x, msg.origin_y = float(g.origin_x), float(g.origin_y)
    msg.lattice_x, msg.lattice_y = float(layout.lattice[0]), float(layout.lattice[1])
    msg.tile_size, msg.layers = int(layout.size), int(snap.state.shape[0])
    state, count, visits = pack(layout, snap, rows, cols)
    msg.tile_rows, msg.tile_cols = _ints(rows), _ints(cols)
    if compress:
        raw = state.astype('<f8').tobytes() + count.astype('<i4').tobytes() + visits.astype('<i4').tobytes()
        msg.encoding = ENCODING_ZLIB
        msg.packed = array.array('B', zlib.compress(raw, 1))
    else:
        msg.encoding = ENCODING_RAW
        msg.state, msg.count, msg.visits = _doubles(state), _ints(count), _ints(visits)
    return msg


def _payload(msg, layout: TileLayout, rows: np.ndarray, cols: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(state, count, visits) of a message, unpacked; MergeError for an unknown encoding or a
    packed stream that does not hold exactly the tiles' cells (never inflated beyond them)."""
    if msg.encoding == ENCODING_RAW:
        return (np.asarray(msg.state, dtype=np.float64), np.asarray(msg.count, dtype=np.int32),
                np.asarray(msg.visits, dtype=np.int32))
    if msg.encoding != ENCODING_ZLIB:
        raise MergeError(f'unknown encoding {msg.encoding} (0 raw, 1 zlib)')
    cells = cells_of(layout, rows, cols)
    size = cells * (8 * msg.layers + 8)
    inflate = zlib.decompressobj()
    try:
        raw = inflate.decompress(bytes(msg.packed), size)
    except zlib.error as exc:
        raise MergeError(f'packed tiles: {exc}') from None
    if len(raw) != size or inflate.unconsumed_tail or not inflate.eof:
        raise MergeError(f'packed tiles: not the {size} bytes of {cells} cells of {msg.layers} layers')
    n = cells * msg.layers
    return (np.frombuffer(raw, '<f8', n), np.frombuffer(raw, '<i4', cells, 8 * n),
            np.frombuffer(raw, '<i4', cells, 8 * n + 4 * cells))


def layout_of(msg, max_extent_cells: int = DEFAULT_MAX_EXTENT_CELLS) -> TileLayout:
    """The message's grid and tiles; MergeError for a grid or tiling that cannot be, or a grid of
    more than ``max_extent_cells``."""
    if not (msg.resolution > 0 and np.isfinite(msg.resolution)) or msg.width < 1 or msg.height < 1:
        raise MergeError(f'a grid of {msg.width} x {msg.height} cells of {msg.resolution} m')
    if msg.width * msg.height > max_extent_cells:
        raise MergeError(f'a grid of {msg.width} x {msg.height} cells is larger than max_extent_cells '
                         f'({max_extent_cells})')
    if msg.tile_size < 1:
        raise MergeError(f'tile size {msg.tile_size}')
    values = (msg.origin_x, msg.origin_y, msg.lattice_x, msg.lattice_y)
    if not all(np.isfinite(values)):
        raise MergeError(f'origin or lattice not finite: {values}')
    check_rule(msg.rule, msg.layers)
    g = GridGeometry(width=int(msg.width), height=int(msg.height), resolution=float(msg.resolution),
                     origin_x=float(msg.origin_x), origin_y=float(msg.origin_y))
    layout = TileLayout(g, (float(msg.lattice_x), float(msg.lattice_y)), int(msg.tile_size))
    layout.first()           # MergeError when the lattice origin is off the grid's lattice
    return layout


def apply(msg, held: Snapshot | None, max_cells: int = DEFAULT_MAX_CELLS,
          max_extent_cells: int = DEFAULT_MAX_EXTENT_CELLS) -> tuple[Snapshot, int]:
    """The robot's evidence after the message, from what was held of it (None: nothing, or the
    message is a full state) and the number of cells written; MergeError for a message that does
    not fit (another rule or lambda than held, arrays of the wrong size, tiles of more than
    ``max_cells`` cells, a grid of more than ``max_extent_cells``)."""
    layout = layout_of(msg, max_extent_cells)
    lam = float(msg.dombi_lambda) if msg.rule == 'fuzzy_dombi' else 0.0
    if held is None or msg.full_state:
        snap = Snapshot.empty(msg.rule, lam, layout.geometry)
    else:
        if held.rule != msg.rule or held.dombi_lambda != lam:
            raise MergeError(f'rule {msg.rule} (lambda {lam:g}) after {held.rule} (lambda {held.dombi_lambda:g}) '
                             'without a full state')
        snap = held.embedded(layout.geometry)
        if snap is held:
            snap = Snapshot(held.rule, held.dombi_lambda, held.geometry, held.state, held.count, held.visits)
    rows, cols = np.asarray(msg.tile_rows, dtype=np.int32), np.asarray(msg.tile_cols, dtype=np.int32)
    if len(rows) != len(cols):
        raise MergeError(f'{len(rows)} tile rows but {len(cols)} tile columns')
    if len(rows) * layout.size ** 2 > max_cells:
        raise MergeError(f'{len(rows)} tiles of {layout.size} x {layout.size} cells: more than max_cells ({max_cells})')
    cells = unpack_into(layout, snap, rows, cols, *_payload(msg, layout, rows, cols))
    return snap, cells


def message_bytes(msg) -> int:
    """The payload's size: tile indices, state, count and visits (or their packed stream)."""
    return 4 * (len(msg.tile_rows) + len(msg.tile_cols) + len(msg.count) + len(msg.visits)) + 8 * len(msg.state) \
        + len(msg.packed)
