"""Writing .npz files an array piece by piece: a map's whole-map arrays never exist at once.

The files are what ``np.savez`` / ``np.savez_compressed`` write (a zip of .npy members, read
back by ``np.load``); each member comes from C-ordered chunks (e.g. a grid's rows, :meth:`.
grid_store.GridStore.parts`), so writing a campus map needs a band of rows, not a copy of it.
"""
from __future__ import annotations

import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import IO

import numpy as np


def npz_writer(target: str | Path | IO[bytes], compress: bool) -> zipfile.ZipFile:
    """An open .npz to :func:`write_member` into (close it, or use it in ``with``); ``compress``:
    deflate at level 1 (a third of the default level's time; files 1.5x larger than level 6)."""
    if compress:
        return zipfile.ZipFile(target, 'w', compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True)
    return zipfile.ZipFile(target, 'w', compression=zipfile.ZIP_STORED, allowZip64=True)


def write_member(zf: zipfile.ZipFile, name: str, shape: tuple[int, ...], dtype: type | np.dtype,
                 chunks: Iterable[np.ndarray]) -> None:
    """Array ``name`` of ``shape`` and ``dtype`` into ``zf``, from its C-ordered ``chunks``."""
    with zf.open(name + '.npy', 'w', force_zip64=True) as fh:
        np.lib.format.write_array_header_1_0(fh, {'descr': np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                                  'fortran_order': False, 'shape': tuple(shape)})
        for chunk in chunks:
            fh.write(np.ascontiguousarray(chunk, dtype=dtype).tobytes())


def write_whole(zf: zipfile.ZipFile, name: str, value: np.ndarray) -> None:
    """A small array into ``zf`` in one piece."""
    value = np.asarray(value)
    write_member(zf, name, value.shape, value.dtype, [value])
