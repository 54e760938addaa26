"""Handles to managed blocks: ManagedPtr, AdhereTo (``adhere_to``) and ``ingredients``.

The user-facing side of Rambrain's managedPtr/adhereTo pair; the manager in
:mod:`ooc.managed` does the bookkeeping behind them. The handles reach their blocks
only through the manager's block interface (``new_block``, ``pin_block``,
``unpin_block``, ``free_block``, ...), never through its private state.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from sphooc.errors import InputError

from ._block import FREED, RESIDENT, ZEROS, Block, FillOrigin, Origin
from ._errors import OutOfMemoryBudget
from .config import get_manager
from .managed import MemoryManager

__all__ = ["AdhereTo", "ManagedPtr", "adhere_to", "ingredients"]


class ManagedPtr:
    """One managed block: a numpy array that may live in memory or in swap.

    Parameters
    ----------
    shape : int or tuple of int
        Shape of the block.
    dtype : numpy dtype
        Element type (no Python objects).
    fill : scalar, optional
        Initial value of every element; default zeros. The block takes memory only when
        first pinned.
    manager : MemoryManager, optional
        Default :func:`ooc.get_manager`.
    """

    __slots__ = ("__weakref__", "_b", "_m")

    def __init__(self, shape: int | Iterable[int], dtype: Any = np.float64, fill: Any = None,
                 manager: MemoryManager | None = None, *, _origin: Origin | None = None,
                 _okey: Any = None) -> None:
        self._b: Block | None = None
        m = manager if manager is not None else get_manager()
        shape = _check_shape(shape)
        dtype = np.dtype(dtype)
        if dtype.hasobject:
            raise TypeError(f"dtype {dtype} holds Python objects; managed blocks hold raw bytes")
        if _origin is None:
            if fill is None:
                _origin = ZEROS
            else:
                try:
                    np.array(fill, dtype=dtype)
                except (TypeError, ValueError, OverflowError) as error:
                    raise TypeError(f"fill={fill!r} does not fit dtype {dtype}") from error
                _origin = FillOrigin(fill)
        self._m = m
        self._b = m.new_block(shape, dtype, _origin, _okey)

    @classmethod
    def from_numpy(cls, array: Any, manager: MemoryManager | None = None) -> ManagedPtr:
        """A new block holding a copy of ``array`` (one copy, no zero fill first).

        Parameters
        ----------
        array : array_like
            The content; its shape and dtype become the block's.
        manager : MemoryManager, optional
            Default :func:`ooc.get_manager`.
        """
        array = np.asarray(array)
        if array.dtype.hasobject:
            raise TypeError(f"dtype {array.dtype} holds Python objects; managed blocks hold "
                            f"raw bytes")
        m = manager if manager is not None else get_manager()
        self = cls.__new__(cls)
        self._b = None
        self._m = m
        self._b = m.new_resident_block(array)
        return self

    @property
    def readahead(self) -> bool:
        """Whether the manager may load this block ahead of use (default True).

        Set it to False for blocks that are read in an order the ring cannot predict,
        such as buckets filled in one order and drained in another: such a block is only
        ever loaded on demand, and its misses neither start loading ahead nor count for
        the decay of blocks loaded ahead.
        """
        return self._b.ahead  # type: ignore[union-attr]

    @readahead.setter
    def readahead(self, value: bool) -> None:
        self._m.set_readahead(self._b, value)  # type: ignore[arg-type]

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the block."""
        return self._b.shape  # type: ignore[union-attr]

    @property
    def dtype(self) -> np.dtype:
        """Element type."""
        return self._b.dtype  # type: ignore[union-attr]

    @property
    def nbytes(self) -> int:
        """Size of the block data in bytes."""
        return self._b.nbytes  # type: ignore[union-attr]

    @property
    def block(self) -> Block:
        """The manager's record of this block (for the handles and ManagedArray)."""
        return self._b  # type: ignore[return-value]

    @property
    def manager(self) -> MemoryManager:
        """The manager this block belongs to."""
        return self._m

    @property
    def resident(self) -> bool:
        """Whether the block's data is in memory now."""
        return self._b.state == RESIDENT  # type: ignore[union-attr]

    def free(self) -> None:
        """Release the block's memory and swap space now (it must not be pinned)."""
        b = self._b
        if b is not None:
            self._m.free_block(b)

    def take(self) -> np.ndarray:
        """Free the block and hand its content over as a numpy array, without a copy.

        The block is loaded if it is in swap; its buffer then leaves the manager (it no
        longer counts in the budget, and is never reused for another block). Use it to
        turn a finished result into a plain array without holding it twice.

        Returns
        -------
        numpy.ndarray
            Shape :attr:`shape`, writable, C-contiguous.
        """
        with AdhereTo(self) as a:
            content = a
        # The reference held here keeps the manager from pooling the buffer for reuse.
        self.free()
        return content

    def __del__(self) -> None:
        # No lock here: a collection may run while this thread holds the manager lock.
        b = getattr(self, "_b", None)
        if b is not None and b.state != FREED:
            self._m.bury_block(b)

    def __repr__(self) -> str:
        b = self._b
        if b is None:
            return "ManagedPtr(<not made>)"
        state = ("absent", "resident", "loading", "writing", "freed")[b.state]
        return f"ManagedPtr(shape={b.shape}, dtype={b.dtype}, {state})"


