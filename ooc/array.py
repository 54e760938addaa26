"""ManagedArray: a large array cut into managed blocks along axis 0.

The ``managedPtr<managedPtr<>>`` pattern of Rambrain's VII-5: every block of
``block_rows`` rows is a :class:`ooc.ManagedPtr`, so only the blocks in use need memory.
An array may be backed by a read-only source (HDF5 dataset, zarr array, numpy.memmap, or
anything with ``.shape``, ``.dtype`` and ``source[start:stop]``): a block is read from the
source on first use, and an unmodified block is dropped on eviction, never written to swap.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any, Protocol, runtime_checkable

import numpy as np

from sphooc.errors import BadIndexError, InputError

from ._block import ZEROS, FillOrigin, Origin
from ._errors import BadSourceError
from ._handles import AdhereTo, ManagedPtr, _check_shape
from ._indexing import result_shape, split_key
from .config import get_manager
from .managed import MemoryManager

__all__ = ["DEFAULT_BLOCK_BYTES", "BlockArray", "ManagedArray"]

DEFAULT_BLOCK_BYTES = 4 << 20
"""Default block size: reads into numpy buffers reach ``dd`` speed from 4 MiB up."""


class _SourceOrigin(Origin):
    """Rows ``[start, stop)`` of a read-only source (key = (start, stop))."""

    __slots__ = ("name", "source")

    def __init__(self, source: Any) -> None:
        self.source = source
        self.name = getattr(source, "name", None) or type(source).__name__

    def load(self, key: Any, shape: tuple[int, ...], dtype: np.dtype,
             out: np.ndarray) -> np.ndarray:
        """Read the block's rows from the source into ``out``."""
        start, stop = key
        src = self.source
        if hasattr(src, "read_into"):
            src.read_into(start, stop, out)  # file sources: straight into our buffer
            return out
        if hasattr(src, "read_direct") and np.dtype(src.dtype) == dtype:
            src.read_direct(out, np.s_[start:stop])  # h5py: straight into our buffer
            return out
        arr = np.asarray(src[start:stop])
        if arr.shape != shape:
            raise BadSourceError(
                f"source {self.name!r} gave shape {arr.shape} for rows {start}:{stop}; "
                f"expected {shape}"
            )
        out[...] = arr
        return out


@runtime_checkable
class BlockArray(Protocol):
    """What every large result of sphooc offers, whether it is in memory or not.

    :class:`ManagedArray` (the grids of ``mapper.Gridder``, ``mapper.map_chunks``...)
    and ``analysis.maps.Map`` follow it, so callers read a result one way without
    asking where it lives.

    Attributes
    ----------
    shape : tuple of int
        Shape of the whole array.
    dtype : numpy.dtype
        Element type.
    """

    shape: tuple[int, ...]
    dtype: np.dtype

    def to_numpy(self) -> np.ndarray:
        """The whole array as one numpy array (a copy; only for what fits in RAM)."""
        ...

    def iter_blocks(self, const: bool = True) -> Iterator[tuple[int, int, np.ndarray]]:
        """``(start, stop, rows)`` block by block along axis 0, each valid until the next."""
        ...

    def sum(self) -> Any:
        """Sum of all elements, accumulated block by block."""
        ...


