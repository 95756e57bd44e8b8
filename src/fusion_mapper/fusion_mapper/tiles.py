"""The grids' storage: cells in tiles of TILE x TILE, tile after tile, memory only where seen.

A grid of ``rows`` x ``cols`` cells is cut into tiles of TILE x TILE cells (the last row and
column of tiles padded); tile (tr, tc) holds TILE_CELLS consecutive cells, row by row, at
position ``(tr * tcols + tc) * TILE_CELLS``. So the cells near each other on the map are near
each other in memory (a 30 m ray across a campus map touches a few kilobytes per tile instead
of one cache line per row), and an array of tiles made by ``np.zeros`` takes memory only in the
tiles that were written: the system gives a block of zeros its pages when they are first
written (a tile of float64 is two pages, of int32 one), and reading a page never written costs
none (:func:`zeros`: numpy's own large arrays ask the system for 2 MiB pages, which would
give memory to every tile near a written one). Every layer of a grid starts at 0 (:mod:`.grids`
keeps its products with 0 read as 1).

:func:`cell_index` is the one mapping from (row, col) to position, compiled and inlined into the
kernels; the rest converts whole arrays (dense row-major ``(..., rows, cols)``) in numpy.
"""
from __future__ import annotations

import mmap

import numpy as np
from numba import njit

TILE_SHIFT = 5
TILE = 1 << TILE_SHIFT             # 32 cells a side
TILE_CELLS = TILE * TILE           # 1,024 cells: 8 KiB of float64, 4 KiB of int32
_MASK = TILE - 1
_COPY_TILES = 512               # tiles copied at once when a grid grows (4 MiB of float64)


@njit(cache=True, inline='always')
def cell_index(row, col, tcols):
    """Position of cell (row, col) in a tiled array with ``tcols`` tiles a row of tiles."""
    return (((row >> TILE_SHIFT) * tcols + (col >> TILE_SHIFT)) << (2 * TILE_SHIFT)) | \
        ((row & _MASK) << TILE_SHIFT) | (col & _MASK)


@njit(cache=True, inline='always')
def row_part(row, tcols):
    """The part of :func:`cell_index` that depends on the row (add :func:`col_part`)."""
    return (((row >> TILE_SHIFT) * tcols) << (2 * TILE_SHIFT)) | ((row & _MASK) << TILE_SHIFT)


@njit(cache=True, inline='always')
def col_part(col):
    """The part of :func:`cell_index` that depends on the column."""
    return ((col >> TILE_SHIFT) << (2 * TILE_SHIFT)) | (col & _MASK)


@njit(cache=True, inline='always')
def along_index(base, along, tcols, by_rows):
    """Position of the cell ``along`` a line whose own part is ``base`` (:func:`row_part` of a
    row, walked along its columns, or :func:`col_part` of a column, walked along its rows)."""
    return base + (col_part(along) if by_rows else row_part(along, tcols))


def zeros(shape: int | tuple[int, ...], dtype: type | np.dtype) -> np.ndarray:
    """A zeroed array whose memory the system gives page by page as it is first written: an
    anonymous mapping in pages of 4 KiB (no transparent huge pages), so a tiled array takes memory
    for the tiles written alone."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    count = int(np.prod(shape))
    nbytes = count * np.dtype(dtype).itemsize
    if nbytes < 1 << 20:
        return np.zeros(shape, dtype)
    buffer = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    if hasattr(mmap, 'MADV_NOHUGEPAGE'):
        buffer.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(buffer, dtype=dtype, count=count).reshape(shape)


def tile_counts(shape: tuple[int, int]) -> tuple[int, int]:
    """(rows, columns) of tiles of a grid of ``shape`` cells."""
    return -(-shape[0] // TILE), -(-shape[1] // TILE)


def tiled_size(shape: tuple[int, int]) -> int:
    """Cells of the tiled array of a grid of ``shape`` (its tiles, padding included)."""
    tr, tc = tile_counts(shape)
    return tr * tc * TILE_CELLS


def indices(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Tiled positions of cells (rows, cols) of a grid of ``shape`` (numpy, int64)."""
    tcols = tile_counts(shape)[1]
    r = np.asarray(rows, dtype=np.int64)
    c = np.asarray(cols, dtype=np.int64)
    return (((r >> TILE_SHIFT) * tcols + (c >> TILE_SHIFT)) << (2 * TILE_SHIFT)) | ((r & _MASK) << TILE_SHIFT) | \
        (c & _MASK)


