"""Errors shared by the suite's packages."""
from __future__ import annotations


class SonarFusionError(Exception):
    """Base class of the suite's own errors."""


class MapFileError(SonarFusionError):
    """A map_server YAML or PGM file is missing, unreadable or inconsistent (names the file)."""


class UnknownWorldError(SonarFusionError):
    """A world name that is neither bundled nor a path to a map YAML."""
