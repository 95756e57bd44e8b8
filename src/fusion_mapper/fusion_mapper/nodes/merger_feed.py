"""One robot's evidence as a merger holds it: its EvidenceTiles applied in order, gaps found by
sequence number, the full state asked for and the messages that came meanwhile re-applied on it.

Tiles carry absolute values, so the order that matters is the one between a full state and the
messages after it: a full state answered as of message k is applied, then every message after k
that came while it was asked for (they hold what changed after it)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from sonar_fusion_common.extent import DEFAULT_MAX_CELLS, DEFAULT_MAX_EXTENT_CELLS

from ..evidence_tiles import Snapshot
from ..merge import Evidence, MergeError
from .evidence_wire import apply, message_bytes

#: messages kept while a full state is asked for (a robot sending 10 a second: 50 s of them)
MAX_BUFFERED = 500


@dataclass
class RobotFeed:
    """What the merger holds of one robot, and its counters."""

    name: str
    max_cells: int = DEFAULT_MAX_CELLS  # a message may carry tiles of this many cells at most
    max_extent_cells: int = DEFAULT_MAX_EXTENT_CELLS   # a robot's grid may have this many cells at most
    snap: Snapshot | None = None
    session: int = 0
    expected: int = 0                  # the next sequence number, 0 before the first message
    asking: bool = False               # a full state is asked for
    asked_at: float = 0.0
    buffered: list = field(default_factory=list)
    messages: int = 0
    tiles: int = 0
    bytes: int = 0
    cells: int = 0
    gaps: int = 0                      # full states asked for (a gap, a new session, a first message)
    full_states: int = 0               # full states applied (on the topic or answered)
    refused: int = 0
    last_refusal: str = ''
    lag_s: float = 0.0
    max_lag_s: float = 0.0
    heard_at: float = 0.0              # monotonic time of the last message
    changed: bool = False              # held evidence changed since the last merge

    def receive(self, msg, rule: str | None, lag_s: float) -> str | None:
        """Take a message from the topic; a reason when a full state must now be asked for (None:
        in order). A message of another rule than ``rule`` (the fleet's, None: not known yet) is
        refused (MergeError)."""
        self.messages += 1
        self.bytes += message_bytes(msg)
        self.lag_s, self.max_lag_s = lag_s, max(self.max_lag_s, lag_s)
        self.heard_at = time.monotonic()
        refuse_rule(msg, rule, self.name)
        if msg.session != self.session:
            reason = f'message {msg.sequence} is the first heard of its session {msg.session:x}'
        elif msg.sequence != self.expected:
            reason = f'message {msg.sequence} came after {self.expected - 1} (a gap)'
        else:
            reason = None
        self.session, self.expected = msg.session, msg.sequence + 1
        if msg.full_state:
            self._apply(msg, full=True)
            self.asking, self.buffered = False, []
            return None
        if self.asking:
            self.buffered = (self.buffered + [msg])[-MAX_BUFFERED:]
        if self.snap is not None and self.snap.rule == msg.rule:
            self._apply(msg, full=False)
        if reason is None or self.asking:
            return None
        self.gaps += 1
        return reason

    def answered(self, evidence, rule: str | None) -> bool:
        """Take the full state a robot answered with; the messages after it are applied again.
        True if one of those is missing too (the full state must be asked for again)."""
        self.asking = False
        refuse_rule(evidence, rule, self.name)
        later = [m for m in self.buffered if m.session == evidence.session and m.sequence > evidence.sequence]
        self.buffered = []
        self._apply(evidence, full=True)
        for m in later:
            self._apply(m, full=False)
        if evidence.session != self.session or self.expected <= evidence.sequence:
            self.session, self.expected = evidence.session, evidence.sequence + 1
            return False
        numbers = [m.sequence for m in later]
        return numbers != list(range(evidence.sequence + 1, self.expected))

    def _apply(self, msg, full: bool) -> None:
        snap, cells = apply(msg, None if full else self.snap, self.max_cells, self.max_extent_cells)
        self.snap = snap
        self.tiles += len(msg.tile_rows)
        self.cells += cells
        self.full_states += int(full)
        self.changed = True

    def evidence(self) -> Evidence | None:
        """The held evidence for merge.py (None before any)."""
        return None if self.snap is None else self.snap.evidence(self.name)


def refuse_rule(msg, rule: str | None, robot: str) -> None:
    """MergeError naming the robot when its evidence is not of the fleet's rule."""
    if rule is None or msg.rule == rule:
        return
    raise MergeError(f'{robot}: its evidence is {msg.rule}, the fleet map is {rule}: evidence of different rules does '
                     'not merge (map every robot with one fusion_rule); refused')
