"""The robot and its range sensors: mounting poses, beam geometry and the ring YAML.

``Ring`` holds a ring as arrays (the simulator's and the kernels' form); ``SensorRing`` maps
frame ids to mounts (the mapper's form). Both come from one YAML parser, :func:`parse_ring`.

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
shipped in ``sonar_fusion_common/rings/``: ``sim_ring8`` (the simulator's default ring),
``pioneer_p3dx`` (front and rear rings, ARIA's p3dx mounting values), ``nomad200`` (16 sonars
at 22.5 degrees on a 0.225 m radius).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

ROBOT_RADIUS = 0.25          # Nomad-200-like cylinder (m)
POLAROID_MIN_RANGE = 0.15    # m (datasheet: 6 in)
POLAROID_MAX_RANGE = 10.0    # m (datasheet: 35 ft = 10.7 m; the usual rounded figure)
POLAROID_FOV = math.radians(30.0)
PRESETS = ('sim_ring8', 'pioneer_p3dx', 'nomad200')


@dataclass(frozen=True, eq=False)
class Ring:
    """Range sensors on a robot: one row per sensor.

    ``mounts`` is (S, 3): x, y, yaw of each sensor in the base frame (REP-103: x forward,
    y left, yaw counter-clockwise); ``fov`` the full cone angle (rad); ranges in metres.
    """

    mounts: np.ndarray
    fov: np.ndarray
    min_range: np.ndarray
    max_range: np.ndarray
    frame_ids: tuple[str, ...]
    robot_radius: float = ROBOT_RADIUS

    def __post_init__(self) -> None:
        n = len(self.frame_ids)
        if n == 0:
            raise ValueError('ring: a ring needs at least one sensor (got an empty ring)')
        for name in ('mounts', 'fov', 'min_range', 'max_range'):
            value = getattr(self, name)
            if len(value) != n:
                raise ValueError(f'ring: {name} has {len(value)} rows for {n} sensors')
            if not np.all(np.isfinite(value)):
                raise ValueError(f'ring: {name} must be finite')
        if np.any(self.fov <= 0) or np.any(self.fov > math.pi):
            raise ValueError('ring: fov must be in (0, pi] radians')
        if np.any(self.min_range < 0) or np.any(self.max_range < self.min_range):
            raise ValueError('ring: need 0 <= min_range <= max_range')
        if not self.robot_radius >= 0:
            raise ValueError('ring: robot_radius must be >= 0')

    def __len__(self) -> int:
        return len(self.frame_ids)

    def to_dict(self) -> dict:
        """A sensor-ring mapping (frame_id -> x, y, yaw, fov, min_range, max_range), YAML-ready."""
        return {'robot_radius': float(self.robot_radius), 'sensors': [
            {'frame_id': f, 'x': float(m[0]), 'y': float(m[1]), 'yaw': float(m[2]), 'fov': float(fv),
             'min_range': float(lo), 'max_range': float(hi)}
            for f, m, fv, lo, hi in zip(self.frame_ids, self.mounts, self.fov, self.min_range, self.max_range,
                                        strict=True)]}

    @classmethod
    def from_dict(cls, spec: dict) -> Ring:
        """Inverse of :meth:`to_dict` (a ring YAML's mapping, read by :func:`parse_ring`);
        fov/min_range/max_range default to the Polaroid values."""
        return parse_ring(spec, 'ring').to_ring()


def make_ring(count: int = 8, *, mount_radius: float = ROBOT_RADIUS, first_yaw: float = 0.0,
              yaws: list[float] | None = None, fov: float = POLAROID_FOV,
              min_range: float = POLAROID_MIN_RANGE, max_range: float = POLAROID_MAX_RANGE,
              robot_radius: float = ROBOT_RADIUS, frame_format: str = 'sonar_{i}_link') -> Ring:
    """Sensors on the robot's perimeter, facing outwards.

    By default ``count`` sensors evenly spaced from ``first_yaw`` (sensor i at first_yaw + i*2pi/count);
    ``yaws`` gives explicit angles instead. Every sensor sits at ``mount_radius`` along its own yaw.
    """
    if yaws is None:
        if count < 1:
            raise ValueError(f'count: a ring needs at least one sensor, got {count}')
        yaws = [first_yaw + 2.0 * math.pi * i / count for i in range(count)]
    if len(yaws) == 0:
        raise ValueError('yaws: a ring needs at least one sensor (got an empty list)')
    if not mount_radius >= 0:
        raise ValueError(f'mount_radius must be >= 0, got {mount_radius}')
    yaw = np.asarray(yaws, dtype=float)
    mounts = np.stack([mount_radius * np.cos(yaw), mount_radius * np.sin(yaw), yaw], axis=1)
    n = len(yaw)
    return Ring(mounts=mounts, fov=np.full(n, float(fov)), min_range=np.full(n, float(min_range)),
                max_range=np.full(n, float(max_range)),
                frame_ids=tuple(frame_format.format(i=i) for i in range(n)), robot_radius=robot_radius)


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
    robot_radius: float = ROBOT_RADIUS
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

    def to_ring(self) -> Ring:
        """The sonars as a :class:`Ring` (a missing fov/min_range/max_range: the Polaroid value)."""
        def column(key: str, default: float) -> np.ndarray:
            values = (getattr(m, key) for m in self.mounts.values())
            return np.array([default if v is None else v for v in values], dtype=np.float64)

        return Ring(mounts=self.mount_array(), fov=column('fov', POLAROID_FOV),
                    min_range=column('min_range', POLAROID_MIN_RANGE),
                    max_range=column('max_range', POLAROID_MAX_RANGE), frame_ids=tuple(self.mounts),
                    robot_radius=self.robot_radius)

    def mount_array(self, lasers: bool = False) -> np.ndarray:
        """(S, 3) x, y, yaw of the sensors (or the lasers) in file order."""
        mounts = self.lasers if lasers else self.mounts
        return np.array([[m.x, m.y, m.yaw] for m in mounts.values()], dtype=np.float64).reshape(-1, 3)


def preset_path(name: str) -> Path:
    """Path of a shipped ring preset."""
    return Path(str(resources.files('sonar_fusion_common') / 'rings' / f'{name}.yaml'))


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
    try:
        radius = float(spec.get('robot_radius', ROBOT_RADIUS))
    except (TypeError, ValueError):
        radius = math.nan
    if not (math.isfinite(radius) and radius >= 0.0):
        raise ValueError(f'{source}: robot_radius must be a finite number >= 0 (metres), got '
                         f'{spec.get("robot_radius")!r}')
    return SensorRing(mounts=mounts, robot_radius=radius, source=source, topics=topics, lasers=lasers)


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
            values = {k: s[k] for k in ('x', 'y', 'yaw')}
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f'{source}: {kind} {i} needs frame_id (or topic), x, y, yaw (metres, radians): '
                             f'{exc}') from None
        values.update({k: s[k] for k in ('fov', 'min_range', 'max_range') if s.get(k) is not None})
        for key, value in values.items():
            try:
                values[key] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f'{source}: {kind} "{frame}": {key} must be a number, got {value!r}') from None
        mount = Mount(**values)
        if s.get('topic'):
            topics[str(s['topic'])] = frame
        if frame in mounts:
            raise ValueError(f'{source}: frame_id "{frame}" appears twice')
        if not all(np.isfinite([mount.x, mount.y, mount.yaw])):
            raise ValueError(f'{source}: {kind} "{frame}" has a non-finite pose')
        problem = beam_problem(mount)
        if problem:
            raise ValueError(f'{source}: {kind} "{frame}": {problem}')
        mounts[frame] = mount
    return mounts


def beam_problem(mount: Mount) -> str | None:
    """Why a mount's beam overrides (fov, min_range, max_range) are impossible, or None."""
    fov, lo, hi = mount.fov, mount.min_range, mount.max_range
    if fov is not None and not (math.isfinite(fov) and 0.0 < fov <= math.pi):
        return f'fov must be in (0, pi] radians, got {fov:g}'
    if lo is not None and not (math.isfinite(lo) and lo >= 0.0):
        return f'min_range must be a finite number >= 0 (metres), got {lo:g}'
    if hi is not None and not (math.isfinite(hi) and hi > 0.0):
        return f'max_range must be a finite number > 0 (metres), got {hi:g}'
    if lo is not None and hi is not None and lo > hi:
        return f'min_range {lo:g} m is above max_range {hi:g} m'
    return None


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
