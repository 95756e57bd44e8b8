"""Rule switching with kept readings: the fused batches kept (up to a bound) so that a change of
rule (or lambda) re-fuses them into the new rule's grid, a little at a time, while the current
grid goes on serving and fusing."""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings

from .grids import FusionGrid


@dataclass
class RuleChange:
    """A rule switch in progress: the new rule's grid, how many kept batches are in it, and how
    many fused readings it will miss (given up, max_kept_readings, before it got them)."""

    grid: FusionGrid
    done: int = 0
    missing: int = 0


class KeptReadings:
    """The fused batches kept for re-fusion (sonar or laser), oldest first, and the rule switch
    that re-fuses them. ``most``: readings kept at most (None: every one)."""

    def __init__(self, most: int | None = None):
        self.most = most
        self.batches: list[tuple[Readings, bool]] = []     # (batch, is laser)
        self.readings = 0
        self.forgotten = 0                # fused, but no longer kept for re-fusion
        self.change: RuleChange | None = None
        self.switch_missing = 0           # fused readings the last switch's grid lacks

    def keep(self, readings: Readings, laser: bool) -> None:
        """Keep a fused batch, the oldest batches given up beyond ``most``."""
        self.batches.append((readings, laser))
        self.readings += len(readings)
        while self.most is not None and self.readings > self.most and self.batches:
            old, _ = self.batches.pop(0)
            self.readings -= len(old)
            self.forgotten += len(old)
            if self.change is not None:
                if self.change.done > 0:
                    self.change.done -= 1      # it is in the new grid already
                else:
                    self.change.missing += len(old)

    def start(self, grid: FusionGrid) -> None:
        """Begin re-fusing into ``grid`` (the new rule's, empty); a second call restarts."""
        self.change = RuleChange(grid, missing=self.forgotten)

    def step(self, seconds: float, geometry: GridGeometry,
             fuse_into: Callable[[FusionGrid, Readings, bool], object]) -> FusionGrid | None:
        """Re-fuse kept batches into the new grid for about ``seconds`` (at least one batch);
        returns the new grid (grown to ``geometry``) once every kept batch is in it, else None.
        Batches kept meanwhile are re-fused in their turn."""
        change = self.change
        if change is None:
            return None
        t0 = time.perf_counter()
        while change.done < len(self.batches):
            if change.grid.geometry != geometry:
                change.grid.grow(geometry)     # the map grew meanwhile (evidence kept exactly)
            batch, laser = self.batches[change.done]
            fuse_into(change.grid, batch, laser)
            change.done += 1
            if time.perf_counter() - t0 >= seconds:
                return None
        if change.grid.geometry != geometry:
            change.grid.grow(geometry)
        self.change = None
        self.switch_missing = change.missing
        return change.grid

    def reset(self) -> None:
        """Forget every kept batch; a switch in progress starts from nothing too."""
        if self.change is not None:
            self.change.grid.reset()
            self.change.done = self.change.missing = 0
        self.batches.clear()
        self.readings = 0
        self.forgotten = 0



