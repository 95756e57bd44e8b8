"""Sensor rings for the mapper: frame_id -> mounting pose (x, y, yaw in the base frame).

A ring YAML looks like::

    robot_radius: 0.25            # optional
    sensors:
      - {frame_id: sonar_0_link, x: 0.25, y: 0.0, yaw: 0.0}       # metres, radians
      - {frame_id: sonar_1_link, x: 0.177, y: 0.177, yaw: 0.785, fov: 0.5236, min_range: 0.15, max_range: 5.0}

fov / min_range / max_range are optional overrides of what each Range message says. Laser
scanners go in a list of their own, ``lasers:`` (frame_id, x, y, yaw), so that no sonar reading
is ever taken for a laser's. A driver that
leaves frame_id empty is served by naming the sensor's topic instead (``topic: /sonar/front``,
with or without a frame_id). A leading '/' (ROS 1 style frame ids) does not matter. Presets
shipped in ``fusion_mapper/rings/``: ``sim_ring8`` (the simulator's default ring),
``pioneer_p3dx`` (front and rear rings, ARIA's p3dx mounting values), ``nomad200`` (16 sonars
at 22.5 degrees on a 0.225 m radius).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

PRESETS = ('sim_ring8', 'pioneer_p3dx', 'nomad200')


@dataclass(frozen=True)
class Mount:
    """One sensor's pose in the base frame and optional beam overrides (None: from the message)."""

    x: float
    y: float
    yaw: float
    fov: float | None = None
    min_range: float | None = None
    max_range: float | None = None


@dataclass(frozen=True, eq=False)
class SensorRing:
    """frame_id -> Mount, in the order of the file."""

    mounts: dict[str, Mount]
    robot_radius: float = 0.25
    source: str = ''
    topics: dict[str, str] = field(default_factory=dict)    # topic -> key in mounts (drivers without frame_id)
    lasers: dict[str, Mount] = field(default_factory=dict)  # frame_id -> mount of each laser scanner

    def index(self, lasers: bool = False) -> dict[str, int]:
        """frame_id -> row of :meth:`mount_array` (each frame also without a leading '/'); of the
        sonars, or of the lasers."""
        index = {f: i for i, f in enumerate(self.lasers if lasers else self.mounts)}
        for f, i in list(index.items()):
            index.setdefault(f.lstrip('/'), i)
        return index

    def mount_array(self, lasers: bool = False) -> np.ndarray:
        """(S, 3) x, y, yaw of the sensors (or the lasers) in file order."""
        mounts = self.lasers if lasers else self.mounts
        return np.array([[m.x, m.y, m.yaw] for m in mounts.values()], dtype=np.float64).reshape(-1, 3)


def preset_path(name: str) -> Path:
    """Path of a shipped ring preset."""
    return Path(str(resources.files('fusion_mapper') / 'rings' / f'{name}.yaml'))


def parse_ring(spec: dict, source: str = '') -> SensorRing:
    """A SensorRing from a parsed ring YAML mapping; ValueError names the problem."""
    if not isinstance(spec, dict) or not (isinstance(spec.get('sensors'), list) and spec['sensors']
                                          or isinstance(spec.get('lasers'), list) and spec['lasers']):
        raise ValueError(f'{source}: a sensor ring needs a non-empty "sensors" (or "lasers") list')
    topics: dict[str, str] = {}
    mounts = _parse_mounts(spec.get('sensors') or [], 'sensor', source, topics)
    lasers = _parse_mounts(spec.get('lasers') or [], 'laser', source, topics)
    both = set(mounts) & set(lasers)
    if both:
        raise ValueError(f'{source}: frame_id "{sorted(both)[0]}" is both a sensor and a laser')
    return SensorRing(mounts=mounts, robot_radius=float(spec.get('robot_radius', 0.25)), source=source,
                      topics=topics, lasers=lasers)


def _parse_mounts(entries: list, kind: str, source: str, topics: dict[str, str]) -> dict[str, Mount]:
    """frame_id -> Mount of a "sensors" or "lasers" list (topics of frame-less drivers into ``topics``)."""
    if not isinstance(entries, list):
        raise ValueError(f'{source}: "{kind}s" must be a list')
    mounts: dict[str, Mount] = {}
    for i, s in enumerate(entries):
        try:
            if not (s.get('frame_id') or s.get('topic')):
                raise KeyError('frame_id')
            frame = str(s.get('frame_id') or s['topic'])
            mount = Mount(float(s['x']), float(s['y']), float(s['yaw']),
                          *(None if s.get(k) is None else float(s[k]) for k in ('fov', 'min_range', 'max_range')))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f'{source}: {kind} {i} needs frame_id (or topic), x, y, yaw (metres, radians): '
                             f'{exc}') from None
        if s.get('topic'):
            topics[str(s['topic'])] = frame
        if frame in mounts:
            raise ValueError(f'{source}: frame_id "{frame}" appears twice')
        if not all(np.isfinite([mount.x, mount.y, mount.yaw])):
            raise ValueError(f'{source}: {kind} "{frame}" has a non-finite pose')
        mounts[frame] = mount
    return mounts


def load_ring(spec: str) -> SensorRing:
    """A preset by name or a ring YAML by path."""
    path = preset_path(spec) if spec in PRESETS else Path(spec)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        known = ', '.join(PRESETS)
        raise ValueError(f'sensor ring "{spec}": not a preset ({known}) nor a readable YAML ({exc.strerror})') \
            from None
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML ({exc})') from None
    return parse_ring(data, str(path))
