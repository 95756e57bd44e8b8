"""Worlds: true occupancy maps stored as map_server YAML + PGM, plus their start/goal pairs."""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from sonar_fusion_common.errors import MapFileError, UnknownWorldError
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.mapio import MapFile, load_map, save_map

BUNDLED_WORLDS = ('lab', 'hospital')
DEFAULT_WORLD = 'lab'


@dataclass(frozen=True, eq=False)
class World:
    """A true map: ``occupied[row, col]`` is True for obstacles (unknown cells count as obstacles).

    ``pairs`` holds the world's start/goal pairs as an array (n, 2, 2) of metres
    [[start_x, start_y], [goal_x, goal_y]], or an empty array when the world has none.
    """

    name: str
    geometry: GridGeometry
    occupied: np.ndarray
    known: np.ndarray
    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    source: Path | None = None

    @property
    def free(self) -> np.ndarray:
        """True for known free cells."""
        return ~self.occupied & self.known

    def true_map(self) -> np.ndarray:
        """The ideal map M_I: 1.0 on obstacles, 0.0 on free cells."""
        return self.occupied.astype(np.float64)

    def occupancy_values(self) -> np.ndarray:
        """OccupancyGrid values of the true map (100 obstacle, 0 free, -1 unknown)."""
        values = np.where(self.occupied, 100, 0).astype(np.int8)
        values[~self.known] = -1
        return values


def bundled_world_path(name: str) -> Path:
    """Path of a bundled world's YAML (``lab`` or ``hospital``)."""
    if name not in BUNDLED_WORLDS:
        raise UnknownWorldError(f'unknown world "{name}": bundled worlds are {", ".join(BUNDLED_WORLDS)}; '
                                'or give a path to a map_server YAML')
    return Path(str(resources.files('sonar_fusion_common') / 'worlds' / f'{name}.yaml'))


def pairs_path(yaml_path: Path) -> Path:
    """The sidecar file holding a world's start/goal pairs: ``<stem>_pairs.yaml``."""
    return yaml_path.with_name(yaml_path.stem + '_pairs.yaml')


def load_pairs(path: Path) -> np.ndarray:
    """Read a pairs file: a YAML mapping with ``pairs: [{start: [x, y], goal: [x, y]}, ...]``."""
    try:
        meta = yaml.safe_load(path.read_text())
        items = meta['pairs']
        pairs = np.array([[item['start'], item['goal']] for item in items], dtype=np.float64)
    except OSError as exc:
        raise MapFileError(f'{path}: cannot read pairs file ({exc.strerror})') from None
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise MapFileError(f'{path}: not a pairs file ({exc})') from None
    if pairs.size and pairs.shape[1:] != (2, 2):
        raise MapFileError(f'{path}: every pair needs start: [x, y] and goal: [x, y]')
    return pairs.reshape(-1, 2, 2)


def save_pairs(path: Path, pairs: np.ndarray, comment: str = '') -> None:
    """Write start/goal pairs (n, 2, 2) in metres."""
    items = [{'start': [round(float(p[0, 0]), 3), round(float(p[0, 1]), 3)],
              'goal': [round(float(p[1, 0]), 3), round(float(p[1, 1]), 3)]} for p in pairs]
    text = yaml.safe_dump({'pairs': items}, sort_keys=False, default_flow_style=None)
    path.write_text((f'# {comment}\n' if comment else '') + text)


def world_from_map(map_file: MapFile, name: str, source: Path | None = None) -> World:
    """Build a World from map_server values: 100 is an obstacle, -1 unknown (treated as obstacle)."""
    known = map_file.data >= 0
    occupied = (map_file.data >= 50) | ~known
    return World(name=name, geometry=map_file.geometry, occupied=occupied, known=known, source=source)


def load_world(spec: str | Path) -> World:
    """Load a bundled world by name (``lab``, ``hospital``) or any map_server YAML by path."""
    spec_str = str(spec)
    if spec_str in BUNDLED_WORLDS:
        path = bundled_world_path(spec_str)
    else:
        path = Path(spec_str)
        if path.suffix not in ('.yaml', '.yml'):
            raise UnknownWorldError(f'unknown world "{spec_str}": bundled worlds are '
                                    f'{", ".join(BUNDLED_WORLDS)}; or give a path to a map_server YAML')
    world = world_from_map(load_map(path), name=path.stem, source=path)
    side = pairs_path(path)
    if side.exists():
        world = World(name=world.name, geometry=world.geometry, occupied=world.occupied,
                      known=world.known, pairs=load_pairs(side), source=path)
    return world


def save_world(world: World, yaml_path: str | Path) -> Path:
    """Write a world as trinary map_server YAML + PGM (and its pairs file if it has pairs)."""
    path = save_map(world.occupancy_values(), world.geometry, yaml_path, mode='trinary')
    if len(world.pairs):
        save_pairs(pairs_path(path), world.pairs)
    return path