def from_flat(flat: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Tiled positions of row-major flat indices of a grid of ``shape``."""
    flat = np.asarray(flat, dtype=np.int64)
    return indices(flat // shape[1], flat % shape[1], shape)


def _blocks(tiled: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A view (..., tile rows, tile cols, TILE, TILE) of a tiled array."""
    tr, tc = tile_counts(shape)
    return tiled.reshape(tiled.shape[:-1] + (tr, tc, TILE, TILE))


def to_dense(tiled: np.ndarray, shape: tuple[int, int], row0: int = 0, row1: int | None = None) -> np.ndarray:
    """Rows [row0, row1) of a tiled array (..., cells) as a dense row-major copy (..., rows, cols).
    Tiles never written are read as zeros without taking memory."""
    row1 = shape[0] if row1 is None else min(row1, shape[0])
    t0, t1 = row0 // TILE, -(-row1 // TILE)
    part = _blocks(tiled, shape)[..., t0:t1, :, :, :]
    lead = part.shape[:-4]
    dense = np.swapaxes(part, -3, -2).reshape(lead + ((t1 - t0) * TILE, part.shape[-3] * TILE))
    return np.ascontiguousarray(dense[..., row0 - t0 * TILE:row1 - t0 * TILE, :shape[1]])


def write_dense(tiled: np.ndarray, dense: np.ndarray, only_nonzero: bool = True) -> None:
    """Put a dense (..., rows, cols) array into the tiled array ``tiled`` (..., cells) of the same
    grid. ``only_nonzero``: tiles all zero in ``dense`` (over every leading layer) are left as they
    are, so a mostly empty map takes no memory for them (``tiled`` must hold zeros there)."""
    shape = dense.shape[-2:]
    tr, tc = tile_counts(shape)
    lead = dense.shape[:-2]
    padded = np.zeros(lead + (tr * TILE, tc * TILE), dtype=tiled.dtype)
    padded[..., :shape[0], :shape[1]] = dense
    blocks = np.swapaxes(padded.reshape(lead + (tr, TILE, tc, TILE)), -3, -2)   # (..., tr, tc, TILE, TILE)
    target = _blocks(tiled, shape)
    if not only_nonzero:
        target[...] = blocks
        return
    nonzero = blocks.reshape(lead + (tr, tc, TILE_CELLS)).any(axis=-1)
    for _ in lead:
        nonzero = nonzero.any(axis=0)
    rr, cc = np.nonzero(nonzero)
    target[..., rr, cc, :, :] = blocks[..., rr, cc, :, :]


def used_tiles(*tiled: np.ndarray) -> np.ndarray:
    """Flat indices of the tiles holding anything non-zero in any of ``tiled`` (each (..., cells))."""
    used = None
    for array in tiled:
        t = array.reshape(-1, array.shape[-1] // TILE_CELLS, TILE_CELLS).any(axis=(0, 2))
        used = t if used is None else used | t
    return np.flatnonzero(used) if used is not None else np.zeros(0, dtype=np.int64)


def regrid(tiled: np.ndarray, old: tuple[int, int], new: tuple[int, int], offset: tuple[int, int]) -> np.ndarray:
    """A new tiled array of a grid of ``new`` cells holding the old grid's cells at (row +
    offset[0], col + offset[1]); only tiles holding anything are copied, a layer at a time, and
    each old layer's memory is given back once copied (``tiled`` reads as zeros afterwards: it is
    consumed), so growing costs one layer's memory, not a second grid. Offsets of whole tiles move
    tiles as they are."""
    dr, dc = offset
    out = zeros(tiled.shape[:-1] + (tiled_size(new),), tiled.dtype)
    used = used_tiles(tiled)
    otc = tile_counts(old)[1]
    tr, tc = used // otc, used % otc
    for layer in np.ndindex(tiled.shape[:-1]):
        src = _blocks(tiled[layer], old)
        dst = _blocks(out[layer], new)
        for k in range(0, len(used), _COPY_TILES):          # a few MB of temporaries at a time
            r, c = tr[k:k + _COPY_TILES], tc[k:k + _COPY_TILES]
            if dr % TILE == 0 and dc % TILE == 0:
                dst[r + dr // TILE, c + dc // TILE] = src[r, c]
                continue
            # each cell of these tiles at its new position (the padding past the old grid left out)
            rows = (r * TILE)[:, None, None] + np.arange(TILE)[None, :, None]
            cols = (c * TILE)[:, None, None] + np.arange(TILE)[None, None, :]
            real = (rows < old[0]) & (cols < old[1])
            rows, cols = np.broadcast_arrays(rows, cols)
            out[layer][indices(rows[real] + dr, cols[real] + dc, new)] = src[r, c][real]
        give_back(tiled[layer])
    return out


def give_back(part: np.ndarray) -> None:
    """Return the memory of ``part``, a contiguous piece of an array made by :func:`zeros`, to the
    system (it reads as zeros afterwards); nothing for other arrays."""
    mapping, base = None, part  # type: tuple[mmap.mmap | None, object]
    while base is not None and mapping is None:
        if isinstance(base, memoryview) and isinstance(base.obj, mmap.mmap):
            mapping = base.obj
        base = getattr(base, 'base', None)
    if mapping is None or not part.flags.c_contiguous or not hasattr(mmap, 'MADV_DONTNEED'):
        return
    start = part.__array_interface__['data'][0] - np.frombuffer(mapping, dtype=np.uint8, count=1).ctypes.data
    first = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE
    last = (start + part.nbytes) // mmap.PAGESIZE * mmap.PAGESIZE
    if last > first:
        mapping.madvise(mmap.MADV_DONTNEED, first, last - first)


def dense_used_tiles(mask: np.ndarray) -> int:
    """How many tiles of a dense (rows, cols) grid hold a True of ``mask``."""
    rows, cols = mask.shape
    tr, tc = tile_counts(mask.shape)
    padded = np.zeros((tr * TILE, tc * TILE), dtype=bool)
    padded[:rows, :cols] = mask
    return int(padded.reshape(tr, TILE, tc, TILE).any(axis=(1, 3)).sum())
