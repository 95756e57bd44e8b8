"""Writing .npz files an array piece by piece: a map's whole-map arrays never exist at once.

The files are what ``np.savez`` / ``np.savez_compressed`` write (a zip of .npy members, read
back by ``np.load``); each member comes from C-ordered chunks (e.g. a grid's rows, :meth:`.
grid_store.GridStore.parts`), so writing a campus map needs a band of rows, not a copy of it.
"""
from __future__ import annotations

import itertools
import tempfile
import zipfile
from collections.abc import Iterable, Iterator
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


class Spill:
    """Chunks put aside now and read back later, in order, from an unnamed temporary file in
    ``folder`` (the system's file cache holds them, not this process's memory): a member of an
    .npz computed in the same pass as another, to be written after it."""

    def __init__(self, folder: str | Path | None = None):
        self._file = tempfile.TemporaryFile(dir=folder)
        self._sizes: list[int] = []

    def add(self, chunk: np.ndarray) -> None:
        """Put a chunk aside (C order)."""
        data = np.ascontiguousarray(chunk)
        self._file.write(data.data.cast('B'))
        self._sizes.append(data.nbytes)

    def chunks(self, dtype: type | np.dtype) -> Iterator[np.ndarray]:
        """The chunks put aside, in order, flat; the file is closed after the last."""
        self._file.seek(0)
        for size in self._sizes:
            yield np.frombuffer(self._file.read(size), dtype=dtype)
        self._file.close()

    def close(self) -> None:
        """Let go of the file (a pass that did not finish)."""
        self._file.close()


def write_layered(zf: zipfile.ZipFile, name: str, shape: tuple[int, ...], dtype: type | np.dtype,
                  bands: Iterable[np.ndarray], folder: str | Path | None = None) -> None:
    """Array ``name`` of ``shape`` (layers, rows, cols) from ``bands`` of every layer at once
    ((layers, some rows, cols), in row order), in one pass over them: the first layer is written as
    the bands come, the others are put aside (:class:`Spill`, in ``folder``) and written after it."""
    rest = [Spill(folder) for _ in range(shape[0] - 1)]
    try:
        def first() -> Iterator[np.ndarray]:
            for band in bands:
                for k, spill in enumerate(rest, start=1):
                    spill.add(np.asarray(band[k], dtype=dtype))
                yield band[0]
        write_member(zf, name, shape, dtype, itertools.chain(first(), *(s.chunks(dtype) for s in rest)))
    finally:
        for spill in rest:
            spill.close()
