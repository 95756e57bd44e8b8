"""sonar_fusion_msgs/EvidenceTiles to and from :mod:`fusion_mapper.evidence_tiles` (the mapper's sender and
the merger share it), and the QoS of the evidence topic."""
from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS
from sonar_fusion_common.geometry import GridGeometry

from ..evidence_tiles import Snapshot, TileLayout, check_rule, pack, unpack_into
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


def to_message(msg, layout: TileLayout, snap: Snapshot, rows: np.ndarray, cols: np.ndarray, head: Header):
    """Fill an EvidenceTiles with the tiles (rows, cols) of ``snap``; returns it."""
    g = layout.geometry
    msg.robot, msg.session, msg.sequence, msg.full_state = head.robot, head.session, head.sequence, head.full_state
    msg.rule, msg.dombi_lambda = snap.rule, float(snap.dombi_lambda)
    msg.resolution, msg.width, msg.height = float(g.resolution), int(g.width), int(g.height)
    msg.origin_x, msg.origin_y = float(g.origin_x), float(g.origin_y)
    msg.lattice_x, msg.lattice_y = float(layout.lattice[0]), float(layout.lattice[1])
    msg.tile_size, msg.layers = int(layout.size), int(snap.state.shape[0])
    state, count, visits = pack(layout, snap, rows, cols)
    msg.tile_rows, msg.tile_cols = _ints(rows), _ints(cols)
    msg.state, msg.count, msg.visits = _doubles(state), _ints(count), _ints(visits)
    return msg


def layout_of(msg, max_cells: int = DEFAULT_MAX_CELLS) -> TileLayout:
    """The message's grid and tiles; MergeError for a grid or tiling that cannot be, or a grid of
    more than ``max_cells``."""
    if not (msg.resolution > 0 and np.isfinite(msg.resolution)) or msg.width < 1 or msg.height < 1:
        raise MergeError(f'a grid of {msg.width} x {msg.height} cells of {msg.resolution} m')
    if msg.width * msg.height > max_cells:
        raise MergeError(f'a grid of {msg.width} x {msg.height} cells is larger than max_cells ({max_cells})')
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


def apply(msg, held: Snapshot | None, max_cells: int = DEFAULT_MAX_CELLS) -> tuple[Snapshot, int]:
    """The robot's evidence after the message, from what was held of it (None: nothing, or the
    message is a full state) and the number of cells written; MergeError for a message that does
    not fit (another rule or lambda than held, arrays of the wrong size)."""
    layout = layout_of(msg, max_cells)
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
    cells = unpack_into(layout, snap, np.asarray(msg.tile_rows, dtype=np.int32),
                        np.asarray(msg.tile_cols, dtype=np.int32), np.asarray(msg.state, dtype=np.float64),
                        np.asarray(msg.count, dtype=np.int32), np.asarray(msg.visits, dtype=np.int32))
    return snap, cells


def message_bytes(msg) -> int:
    """The payload's size: tile indices, state, count and visits."""
    return 4 * (len(msg.tile_rows) + len(msg.tile_cols) + len(msg.count) + len(msg.visits)) + 8 * len(msg.state)
