"""Evidence files: bag_to_map's (and merge_evidence's) .npz, written and read back for merging.

An evidence file holds ``state`` (the rule's layers, :meth:`.grids.FusionGrid.evidence_layers`:
for Dempster-Shafer the three log commonalities, for Bayes L and its pending product Q),
``count`` and ``visits`` (readings and footprint visits per cell), ``map`` (P in [0, 1]),
``occupancy`` (OccupancyGrid values), ``rule``, and, since the fleet merge, ``geometry``
(width, height, resolution, origin x, origin y as float64) and ``dombi_lambda``. A mapper's
checkpoint (:mod:`.checkpoint`) is read too: its ``meta`` holds the same rule and geometry.
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sonar_fusion_common.errors import SonarFusionError
from sonar_fusion_common.geometry import GridGeometry, grid_problem
from sonar_fusion_common.mapio import probability_to_occupancy, save_map

from .grids import FusionGrid
from .merge import Evidence, MergeError, fold
from .npz_stream import Spill, npz_writer, write_layered, write_member, write_whole
from .rules import RULES


class EvidenceFileError(SonarFusionError, ValueError):
    """An evidence file that cannot be read or lacks what a merge needs (names the file)."""


def grid_outputs(grid: FusionGrid, out: Path) -> tuple[Path, Path]:
    """Write a grid's map_server YAML + PGM (trinary) and its evidence .npz at ``out`` (its
    suffix replaced); returns the two paths. The grid's per-batch marks are let go first (a
    grid that fuses again makes new ones). Every whole-map array but the occupancy is written
    MAP_ROWS rows at a time, from the grid's tiles (a campus map's state is hundreds of MB dense)."""
    grid.release_scratch()
    g = grid.geometry
    npz = out.with_suffix('.npz')
    npz.parent.mkdir(parents=True, exist_ok=True)
    occupancy = np.empty(g.shape, dtype=np.int8)
    layers = grid.evidence_layers_count()
    probabilities = Spill(npz.parent)      # the map, computed in the state's pass, written after it

    def evidence_bands() -> Iterator[np.ndarray]:
        for r0, part in grid.parts():
            probability = part.map()
            occupancy[r0:r0 + len(probability)] = probability_to_occupancy(probability, ~part.seen())
            probabilities.add(probability)
            yield part.evidence_layers(copy=False)
    try:
        with npz_writer(npz, compress=True) as zf:
            write_layered(zf, 'state', (layers, *g.shape), np.float64, evidence_bands(), npz.parent)
            write_member(zf, 'count', g.shape, np.int32, grid.bands('count'))
            write_member(zf, 'visits', g.shape, np.int32, grid.bands('visits'))
            write_member(zf, 'map', g.shape, np.float64, probabilities.chunks(np.float64))
            write_whole(zf, 'occupancy', occupancy)
            write_whole(zf, 'rule', np.array(grid.rule))
            write_whole(zf, 'geometry', np.array([g.width, g.height, g.resolution, g.origin_x, g.origin_y],
                                                 dtype=np.float64))
            write_whole(zf, 'dombi_lambda', np.array(np.float64(grid.lam)))
    finally:
        probabilities.close()
    yaml_path = save_map(occupancy, g, out.with_suffix('.yaml'))
    return yaml_path, npz


def _geometry(values: object, path: Path) -> GridGeometry:
    """The grid of a file's (width, height, resolution, origin x, origin y)."""
    try:
        w, h, res, x, y = (float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError):
        raise EvidenceFileError(f'{path}: geometry is not (width, height, resolution, origin x, origin y)') from None
    problem = grid_problem(int(w), int(h), res, x, y) if w == int(w) and h == int(h) else 'width/height not whole'
    if problem:
        raise EvidenceFileError(f'{path}: bad geometry ({problem})')
    return GridGeometry(width=int(w), height=int(h), resolution=res, origin_x=x, origin_y=y)


def _fields(path: Path) -> tuple[str, GridGeometry, float, np.ndarray, np.ndarray, np.ndarray]:
    """(rule, geometry, dombi_lambda, state, count, visits) of an evidence file or checkpoint."""
    if not path.is_file():
        raise EvidenceFileError(f'{path}: no such file')
    try:
        with np.load(path, allow_pickle=False) as data:
            names = set(data.files)
            if 'meta' in names:                     # a mapper's checkpoint
                meta = json.loads(bytes(data['meta']).decode())
                rule, lam, geometry = str(meta['rule']), float(meta['dombi_lambda']), meta['geometry']
            elif 'geometry' in names:
                rule, lam, geometry = str(data['rule']), float(data['dombi_lambda']), data['geometry']
            else:
                raise EvidenceFileError(f'{path}: no geometry in it (an evidence file of an older bag_to_map: '
                                        'run bag_to_map again to write one that merges)')
            state, count = np.asarray(data['state']), np.asarray(data['count'])
            visits = np.asarray(data['visits']) if 'visits' in names else np.zeros_like(count)
    except EvidenceFileError:
        raise
    except Exception as exc:  # noqa: BLE001 -- BadZipFile, KeyError, ValueError, OSError ...: unreadable
        reason = ' '.join(str(exc).split()) or type(exc).__name__
        raise EvidenceFileError(f'{path}: not a readable evidence file ({reason})') from None
    return rule, _geometry(geometry, path), lam, state, count, visits


def load_evidence(path: str | Path) -> Evidence:
    """An evidence file's (or a mapper checkpoint's) evidence, folded, ready for
    :func:`.merge.merge`; EvidenceFileError names the file and what is wrong."""
    path = Path(path)
    rule, geometry, lam, state, count, visits = _fields(path)
    if state.dtype != np.float64 or state.ndim != 3 or not np.issubdtype(count.dtype, np.integer) or \
            not np.issubdtype(visits.dtype, np.integer):
        raise EvidenceFileError(f'{path}: arrays of the wrong kind (state {state.dtype} {state.shape}, count '
                                f'{count.dtype}, visits {visits.dtype})')
    try:
        folded = fold(rule, state) if rule in RULES else state
        return Evidence(rule, geometry, folded, count.astype(np.int32), visits.astype(np.int32), lam, str(path))
    except IndexError:
        raise EvidenceFileError(f'{path}: a state of {state.shape[0]} layers is not a {rule} grid\'s') from None
    except MergeError as exc:
        raise EvidenceFileError(str(exc)) from None
