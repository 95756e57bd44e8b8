"""Read and write map_server maps (YAML + PGM), with map_server's and map_saver's semantics.

A map here is an int8 array of nav_msgs/OccupancyGrid values (0..100, -1 unknown) in
OccupancyGrid row order (row 0 at the origin, +y up); images store row 0 at the top.
"""
from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from sonar_fusion_common.errors import MapFileError
from sonar_fusion_common.geometry import GridGeometry

if TYPE_CHECKING:
    from PIL import Image

UNKNOWN = -1
TRINARY_FREE_THRESH = 0.196
MODES = ('trinary', 'scale', 'raw')


@dataclass(frozen=True)
class MapFile:
    """A map_server map: OccupancyGrid values plus its geometry and thresholds."""

    data: np.ndarray            # int8 (height, width), 0..100 or -1
    geometry: GridGeometry
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25
    mode: str = 'trinary'


def _require(meta: dict, key: str, path: Path) -> Any:  # a YAML value: any type until checked
    if key not in meta:
        raise MapFileError(f'{path}: map YAML has no "{key}" key')
    return meta[key]


def load_map(yaml_path: str | Path) -> MapFile:
    """Load a map_server YAML and its image into OccupancyGrid values.

    Follows nav2_map_server's map_io: shade = the mean of R, G, B (and of the opacity too in
    trinary mode when the image has one) over 255, occ = 1 - shade (shade when negate),
    trinary: occ > occupied_thresh -> 100, occ < free_thresh -> 0, else -1;
    scale: between the thresholds linearly 0..100; raw: the pixel value itself (0..100, else -1).
    """
    path = Path(yaml_path)
    try:
        meta = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise MapFileError(f'{path}: cannot read map YAML ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        raise MapFileError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(meta, dict):
        raise MapFileError(f'{path}: map YAML must be a mapping')
    image_name = str(_require(meta, 'image', path))
    resolution = float(_require(meta, 'resolution', path))
    origin = _require(meta, 'origin', path)
    if not (isinstance(origin, (list, tuple)) and len(origin) == 3):
        raise MapFileError(f'{path}: origin must be [x, y, yaw]')
    if abs(float(origin[2])) > 1e-9:
        raise MapFileError(f'{path}: rotated maps (origin yaw != 0) are not supported')
    negate = bool(int(meta.get('negate', 0)))
    occ_t = float(meta.get('occupied_thresh', 0.65))
    free_t = float(meta.get('free_thresh', 0.25))
    mode = str(meta.get('mode', 'trinary'))
    if mode not in MODES:
        raise MapFileError(f'{path}: unknown mode "{mode}" (expected one of {", ".join(MODES)})')
    if not 0.0 <= free_t < occ_t <= 1.0:
        raise MapFileError(f'{path}: need 0 <= free_thresh < occupied_thresh <= 1')
    image_path = Path(image_name) if Path(image_name).is_absolute() else path.parent / image_name
    from PIL import Image  # here, not at import: a command that only writes maps starts faster
    try:
        with Image.open(image_path) as img:
            shade, opaque = _shade(img, with_alpha=mode == 'trinary')
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        raise MapFileError(f'{image_path}: cannot read map image ({" ".join(str(exc).split())})') from None
    shade, opaque = shade[::-1], opaque[::-1]  # image row 0 is the top of the map
    if mode == 'raw':
        value = np.floor(shade * 255.0 + 0.5)        # std::round of a non-negative number
        data = np.where(value <= 100, value, UNKNOWN)
    else:
        occ = shade if negate else 1.0 - shade
        if mode == 'trinary':
            data = np.full(occ.shape, UNKNOWN, dtype=np.float64)
            data[occ > occ_t] = 100
            data[occ < free_t] = 0
        else:
            scaled = np.rint((occ - free_t) / (occ_t - free_t) * 100.0)
            data = np.where(occ > occ_t, 100, np.where(occ < free_t, 0, scaled))
            data[~opaque] = UNKNOWN                   # scale: a pixel that is not opaque is unknown
    geometry = GridGeometry(width=shade.shape[1], height=shade.shape[0], resolution=resolution,
                            origin_x=float(origin[0]), origin_y=float(origin[1]))
    return MapFile(data=data.astype(np.int8), geometry=geometry, occupied_thresh=occ_t,
                   free_thresh=free_t, mode=mode)


def _shade(img: Image.Image, with_alpha: bool) -> tuple[np.ndarray, np.ndarray]:
    """How bright each pixel is (0..1) and whether it is opaque, as nav2_map_server's map_io
    reads an image: the mean of the red, green and blue channels (a pure green pixel is 1/3,
    not Pillow's weighted luma), with the opacity averaged in too when ``with_alpha`` (trinary
    mode) and the image has an alpha channel; 16-bit grey images on their own scale."""
    if img.mode in ('I;16', 'I;16B', 'I;16L'):
        grey = np.asarray(img, dtype=np.float64) / 65535.0
        return grey, np.ones(grey.shape, dtype=bool)
    alpha = 'A' in img.getbands() or 'transparency' in img.info
    rgba = np.asarray(img.convert('RGBA' if alpha else 'RGB'), dtype=np.float64)
    opaque = rgba[..., 3] == 255.0 if alpha else np.ones(rgba.shape[:2], dtype=bool)
    channels = rgba if alpha and with_alpha else rgba[..., :3]
    return channels.sum(axis=-1) / channels.shape[-1] / 255.0, opaque


def write_pgm(path: Path, pixels: np.ndarray) -> None:
    """Write an 8-bit binary PGM (P5, Pillow's writer), top row first, byte-for-byte deterministic."""
    from PIL import Image
    Image.fromarray(np.ascontiguousarray(pixels, dtype=np.uint8), 'L').save(path, format='PPM')


def save_map(data: np.ndarray, geometry: GridGeometry, yaml_path: str | Path, *,
             mode: str = 'trinary', occupied_thresh: float = 0.65,
             free_thresh: float = 0.25) -> Path:
    """Write OccupancyGrid values as map_server YAML + PGM (map_saver's conventions).

    trinary: value -1 -> 205, value >= occupied_thresh*100 -> 0 (black), value <= free_thresh*100
    -> 254, else 205; raw: the value itself, -1 -> 255. Returns the YAML path.
    A trinary YAML records free_thresh 0.196 (as ROS 1's map_saver does) whatever threshold
    classified the cells: grey 205 is occ = 50/255 = 0.196..., which a loader with 0.25 would read
    as free; with 0.196 it stays unknown, so the file loads back as it was written.
    """
    if mode not in ('trinary', 'raw'):
        raise ValueError(f'mode must be "trinary" or "raw", got "{mode}"')
    data = np.asarray(data)
    if data.shape != geometry.shape:
        raise ValueError(f'data shape {data.shape} does not match the grid {geometry.shape}')
    yaml_path = Path(yaml_path)
    if yaml_path.suffix != '.yaml':
        yaml_path = yaml_path.with_suffix('.yaml')
    pgm_path = yaml_path.with_suffix('.pgm')
    values = data.astype(np.int16)
    if mode == 'trinary':
        pixels = np.full(values.shape, 205, dtype=np.uint8)
        pixels[values >= math.ceil(occupied_thresh * 100)] = 0
        pixels[(values >= 0) & (values <= math.floor(free_thresh * 100))] = 254
    else:
        pixels = np.where(values < 0, 255, values).astype(np.uint8)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(pgm_path) as tmp:
        write_pgm(tmp, pixels[::-1])
    meta = {
        'image': pgm_path.name,
        'mode': mode,
        'resolution': float(geometry.resolution),
        'origin': [float(geometry.origin_x), float(geometry.origin_y), 0.0],
        'negate': 0,
        'occupied_thresh': float(occupied_thresh),
        'free_thresh': TRINARY_FREE_THRESH if mode == 'trinary' else float(free_thresh),
    }
    with replacing(yaml_path) as tmp:
        tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path


@contextlib.contextmanager
def replacing(path: Path):
    """Write to a temporary file beside ``path``, fsync it, then rename it onto ``path``: readers
    never see half a file, and a symlink at ``path`` is replaced, never followed (the file it
    points to is left alone)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.', suffix='.tmp')
    os.fchmod(fd, 0o666 & ~_umask())    # mkstemp makes 0600: the file gets what the umask allows (0644)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with tmp_path.open('rb+') as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)


def _umask() -> int:
    """The process's umask (read by setting it and back: there is no other way)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_ROWS_AT_ONCE = 128


def probability_to_occupancy(prob: np.ndarray, unknown: np.ndarray | None = None) -> np.ndarray:
    """Map probabilities in [0, 1] to OccupancyGrid values 0..100 (rounded), -1 where unknown
    (a block of rows at a time: no whole-map float temporaries)."""
    prob = np.asarray(prob)
    values = np.empty(prob.shape, dtype=np.int8)
    flat_p = prob.reshape(-1, prob.shape[-1]) if prob.ndim > 1 else prob.reshape(1, -1)
    flat_v = values.reshape(flat_p.shape)
    for r0 in range(0, len(flat_p), _ROWS_AT_ONCE):
        block = np.clip(flat_p[r0:r0 + _ROWS_AT_ONCE].astype(np.float64), 0.0, 1.0)
        flat_v[r0:r0 + _ROWS_AT_ONCE] = np.rint(block * 100.0)
    if unknown is not None:
        values[np.asarray(unknown, dtype=bool)] = UNKNOWN
    return values