class ManagedArray:
    """An N-D array cut into :class:`ooc.ManagedPtr` blocks of rows along axis 0.

    Parameters
    ----------
    shape : int or tuple of int
        Shape of the whole array (at least one dimension).
    dtype : numpy dtype
        Element type.
    block_rows : int, optional
        Rows per block.
    block_bytes : int or str, optional
        Target bytes per block when ``block_rows`` is not given (default 4 MiB).
    fill : scalar, optional
        Initial value; default zeros. Blocks take memory only when first used.
    manager : MemoryManager, optional
        Default :func:`ooc.get_manager`.
    """

    def __init__(self, shape: int | Iterable[int], dtype: Any = np.float64, *,
                 block_rows: int | None = None, block_bytes: int | str | None = None,
                 fill: Any = None, manager: MemoryManager | None = None,
                 _origin: Origin | None = None) -> None:
        from ._sizes import parse_size

        self.shape = _check_shape(shape)
        if not self.shape:
            raise InputError("ManagedArray needs at least one dimension")
        self.dtype = np.dtype(dtype)
        self.manager = manager if manager is not None else get_manager()
        row_bytes = max(1, int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize)
        if block_rows is not None and block_bytes is not None:
            raise InputError("give block_rows or block_bytes, not both")
        if block_rows is None:
            target = (DEFAULT_BLOCK_BYTES if block_bytes is None
                      else parse_size(block_bytes, "block_bytes"))
            block_rows = max(1, target // row_bytes)
        elif int(block_rows) < 1:
            raise InputError(f"block_rows must be >= 1, got {block_rows}")
        self.block_rows = int(block_rows)
        if _origin is None:
            _origin = ZEROS if fill is None else FillOrigin(fill)
        n = self.shape[0]
        tail = self.shape[1:]
        self._blocks = [
            ManagedPtr((min(n, s + self.block_rows) - s, *tail), self.dtype,
                       fill=fill, manager=self.manager, _origin=_origin,
                       _okey=(s, min(n, s + self.block_rows)))
            for s in range(0, n, self.block_rows)
        ]

    # -- constructors ------------------------------------------------------------------------
    @classmethod
    def from_numpy(cls, array: Any, *, block_rows: int | None = None,
                   block_bytes: int | str | None = None,
                   manager: MemoryManager | None = None) -> ManagedArray:
        """Copy a numpy array into a new managed array (blocks may go to swap at once).

        Parameters
        ----------
        array : array_like
            The data (at least 1-D).
        block_rows, block_bytes, manager
            As for :class:`ManagedArray`.
        """
        array = np.asarray(array)
        if array.ndim == 0:
            raise InputError("from_numpy needs an array with at least one dimension")
        out = cls(array.shape, array.dtype, block_rows=block_rows, block_bytes=block_bytes,
                  manager=manager)
        for i, p in enumerate(out._blocks):
            start, stop = out.block_bounds(i)
            out.manager.adopt_block(p.block, array[start:stop])  # one copy, no zero fill
        return out

    @classmethod
    def from_source(cls, source: Any, *, block_rows: int | None = None,
                    block_bytes: int | str | None = None,
                    manager: MemoryManager | None = None) -> ManagedArray:
        """Wrap a read-only source; blocks are read on first use, never copied to swap
        unless modified.

        Parameters
        ----------
        source : object
            Anything with ``.shape``, ``.dtype`` and ``source[start:stop]`` giving a numpy
            array of those rows: ``h5py.Dataset``, ``zarr.Array``, ``numpy.memmap``, a
            virtual concatenation of several files. It must not change while in use.
        block_rows, block_bytes, manager
            As for :class:`ManagedArray`; align ``block_rows`` with the source's chunks
            for speed.
        """
        for attr in ("shape", "dtype", "__getitem__"):
            if not hasattr(source, attr):
                raise TypeError(f"source {type(source).__name__} has no {attr!r}: it needs "
                                f".shape, .dtype and source[start:stop]")
        shape = tuple(int(s) for s in source.shape)
        return cls(shape, np.dtype(source.dtype), block_rows=block_rows,
                   block_bytes=block_bytes, manager=manager, _origin=_SourceOrigin(source))

    @classmethod
    def from_hdf5(cls, dataset: Any, **kwargs: Any) -> ManagedArray:
        """Wrap an ``h5py.Dataset`` (see :meth:`from_source`); blocks read with read_direct."""
        return cls.from_source(dataset, **kwargs)

    @classmethod
    def from_zarr(cls, array: Any, **kwargs: Any) -> ManagedArray:
        """Wrap a ``zarr.Array`` (see :meth:`from_source`)."""
        return cls.from_source(array, **kwargs)

    # -- structure ---------------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        """Bytes of the whole array."""
        return int(np.prod(self.shape, dtype=np.int64)) * self.dtype.itemsize

    @property
    def ndim(self) -> int:
        """Number of dimensions."""
        return len(self.shape)

    @property
    def n_blocks(self) -> int:
        """Number of blocks."""
        return len(self._blocks)

    def __len__(self) -> int:
        return self.shape[0]

    def block(self, i: int) -> ManagedPtr:
        """The :class:`ooc.ManagedPtr` of block ``i``."""
        return self._blocks[i]

    def block_bounds(self, i: int) -> tuple[int, int]:
        """Rows ``(start, stop)`` of block ``i``."""
        if not -len(self._blocks) <= i < len(self._blocks):
            raise BadIndexError(f"block {i} out of range for {len(self._blocks)} blocks")
        i %= len(self._blocks)
        start = i * self.block_rows
        return start, min(self.shape[0], start + self.block_rows)

    def iter_blocks(self, const: bool = True) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield ``(start, stop, array)`` block by block, each pinned while it is held.

        The block is unpinned when the generator advances or is closed; the array must
        not be used after that. With ``const=False`` changes are kept.
        """
        for i, p in enumerate(self._blocks):
            start, stop = self.block_bounds(i)
            with AdhereTo(p, const) as a:
                yield start, stop, a

    # -- element access ----------------------------------------------------------------------
    def _groups(self, rows: np.ndarray) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """(block, output positions, local rows) for each block touched by ``rows``."""
        blk = rows // self.block_rows
        order = np.argsort(blk, kind="stable")
        sorted_blk = blk[order]
        cuts = np.flatnonzero(np.diff(sorted_blk)) + 1
        for pos in np.split(order, cuts):
            if pos.size:
                b = int(blk[pos[0]])
                yield b, pos, rows[pos] - b * self.block_rows

    def __getitem__(self, key: Any) -> Any:
        sel, rest, basic = split_key(key, self.shape)
        br = self.block_rows
        tail = self.shape[1:]
        if sel.kind == "int":
            b, local = divmod(sel.row, br)
            with AdhereTo(self._blocks[b], True) as a:
                out = a[(local, *rest)]
                return out.copy() if isinstance(out, np.ndarray) else out
        if not basic:
            if sel.kind != "range":
                raise BadIndexError("with an index array on axis 0, the trailing indices must "
                                 "be ints, slices or Ellipsis")
            return self[sel.start:sel.stop][(slice(None), *rest)]
        out = np.empty(result_shape(sel.count, tail, rest), self.dtype)
        if sel.kind == "range":
            for b in range(sel.start // br, (sel.stop - 1) // br + 1 if sel.count else 0):
                lo = max(sel.start, b * br)
                hi = min(sel.stop, (b + 1) * br)
                with AdhereTo(self._blocks[b], True) as a:
                    out[lo - sel.start:hi - sel.start] = a[(slice(lo - b * br, hi - b * br),
                                                             *rest)]
            return out
        for b, pos, local in self._groups(sel.rows):  # type: ignore[arg-type]
            with AdhereTo(self._blocks[b], True) as a:
                out[pos] = a[(local, *rest)]
        return out

    def __setitem__(self, key: Any, value: Any) -> None:
        sel, rest, basic = split_key(key, self.shape)
        br = self.block_rows
        value = np.asarray(value)
        if sel.kind == "int":
            b, local = divmod(sel.row, br)
            with AdhereTo(self._blocks[b]) as a:
                a[(local, *rest)] = value
            return
        if not basic:
            raise BadIndexError("assignment takes only ints, slices or Ellipsis after axis 0")
        target = result_shape(sel.count, self.shape[1:], rest)
        value = np.broadcast_to(value, target)
        if sel.kind == "range":
            for b in range(sel.start // br, (sel.stop - 1) // br + 1 if sel.count else 0):
                lo = max(sel.start, b * br)
                hi = min(sel.stop, (b + 1) * br)
                ptr = self._blocks[b]
                part = value[lo - sel.start:hi - sel.start]
                if not rest and hi - lo == ptr.shape[0]:
                    # The whole block is overwritten: no need to read it first.
                    a = self.manager.pin_block(ptr.block, False, discard=True)
                    try:
                        a[...] = part
                    finally:
                        self.manager.unpin_block(ptr.block)
                    continue
                with AdhereTo(ptr) as a:
                    a[(slice(lo - b * br, hi - b * br), *rest)] = part
            return
        for b, pos, local in self._groups(sel.rows):  # type: ignore[arg-type]
            with AdhereTo(self._blocks[b]) as a:
                a[(local, *rest)] = value[pos]

    def to_numpy(self) -> np.ndarray:
        """Copy the whole array into one numpy array (only for arrays that fit in RAM)."""
        out = np.empty(self.shape, self.dtype)
        for start, stop, a in self.iter_blocks(const=True):
            out[start:stop] = a
        return out

    def take(self) -> np.ndarray:
        """The whole array as one numpy array, freeing the blocks (only what fits in RAM).

        A single block hands its buffer over without a copy (:meth:`ManagedPtr.take`);
        several are copied into a new array one at a time, each freed once copied, so
        the array is never held twice. The managed array is empty afterwards.

        Returns
        -------
        numpy.ndarray
            Shape :attr:`shape`, writable, C-contiguous.
        """
        if len(self._blocks) == 1:
            return self._blocks[0].take()
        out = np.empty(self.shape, self.dtype)
        for i, p in enumerate(self._blocks):
            start, stop = self.block_bounds(i)
            with AdhereTo(p, const=True) as a:
                out[start:stop] = a
            p.free()
        return out

    def sum(self) -> Any:
        """Sum of all elements, block by block (one block in memory at a time).

        Returns
        -------
        numpy scalar
            In float64 for floating-point arrays, else in the dtype's sum type.
        """
        accumulate = np.float64 if self.dtype.kind == "f" else None
        total: Any = None
        for _, _, a in self.iter_blocks(const=True):
            part = a.sum(dtype=accumulate)
            total = part if total is None else total + part
        return total if total is not None else np.zeros((), accumulate or self.dtype).sum()

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        if copy is False:
            raise InputError("a ManagedArray cannot be viewed as numpy without a copy")
        out = self.to_numpy()
        return out if dtype is None else out.astype(dtype, copy=False)

    def free(self) -> None:
        """Release every block's memory and swap space now."""
        for p in self._blocks:
            p.free()

    def __repr__(self) -> str:
        return (f"ManagedArray(shape={self.shape}, dtype={self.dtype}, "
                f"block_rows={self.block_rows}, n_blocks={self.n_blocks})")
