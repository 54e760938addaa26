"""Grids too large for memory, written to zarr v3 slab by slab and read back lazily.

A store is written under a temporary name beside its destination (through
:mod:`sphooc.ooc.atomic`) and renamed into place only once every slab is in and the
completion marker is set, so a run that is interrupted (KeyboardInterrupt, a killed
process) never leaves a store that reads as complete: the destination does not exist,
and a left-over temporary store keeps its array metadata under a hidden name instead of
``zarr.json``, so that not even plain ``zarr.open_array`` opens it. The next write to the
same destination removes what a killed writer left. :func:`open_grid` also refuses any
store without the completion marker. An existing directory is replaced only when it is
a store sphooc wrote (:func:`is_sphooc_store`); anything else is refused.

The steps are also available one by one, for a store that several processes write
(:func:`mapper.distributed.grid_to_zarr`): :func:`create_partial_store` makes the
temporary store, :func:`write_rows` writes rows into it from any process (each writer
covering whole zarr chunks along axis 0, so that no two writers share a chunk),
:func:`finish_store` marks it complete and renames it into place, and
:func:`abandon_store` / :func:`discard_store` take it apart after a failure.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from sphooc.errors import InputError
from sphooc.ooc.atomic import (
    check_output_target,
    commit_partial,
    discard_partial,
    new_partial,
    signals_deferred,
)

__all__ = [
    "COMPLETE_ATTRIBUTE",
    "IncompleteStoreError",
    "ZarrGridWriter",
    "abandon_store",
    "create_partial_store",
    "default_chunks",
    "discard_store",
    "finish_store",
    "is_abandoned",
    "is_sphooc_store",
    "open_grid",
    "write_grid",
    "write_rows",
]

COMPLETE_ATTRIBUTE = "sphooc_complete"
# The zarr v3 array metadata document, written only when a store is complete.
_METADATA = "zarr.json"
# Where a partial store keeps that document meanwhile: its absence marks a store
# being taken apart.
_PENDING_METADATA = ".sphooc-pending-zarr.json"
# Target size of one zarr chunk: large enough that the per-chunk overhead of zarr
# stays small, small enough that a reader of a sub-volume reads little extra.
_CHUNK_BYTES = 8 << 20


class IncompleteStoreError(InputError):
    """A zarr store that was not finished (no completion marker)."""


def _pending_store(temporary: Path) -> Any:
    """A zarr store over ``temporary`` that keeps ``zarr.json`` under the pending name."""
    from zarr.storage import LocalStore

    store_class = globals().get("_PendingMetadataStore") or __getattr__("_PendingMetadataStore")
    return store_class(LocalStore(str(temporary)))


def _pending_key(key: str) -> str:
    return _PENDING_METADATA if key == _METADATA else key


def _define_pending_store() -> type:
    # Defined on first use: importing zarr costs about a second.
    from zarr.storage import WrapperStore

    class PendingMetadataStore(WrapperStore):  # type: ignore[type-arg]
        """Local store whose array metadata lives under a name zarr does not look for."""

        async def get(self, key: str, prototype: Any, byte_range: Any = None) -> Any:
            return await self._store.get(_pending_key(key), prototype, byte_range)

        async def get_partial_values(self, prototype: Any, key_ranges: Any) -> Any:
            ranges = [(_pending_key(key), byte_range) for key, byte_range in key_ranges]
            return await self._store.get_partial_values(prototype, ranges)

        async def exists(self, key: str) -> bool:
            return await self._store.exists(_pending_key(key))

        async def set(self, key: str, value: Any) -> None:
            await self._store.set(_pending_key(key), value)

        async def set_if_not_exists(self, key: str, value: Any) -> None:
            await self._store.set_if_not_exists(_pending_key(key), value)

        async def delete(self, key: str) -> None:
            await self._store.delete(_pending_key(key))

    PendingMetadataStore.__module__ = __name__
    return PendingMetadataStore


def __getattr__(name: str) -> Any:
    # The wrapper class is made once, on first use, and found here by pickle (dask
    # sends stores to workers).
    if name == "_PendingMetadataStore":
        globals()[name] = _define_pending_store()
        globals()[name].__qualname__ = name
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def is_sphooc_store(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a zarr store that sphooc wrote (and so may replace).

    Parameters
    ----------
    path : str or os.PathLike
        A directory.

    Returns
    -------
    bool
        True when its ``zarr.json`` carries sphooc's completion attribute.
    """
    try:
        with open(Path(path) / _METADATA, encoding="utf-8") as handle:
            metadata = json.load(handle)
    except (OSError, ValueError):
        return False
    attributes = metadata.get("attributes") if isinstance(metadata, dict) else None
    return isinstance(attributes, dict) and COMPLETE_ATTRIBUTE in attributes


