"""Block buffers kept for reuse, so loads neither fault in fresh memory nor grow the heap.

Freeing a block buffer and allocating the next one costs twice: a fresh buffer must be
faulted in (and, in a memory cgroup at its limit, memory reclaimed first), and glibc
keeps freed multi-MiB buffers in per-thread arenas, so the process grows past the budget
when I/O threads allocate and the main thread frees. The manager therefore keeps evicted
buffers here, counted inside its memory budget, and hands them to the next load of the
same size. Buffers are raw ``uint8`` arrays; blocks are views of them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["POOL_MIN_BYTES", "BufferPool", "shaped"]

_U8 = np.dtype(np.uint8)


POOL_MIN_BYTES = 128 << 10
"""Blocks smaller than this get plain arrays: malloc serves them well, and a separate
buffer object would add about 100 bytes of bookkeeping per block."""


def shaped(raw: np.ndarray | None, nbytes: int, shape: tuple[int, ...],
           dtype: np.dtype) -> np.ndarray:
    """A block array over ``raw``, or over a new buffer of ``nbytes`` bytes when None
    (a plain array for blocks below :data:`POOL_MIN_BYTES`, which are not pooled)."""
    if raw is None:
        if nbytes < POOL_MIN_BYTES:
            return np.empty(shape, dtype)
        raw = np.empty(nbytes, _U8)
    return raw.view(dtype).reshape(shape)


class BufferPool:
    """Free raw buffers by size, oldest first (the caller holds the manager lock)."""

    __slots__ = ("_free",)

    def __init__(self) -> None:
        self._free: dict[int, list[np.ndarray]] = {}

    def take(self, nbytes: int) -> np.ndarray | None:
        """A buffer of exactly ``nbytes``, or None."""
        bufs = self._free.get(nbytes)
        return bufs.pop() if bufs else None

    def put(self, raw: np.ndarray) -> None:
        """Keep ``raw`` for reuse."""
        self._free.setdefault(raw.nbytes, []).append(raw)

    def drop(self, nbytes: int) -> int:
        """Release buffers until at least ``nbytes`` are gone; returns the bytes released."""
        gone = 0
        for size in sorted(self._free, reverse=True):
            bufs = self._free[size]
            while bufs and gone < nbytes:
                bufs.pop()
                gone += size
            if not bufs:
                del self._free[size]
            if gone >= nbytes:
                break
        return gone

    def clear(self) -> None:
        """Release every buffer."""
        self._free.clear()
