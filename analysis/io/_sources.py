"""Row sources: read-only, lazily opened views of one field of one particle type on disk.

A source is any object with ``.shape``, ``.dtype`` and ``source[start:stop]`` returning
the rows ``start:stop`` as a native-byte-order numpy array; this is the contract of
:meth:`ooc.ManagedArray.from_source`. Nothing is read when a source is built; every
source keeps only a path and offsets, so it can be pickled (for dask workers) and
re-opens its file on demand.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sphooc.analysis.io._file_cache import FileCache
from sphooc.errors import InputError

__all__ = [
    "HDF5_FILES",
    "BinarySource",
    "ConcatSource",
    "ConstantSource",
    "DerivedSource",
    "HDF5DatasetSource",
    "RowSource",
]


class RowSource:
    """Common behaviour of the sources: slice parsing and a description for errors."""

    shape: tuple[int, ...]
    dtype: np.dtype
    description: str

    def __len__(self) -> int:
        return self.shape[0]

    def _rows(self, key: Any) -> tuple[int, int]:
        if not isinstance(key, slice):
            raise TypeError(f"{self.description}: rows are read with a slice, got {key!r}")
        start, stop, step = key.indices(self.shape[0])
        if step != 1:
            raise InputError(f"{self.description}: only unit-step slices can be read")
        return start, max(start, stop)

    def __getitem__(self, key: slice) -> np.ndarray:
        start, stop = self._rows(key)
        return self._read(start, stop)

    def _read(self, start: int, stop: int) -> np.ndarray:
        raise NotImplementedError

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        """Fill ``out`` (C-contiguous, shape ``(stop - start, ...)``, native dtype) with
        rows ``[start, stop)``; file sources read straight into it, without a copy."""
        self._check_out(start, stop, out)
        out[...] = self._read(start, stop)

    def _check_out(self, start: int, stop: int, out: np.ndarray) -> None:
        if not 0 <= start <= stop <= self.shape[0]:
            raise InputError(f"{self.description}: rows {start}:{stop} out of range "
                             f"for {self.shape[0]} rows")
        want = (stop - start, *self.shape[1:])
        if out.shape != want or out.dtype != self.dtype or not out.flags.c_contiguous:
            raise InputError(f"{self.description}: read_into needs a C-contiguous {want} "
                             f"{self.dtype} buffer, got {out.shape} {out.dtype}")

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.description} shape={self.shape} dtype={self.dtype}>"


def _open_hdf5(path: str) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except OSError as error:
        raise OSError(
            f"file {path}: cannot be opened as HDF5 (truncated or corrupt?): {error}"
        ) from error


#: The open read-only h5py handles of this process, shared by every source of a file
#: (h5py serialises access to the library anyway): at most ``HDF5_FILES.maxsize`` open,
#: the least recently read closed first, none closed while a read uses it, and reopened
#: when the file on disk changed. Sources keep only paths, so they pickle without them.
HDF5_FILES = FileCache(_open_hdf5)


def _file_stamp(path: str) -> tuple[int, int, int, int]:
    """What changes when a file is replaced or rewritten: device, inode, size, mtime."""
    st = os.stat(path)
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


class _RawFile:
    """An open read-only file descriptor (the handle :data:`RAW_FILES` keeps)."""

    __slots__ = ("fd",)

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDONLY)
        if hasattr(os, "posix_fadvise"):
            os.posix_fadvise(self.fd, 0, 0, os.POSIX_FADV_SEQUENTIAL)

    def close(self) -> None:
        os.close(self.fd)


#: Descriptors of the files that rows are read from with ``os.preadv``, one per file and
#: process: kept open between reads so that the kernel sees one sequential stream and
#: reads ahead of it (a descriptor opened per read starts cold every time).
RAW_FILES = FileCache(_RawFile)


def pread_into(path: str, offset: int, out: np.ndarray, description: str) -> None:
    """Read ``out.nbytes`` bytes of ``path`` from ``offset`` straight into ``out``.

    ``os.preadv`` releases the GIL, so reads on I/O threads overlap computation.

    Raises
    ------
    OSError
        When the file ends before the buffer is full (naming ``description``).
    """
    view = memoryview(out).cast("B")
    with RAW_FILES.acquire(path) as handle:
        done = 0
        while done < view.nbytes:
            got = os.preadv(handle.fd, [view[done:]], offset + done)
            if got <= 0:
                raise OSError(f"{description}: file ends after {done} of {view.nbytes} "
                              f"bytes from offset {offset} (truncated file?)")
            done += got


def close_hdf5(path: str | Path) -> None:
    """Close the cached handle of ``path`` (once no read is using it).

    Parameters
    ----------
    path : str or Path
        The HDF5 file; nothing happens when no handle of it is open.
    """
    HDF5_FILES.close(path)
    RAW_FILES.close(path)


class HDF5DatasetSource(RowSource):
    """Rows of one HDF5 dataset.

    Parameters
    ----------
    path : str or Path
        The HDF5 file.
    dataset : str
        Full name of the dataset inside the file, e.g. ``"PartType0/Coordinates"``.
    shape : tuple of int
        Shape of the dataset (checked against the file by the reader).
    dtype : numpy.dtype
        Element type of the dataset.
    """

    def __init__(self, path: str | Path, dataset: str, shape: tuple[int, ...], dtype: Any):
        self.path = str(path)
        self.dataset = dataset
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype).newbyteorder("=")
        self.description = f"file {self.path}, field {dataset}"
        # (file stamp, byte offset of row 0 or None, byte-swapped), found on first read.
        self._layout: tuple[Any, int | None, bool] | None = None

    def _read(self, start: int, stop: int) -> np.ndarray:
        out = np.empty((stop - start, *self.shape[1:]), dtype=self.dtype)
        self.read_into(start, stop, out)
        return out

    def _contiguous_offset(self) -> tuple[int | None, bool]:
        """Byte offset in the file of row 0 when the dataset is stored as plain,
        contiguous rows (then rows are read with ``os.preadv``), else None; and whether
        the stored bytes are in the other byte order.
        """
        stamp = _file_stamp(self.path)
        layout = getattr(self, "_layout", None)
        if layout is None or layout[0] != stamp:
            offset, swapped = None, False
            with HDF5_FILES.acquire(self.path) as handle:
                dataset = handle[self.dataset]
                stored = dataset.dtype
                plain = (dataset.chunks is None and dataset.compression is None
                         and not dataset.external and stored.kind in "fiu"
                         and stored.newbyteorder("=") == self.dtype)
                address = dataset.id.get_offset() if plain else None
                if address is not None:
                    offset = int(address) + int(handle.userblock_size)
                    swapped = not stored.isnative
            layout = self._layout = (stamp, offset, swapped)
        return layout[1], layout[2]

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        """Fill ``out`` with rows ``[start, stop)``: ``os.preadv`` for contiguous
        datasets (no HDF5 call, the GIL released), ``read_direct`` otherwise."""
        self._check_out(start, stop, out)
        if stop == start:
            return
        try:
            offset, swapped = self._contiguous_offset()
            if offset is not None:
                row_bytes = out.nbytes // (stop - start)
                pread_into(self.path, offset + start * row_bytes, out, self.description)
                if swapped:
                    out.byteswap(inplace=True)
                return
            with HDF5_FILES.acquire(self.path) as handle:
                handle[self.dataset].read_direct(out, np.s_[start:stop])
        except (OSError, KeyError) as error:
            raise OSError(
                f"{self.description}: read of rows {start}:{stop} failed: {error}"
            ) from error


class BinarySource(RowSource):
    """Rows of a contiguous block of fixed-size records in a binary file.

    Parameters
    ----------
    path : str or Path
        The file.
    offset : int
        Byte offset of the first row.
    shape : tuple of int
        Rows and per-row shape, e.g. ``(n, 3)``.
    dtype : numpy.dtype
        Element type as stored, with its byte order (``">f4"`` for big endian).
    description : str, optional
        What to call the block in error messages.
    """

    def __init__(
        self,
        path: str | Path,
        offset: int,
        shape: tuple[int, ...],
        dtype: Any,
        description: str | None = None,
    ):
        self.path = str(path)
        self.offset = int(offset)
        self.shape = tuple(int(n) for n in shape)
        self.stored_dtype = np.dtype(dtype)
        self.dtype = self.stored_dtype.newbyteorder("=")
        self.row_items = int(np.prod(self.shape[1:], dtype=np.int64))
        self.row_bytes = self.row_items * self.stored_dtype.itemsize
        self.description = description or f"file {self.path}, bytes from {self.offset}"

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        """Fill ``out`` with rows ``[start, stop)`` read straight from the file."""
        self._check_out(start, stop, out)
        if stop > start:
            pread_into(self.path, self.offset + start * self.row_bytes, out, self.description)
            if not self.stored_dtype.isnative and self.stored_dtype.byteorder not in ("=", "|"):
                out.byteswap(inplace=True)

    def _read(self, start: int, stop: int) -> np.ndarray:
        count = (stop - start) * self.row_items
        # Read the raw bytes into a native-order buffer and swap in place: the result
        # owns its memory (no view), so a managed block can adopt it without a copy.
        out = np.empty(count, dtype=self.dtype)
        with open(self.path, "rb", buffering=0) as handle:
            handle.seek(self.offset + start * self.row_bytes)
            got = handle.readinto(memoryview(out).cast("B")) if count else 0
        if got != out.nbytes:
            raise OSError(
                f"{self.description}: file ends after {got} of {out.nbytes} bytes of rows "
                f"{start}:{stop} (truncated file?)"
            )
        if self.stored_dtype.byteorder not in ("=", "|") and not self.stored_dtype.isnative:
            out.byteswap(inplace=True)
        out.shape = (stop - start, *self.shape[1:])
        return out


class ConcatSource(RowSource):
    """Rows of several sources one after the other (a snapshot split over files).

    Parameters
    ----------
    parts : sequence of sources
        Sources with equal per-row shape and dtype; empty parts are allowed.
    description : str
        What to call the whole in error messages.
    """

    def __init__(self, parts: Sequence[Any], description: str):
        if not parts:
            raise InputError(f"{description}: no parts to concatenate")
        first = parts[0]
        for part in parts[1:]:
            if tuple(part.shape[1:]) != tuple(first.shape[1:]) or part.dtype != first.dtype:
                raise InputError(
                    f"{description}: part {part!r} has rows {part.shape[1:]} {part.dtype}, "
                    f"the first part {first.shape[1:]} {first.dtype}"
                )
        self.parts = list(parts)
        self.bounds = np.cumsum([0] + [p.shape[0] for p in self.parts])
        self.shape = (int(self.bounds[-1]), *first.shape[1:])
        self.dtype = first.dtype
        self.description = description

    def _overlaps(self, start: int, stop: int) -> Iterator[tuple[Any, int, int, int]]:
        # (part, its first and end row, the first row of the whole) of each part that
        # holds some of the rows [start, stop), in order.
        first = int(np.searchsorted(self.bounds, start, side="right")) - 1
        for i in range(max(first, 0), len(self.parts)):
            lo, hi = int(self.bounds[i]), int(self.bounds[i + 1])
            if lo >= stop:
                break
            a, b = max(start, lo), min(stop, hi)
            if b > a:
                yield self.parts[i], a - lo, b - lo, a

    def _read(self, start: int, stop: int) -> np.ndarray:
        pieces = [part[lo:hi] for part, lo, hi, _ in self._overlaps(start, stop)]
        if not pieces:
            return np.empty((0, *self.shape[1:]), dtype=self.dtype)
        return pieces[0] if len(pieces) == 1 else np.concatenate(pieces)

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        """Fill ``out`` with rows ``[start, stop)``, each part reading into its rows."""
        from sphooc.ooc.scan import read_rows_into

        self._check_out(start, stop, out)
        for part, lo, hi, row in self._overlaps(start, stop):
            read_rows_into(part, lo, hi, out[row - start : row - start + hi - lo])


class ConstantSource(RowSource):
    """Rows that all hold one value (particle masses from the header's MassTable).

    Parameters
    ----------
    value : float
        The value of every row.
    count : int
        Number of rows.
    dtype : numpy.dtype
        Element type.
    description : str
        What to call it in error messages.
    """

    def __init__(self, value: float, count: int, dtype: Any, description: str):
        self.value = value
        self.shape = (int(count),)
        self.dtype = np.dtype(dtype)
        self.description = description

    def _read(self, start: int, stop: int) -> np.ndarray:
        return np.full(stop - start, self.value, dtype=self.dtype)

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        """Fill ``out`` with the value."""
        self._check_out(start, stop, out)
        out.fill(self.value)


class DerivedSource(RowSource):
    """Rows computed row by row from other sources (temperature, volume, ...).

    Parameters
    ----------
    function : callable
        ``function(*arrays) -> ndarray`` taking the rows of every input and returning
        the same number of rows of the derived quantity.
    inputs : sequence of sources
        Sources with equal row counts.
    shape : tuple of int
        Shape of the result.
    dtype : numpy.dtype
        Element type of the result.
    description : str
        What to call it in error messages.
    """

    def __init__(
        self,
        function: Callable[..., np.ndarray],
        inputs: Sequence[Any],
        shape: tuple[int, ...],
        dtype: Any,
        description: str,
    ):
        for source in inputs:
            if source.shape[0] != shape[0]:
                raise InputError(
                    f"{description}: input {source!r} has {source.shape[0]} rows, not {shape[0]}"
                )
        self.function = function
        self.inputs = list(inputs)
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype)
        self.description = description

    def _read(self, start: int, stop: int) -> np.ndarray:
        arrays = [source[start:stop] for source in self.inputs]
        return np.asarray(self.function(*arrays), dtype=self.dtype)