class AdhereTo:
    """Pin a block for the duration of a ``with`` statement (Rambrain's adhereTo).

    Parameters
    ----------
    ptr : ManagedPtr
        The block.
    const : bool
        Give a read-only array; an unchanged swap copy is then kept, so the next
        eviction writes nothing.
    load : bool
        Load the block on entering the ``with`` block (default). With False the ``with``
        statement yields this object and the block is loaded by :meth:`get`.
    """

    __slots__ = ("_a", "_const", "_load", "_ptr")

    def __init__(self, ptr: ManagedPtr, const: bool = False, load: bool = True) -> None:
        self._ptr = ptr
        self._const = const
        self._load = load
        self._a: np.ndarray | None = None

    def __enter__(self) -> Any:
        if not self._load:
            return self
        ptr = self._ptr
        a = self._a = ptr._m.pin_block(ptr._b, self._const)
        return a

    def get(self) -> np.ndarray:
        """Return the pinned array, loading the block first if needed."""
        if self._a is None:
            ptr = self._ptr
            self._a = ptr._m.pin_block(ptr._b, self._const)
        return self._a

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if self._a is not None:
            self._a = None
            ptr = self._ptr
            ptr._m.unpin_block(ptr._b)


adhere_to = AdhereTo


class ingredients:
    """Pin several blocks atomically (Rambrain's LISTOFINGREDIENTS, VII-3.2).

    Threads that each need several blocks at once cannot deadlock: the pins of one
    ``ingredients`` are taken under a lock shared by all of them, so no thread holds part
    of its list while waiting for memory held by another thread's partial list.

    Parameters
    ----------
    *ptrs : ManagedPtr
        The blocks (of one manager).
    const : bool
        Read-only arrays.

    Examples
    --------
    >>> with ooc.ingredients(p, q) as (a, b):  # doctest: +SKIP
    ...     a += b
    """

    __slots__ = ("_const", "_pinned", "_ptrs")

    def __init__(self, *ptrs: ManagedPtr, const: bool = False) -> None:
        if not ptrs:
            raise InputError("ingredients needs at least one ManagedPtr")
        managers = {id(p._m) for p in ptrs}
        if len(managers) != 1:
            raise InputError("ingredients takes blocks of a single memory manager")
        self._ptrs = ptrs
        self._const = const
        self._pinned: list[Block] = []

    def __enter__(self) -> tuple[np.ndarray, ...]:
        m = self._ptrs[0]._m
        distinct = {id(p._b): p._b.nbytes for p in self._ptrs}  # type: ignore[union-attr]
        total = sum(distinct.values())
        if total > m.limit:
            raise OutOfMemoryBudget(total, 0, m.limit, f"ingredients of {len(distinct)} blocks")
        arrays = []
        with m.ingredients_lock:
            try:
                for p in self._ptrs:
                    arrays.append(m.pin_block(p._b, self._const))  # type: ignore[arg-type]
                    self._pinned.append(p._b)  # type: ignore[arg-type]
            except BaseException:
                self.__exit__()
                raise
        return tuple(arrays)

    def __exit__(self, *exc: object) -> None:
        m = self._ptrs[0]._m
        while self._pinned:
            m.unpin_block(self._pinned.pop())


class _Unset(FillOrigin):
    """Origin of a block whose content is given right after it is made (zeros until)."""

    __slots__ = ()


_UNSET = _Unset()


def _check_shape(shape: int | Iterable[int]) -> tuple[int, ...]:
    if type(shape) is tuple and all(type(s) is int and s >= 0 for s in shape):
        return shape
    if isinstance(shape, (int, np.integer)):
        shape = (int(shape),)
    try:
        out = tuple(int(s) for s in shape)  # type: ignore[union-attr]
    except TypeError as error:
        raise TypeError(f"shape must be an int or a tuple of ints, got {shape!r}") from error
    if any(s < 0 for s in out):
        raise InputError(f"shape {out} has a negative dimension")
    return out