def _check_destination(path: Path, overwrite: bool) -> None:
    if os.path.lexists(path) and not overwrite:
        raise FileExistsError(f"path: {path} exists (pass overwrite=True)")
    check_output_target(path, directory=True, replaceable=is_sphooc_store)


def default_chunks(shape: tuple[int, ...], itemsize: int, rows: int | None = None) -> tuple:
    """Zarr chunk shape for a grid of ``shape`` written in slabs of ``rows`` cells.

    The trailing axes are cut to at most 256 cells; the first axis takes as many
    rows as fit ``_CHUNK_BYTES``, rounded to a divisor of ``rows`` so that every slab
    write covers whole chunks (no read-modify-write of chunks shared by two slabs).
    """
    tail = tuple(min(n, 256) for n in shape[1:])
    per_row = itemsize * int(np.prod(tail, dtype=np.int64))
    first = max(1, min(shape[0], _CHUNK_BYTES // max(per_row, 1)))
    if rows is not None:
        first = min(first, rows)
        while rows % first:
            first -= 1
    return (first, *tail)


def create_partial_store(
    path: str | os.PathLike[str],
    shape: tuple[int, ...],
    dtype: Any = np.float64,
    *,
    chunks: tuple[int, ...] | None = None,
    attributes: dict[str, Any] | None = None,
    overwrite: bool = False,
    compression_level: int = 1,
) -> Path:
    """Create the empty, not yet complete store of a grid beside its destination.

    Parameters
    ----------
    path : str or os.PathLike
        Destination directory of the finished store.
    shape, dtype, chunks, attributes, compression_level
        As for :class:`ZarrGridWriter`.
    overwrite : bool
        Whether an existing store at ``path`` may be replaced by :func:`finish_store`.

    Returns
    -------
    pathlib.Path
        The temporary store (a hidden sibling of ``path``), marked incomplete.

    Raises
    ------
    FileExistsError
        When ``path`` exists and ``overwrite`` is false, or ``path`` is anything but a
        store that sphooc wrote.
    """
    import zarr  # on demand: importing zarr costs about a second
    import zarr.codecs
    import zarr.storage

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _check_destination(path, overwrite)
    shape = tuple(int(n) for n in shape)
    dtype = np.dtype(dtype)
    # The metadata are made in memory and written here, in this thread: zarr's own
    # writes run on its I/O thread, which an interrupt would leave writing into a
    # directory already removed.
    documents: dict[str, Any] = {}
    zarr.create_array(
        store=zarr.storage.MemoryStore(store_dict=documents),
        shape=shape,
        chunks=chunks or default_chunks(shape, dtype.itemsize),
        dtype=dtype,
        compressors=zarr.codecs.ZstdCodec(level=compression_level),
        fill_value=0,
        attributes={**(attributes or {}), COMPLETE_ATTRIBUTE: False},
    )
    metadata = documents[_METADATA].to_bytes()
    temporary = new_partial(path, directory=True)
    try:
        temporary.mkdir()
        (temporary / _PENDING_METADATA).write_bytes(metadata)
    except BaseException:
        discard_partial(temporary)
        raise
    return temporary


def _open_partial(temporary: Path) -> Any:
    import zarr

    if not (temporary / _PENDING_METADATA).exists():
        raise FileNotFoundError(f"temporary store {temporary} is gone (its write was abandoned)")
    # Opened on zarr's I/O thread, which makes the directory again if it is missing: an
    # interrupt must not leave it doing so after the clean-up.
    with signals_deferred():
        return zarr.open_array(_pending_store(temporary), mode="r+")


def write_rows(temporary: str | os.PathLike[str], start: int, rows: np.ndarray) -> None:
    """Write ``rows`` as rows ``start:start + len(rows)`` of a partial store.

    Callable from any process that sees the store. The rows must cover whole zarr
    chunks along axis 0 (start on a chunk boundary, end on one or at the grid's end),
    so that concurrent writers of different rows never share a chunk.

    Parameters
    ----------
    temporary : str or os.PathLike
        Store made by :func:`create_partial_store`.
    start : int
        First row along axis 0.
    rows : numpy.ndarray
        Shape ``(n, *shape[1:])``.

    Raises
    ------
    FileNotFoundError
        When the store was abandoned or removed meanwhile.
    ValueError
        When the rows do not fit the grid or do not cover whole chunks.
    """
    array = _open_partial(Path(temporary))
    rows = np.asarray(rows)
    stop = start + rows.shape[0]
    if rows.shape[1:] != tuple(array.shape[1:]) or not 0 <= start < stop <= array.shape[0]:
        raise InputError(
            f"rows: shape {rows.shape} at row {start} does not fit the grid {array.shape}"
        )
    step = array.chunks[0]
    if start % step or (stop % step and stop != array.shape[0]):
        raise InputError(f"rows {start}:{stop} do not cover whole zarr chunks of {step} rows")
    with signals_deferred():
        array[start:stop] = rows


def finish_store(
    temporary: str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    attributes: dict[str, Any] | None = None,
) -> Path:
    """Mark a partial store complete and rename it to ``path``.

    Parameters
    ----------
    temporary : str or os.PathLike
        Store made by :func:`create_partial_store`, every row written.
    path : str or os.PathLike
        Destination.
    overwrite : bool
        Replace an existing store at ``path``.
    attributes : dict, optional
        JSON attributes added now (diagnostics of the run, ...).

    Returns
    -------
    pathlib.Path
        ``path``. On failure the temporary store is removed and ``path`` is untouched.
    """
    temporary, path = Path(temporary), Path(path)
    try:
        _check_destination(path, overwrite)
        array = _open_partial(temporary)
        with signals_deferred():
            array.attrs.update({**(attributes or {}), COMPLETE_ATTRIBUTE: True})
        # Only now does the store get the metadata document zarr looks for.
        os.rename(temporary / _PENDING_METADATA, temporary / _METADATA)
    except BaseException:
        discard_partial(temporary)
        raise
    return commit_partial(temporary, path, replaceable=is_sphooc_store)


def abandon_store(temporary: str | os.PathLike[str]) -> None:
    """Remove a partial store's metadata: it no longer opens, and writers stop.

    The first step of taking a store apart while other processes may still write
    into it: :func:`write_rows` refuses a store without metadata, so a writer that
    checks first does not recreate the directory after :func:`discard_store`.
    """
    with contextlib.suppress(FileNotFoundError):
        (Path(temporary) / _PENDING_METADATA).unlink()


def discard_store(temporary: str | os.PathLike[str]) -> None:
    """Remove a partial store entirely (after a failed or interrupted write)."""
    abandon_store(temporary)
    discard_partial(temporary)


def is_abandoned(temporary: str | os.PathLike[str]) -> bool:
    """Whether a partial store was abandoned or removed (writers should stop)."""
    return not (Path(temporary) / _PENDING_METADATA).exists()


class ZarrGridWriter:
    """Write a grid into a zarr v3 store slab by slab, atomically on completion.

    Use as a context manager: on a clean exit the store is marked complete and
    renamed to ``path``; on any exception (KeyboardInterrupt included) the temporary
    store is deleted and ``path`` is left untouched.

    Parameters
    ----------
    path : str or os.PathLike
        Destination directory of the store.
    shape : tuple of int
        Grid shape.
    dtype : numpy dtype
        Grid dtype.
    chunks : tuple of int, optional
        Zarr chunk shape; :func:`default_chunks` when omitted.
    attributes : dict, optional
        JSON attributes stored with the array (box, method, units, ...).
    overwrite : bool
        Replace an existing store at ``path`` (only once the new one is complete).
    compression_level : int
        Zstandard level (1 is fast; grids compress mostly through their empty cells).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        shape: tuple[int, ...],
        dtype: Any = np.float64,
        *,
        chunks: tuple[int, ...] | None = None,
        attributes: dict[str, Any] | None = None,
        overwrite: bool = False,
        compression_level: int = 1,
    ) -> None:
        self.path = Path(path)
        if self.path.parent.is_dir():
            _check_destination(self.path, overwrite)
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype)
        self.chunks = chunks or default_chunks(self.shape, self.dtype.itemsize)
        self._attributes = dict(attributes or {})
        self._overwrite = overwrite
        self._level = compression_level
        self._temporary: Path | None = None
        self._array: Any = None

    def __enter__(self) -> ZarrGridWriter:
        # Signals are held back until the store is made and recorded: __exit__ does not
        # run for an exception raised here, so nothing else would remove it.
        try:
            with signals_deferred():
                self._temporary = create_partial_store(
                    self.path,
                    self.shape,
                    self.dtype,
                    chunks=self.chunks,
                    attributes=self._attributes,
                    overwrite=self._overwrite,
                    compression_level=self._level,
                )
            self._array = _open_partial(self._temporary)
        except BaseException:
            if self._temporary is not None:
                discard_store(self._temporary)
            raise
        return self

    def write(self, start: int, stop: int, slab: np.ndarray) -> None:
        """Store ``slab`` as rows ``start:stop`` along axis 0 of the grid."""
        if self._array is None:
            raise RuntimeError("ZarrGridWriter.write called outside its with-block")
        slab = np.asarray(slab)
        expected = (stop - start, *self.shape[1:])
        if slab.shape != expected:
            raise InputError(f"slab: shape {slab.shape} does not match rows {start}:{stop}")
        # zarr writes on its own I/O thread: an interrupt waits for this slab to be in.
        with signals_deferred():
            self._array[start:stop] = slab

    def store(self, source: Any) -> None:
        """Compute a dask array straight into the store (one graph, chunks in parallel).

        The dask chunks are written by whichever worker computes them, so the store
        must sit on a file system all workers see (a local one for a LocalCluster).
        """
        if self._array is None:
            raise RuntimeError("ZarrGridWriter.store called outside its with-block")
        if tuple(source.shape) != self.shape:
            raise InputError(f"source: shape {source.shape} is not the store's {self.shape}")
        import dask.array as da

        rows = self.chunks[0]
        if any(size % rows for size in source.chunks[0][:-1]):
            # Align dask chunks to whole zarr chunks along axis 0: no two tasks may
            # write the same zarr chunk.
            source = source.rechunk({0: rows * max(1, source.chunks[0][0] // rows)})
        da.store(source, self._array, lock=False, compute=True)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._temporary is None:
            return
        if exc_type is not None:
            discard_store(self._temporary)
            return
        finish_store(self._temporary, self.path, overwrite=self._overwrite)


def write_grid(
    path: str | os.PathLike[str],
    source: Any,
    *,
    chunks: tuple[int, ...] | None = None,
    attributes: dict[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a grid to a zarr v3 store without holding more than one slab in memory.

    Parameters
    ----------
    path : str or os.PathLike
        Destination directory of the store.
    source : numpy.ndarray, ooc.ManagedArray or iterable
        The grid: a numpy array, an object with ``shape``, ``dtype`` and
        ``iter_blocks(const=True)`` yielding ``(start, stop, slab)`` (an
        ``ooc.ManagedArray``, a :class:`mapper.Gridder` result), or a dask array
        (written chunk row by chunk row).
    chunks : tuple of int, optional
        Zarr chunk shape.
    attributes : dict, optional
        JSON attributes stored with the grid.
    overwrite : bool
        Replace an existing complete store once the new one is complete.

    Returns
    -------
    pathlib.Path
        The path of the finished store.
    """
    shape = tuple(int(n) for n in source.shape)
    dtype = np.dtype(source.dtype)
    if chunks is None:
        # Zarr chunks that tile the source's own slabs, so that slab writes never share
        # a zarr chunk.
        rows = getattr(source, "block_rows", None)
        if _is_dask(source):
            rows = int(source.chunks[0][0])
        chunks = default_chunks(shape, dtype.itemsize, rows=rows)
    with ZarrGridWriter(
        path, shape, dtype, chunks=chunks, attributes=attributes, overwrite=overwrite
    ) as writer:
        if _is_dask(source):
            writer.store(source)
        else:
            for start, stop, slab in _iter_slabs(source):
                # One row of zarr chunks at a time: zarr encodes every chunk of a write
                # at once, each with copies of its own, so a slab of many chunk rows
                # (a grid held whole is one) would take about twice its size again.
                step = writer.chunks[0]
                cut = start
                while cut < stop:
                    end = min(stop, (cut // step + 1) * step)
                    writer.write(cut, end, slab[cut - start : end - start])
                    cut = end
    return Path(path)


def _is_dask(source: Any) -> bool:
    return hasattr(source, "dask") and hasattr(source, "chunks") and hasattr(source, "compute")


def _iter_slabs(source: Any) -> Iterable[tuple[int, int, np.ndarray]]:
    if isinstance(source, np.ndarray):
        yield 0, source.shape[0], source
        return
    if hasattr(source, "iter_blocks"):
        yield from source.iter_blocks(const=True)
        return
    raise TypeError(
        f"source: expected a numpy array, an ooc.ManagedArray or a dask array, "
        f"got {type(source).__name__}"
    )


def open_grid(path: str | os.PathLike[str], *, as_dask: bool = False) -> Any:
    """Open a finished grid store for lazy reading.

    Parameters
    ----------
    path : str or os.PathLike
        Store directory written by :func:`write_grid` or :class:`ZarrGridWriter`.
    as_dask : bool
        Return a ``dask.array.Array`` over the store instead of the ``zarr.Array``.

    Returns
    -------
    zarr.Array or dask.array.Array
        Read-only, lazy: slicing reads only the chunks touched.

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    IncompleteStoreError
        When the store lacks the completion marker (an interrupted write).
    """
    import zarr

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"path: no grid store at {path}")
    if (path / _PENDING_METADATA).exists() and not (path / _METADATA).exists():
        raise IncompleteStoreError(
            f"path: {path} is an incomplete grid store (its write was interrupted)"
        )
    array = zarr.open_array(str(path), mode="r")
    if array.attrs.get(COMPLETE_ATTRIBUTE) is not True:
        raise IncompleteStoreError(
            f"path: {path} is an incomplete grid store (its write was interrupted)"
        )
    if as_dask:
        import dask.array as da

        return da.from_zarr(array)
    return array
