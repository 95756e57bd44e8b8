"""Planner error codes (the numbers of Nav2's ComputePathToPose) and the exception that carries them."""
from __future__ import annotations

import enum

from sonar_fusion_common.errors import SonarFusionError


class PlanError(enum.IntEnum):
    """Result codes of a planning request: the values of nav2_msgs/action/ComputePathToPose in
    Jazzy, so a Nav2 user reads them as from the planner server. Checks run in this order (the
    action's note: the priority of the errors follows the message's order)."""

    NONE = 0
    UNKNOWN = 200             # e.g. no map received yet
    INVALID_PLANNER = 201
    TF_ERROR = 202            # start or goal in a frame other than the map's (no transform here)
    START_OUTSIDE_MAP = 203   # also a start that is not a finite point
    GOAL_OUTSIDE_MAP = 204
    START_OCCUPIED = 205
    GOAL_OCCUPIED = 206       # and nothing reachable within the request's tolerance
    TIMEOUT = 207
    NO_VALID_PATH = 208


class PlanningError(SonarFusionError):
    """A planning request failed; ``code`` says why and the message names the offending cell or point."""

    def __init__(self, code: PlanError, message: str) -> None:
        super().__init__(f'{PlanError(code).name}: {message}')
        self.code = PlanError(code)
        self.message = message
