"""Block buffers kept for reuse, so loads neither fault in fresh memory nor grow the heap.

Freeing a block buffer and allocating the next one costs twice: a fresh buffer must be
faulted in (and, in a memory cgroup at its limit, memory reclaimed first), and glibc
keeps freed multi-MiB buffers in per-thread arenas, so the process grows past the budget
when I/O threads allocate and the main thread frees. The manager therefore keeps evicted
buffers here, counted inside its memory budget, and hands them to the next load of the
same size. Buffers are raw ``uint8`` arrays; from :data:`POOL_MIN_BYTES` on they are a little
larger than the block, and blocks are views of them that start on an ``ALIGN`` boundary,
so that the swap can move them with direct I/O (``O_DIRECT`` needs page-aligned memory).
Smaller blocks are pooled too, in buffers of exactly their size (malloc's 16-byte
alignment suits every dtype, and they never use direct I/O): freed to malloc, buffers
of a few KiB stay in the heap or arena of the thread that allocated them, and with I/O
threads loading and the main thread evicting, each arena grows to its own peak, which
at 16 KiB blocks came to twice the budget (``bench/ooc_peakmem.py``). Blocks whose size
is a multiple of 2 MiB start on a 2 MiB boundary instead: numpy asks for transparent huge pages on
buffers of 4 MiB and more, and a buffer made only of huge pages reaches the disk in a
few large requests (a virtio disk takes at most a few hundred memory segments per
request, so 4 KiB pages cut a 4 MiB transfer into several; ``bench/ooc_direct_read.py``
measures the difference). The padding before the aligned start is
never touched, so it takes no memory.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ALIGN", "HUGE_PAGE", "POOL_MIN_BYTES", "BufferPool", "alignment", "is_buffer_of",
           "read_only_view", "shaped"]

_U8 = np.dtype(np.uint8)


ALIGN = 4096
"""Alignment of pooled block buffers, and of direct-I/O swap offsets (a page)."""

HUGE_PAGE = 2 << 20
"""Alignment of buffers for blocks whose size is a multiple of it."""

POOL_MIN_BYTES = 128 << 10
"""Blocks from this size on get page-aligned, padded buffers (direct I/O); smaller ones
unpadded buffers of their own size."""


def shaped(raw: np.ndarray | None, nbytes: int, shape: tuple[int, ...],
           dtype: np.dtype) -> np.ndarray:
    """A block array over ``raw``, or over a new buffer for ``nbytes`` bytes when None.

    The array starts at the first :func:`alignment` boundary inside the buffer (at its
    start for blocks below :data:`POOL_MIN_BYTES`).
    """
    align = alignment(nbytes)
    if raw is None:
        raw = np.empty(nbytes + align, _U8)
    start = -raw.__array_interface__["data"][0] % align if align else 0
    return raw[start:start + nbytes].view(dtype).reshape(shape)


def alignment(nbytes: int) -> int:
    """Where a pooled buffer for a block of ``nbytes`` starts: a 2 MiB boundary for
    multiples of 2 MiB, else a page, and no alignment (0) below :data:`POOL_MIN_BYTES`;
    it is also the buffer's padding in bytes."""
    if nbytes < POOL_MIN_BYTES:
        return 0
    return HUGE_PAGE if nbytes % HUGE_PAGE == 0 else ALIGN


def is_buffer_of(raw: object, nbytes: int) -> bool:
    """Whether ``raw`` is a buffer that :func:`shaped` makes for a block of ``nbytes``."""
    return (isinstance(raw, np.ndarray) and raw.base is None and raw.dtype == _U8
            and raw.ndim == 1 and raw.nbytes == nbytes + alignment(nbytes))


class BufferPool:
    """Free raw buffers by size, oldest first (the caller holds the manager lock)."""

    __slots__ = ("_free",)

    def __init__(self) -> None:
        self._free: dict[int, list[np.ndarray]] = {}

    def take(self, nbytes: int) -> np.ndarray | None:
        """A buffer for a block of exactly ``nbytes``, or None."""
        bufs = self._free.get(nbytes)
        return bufs.pop() if bufs else None

    def put(self, raw: np.ndarray, nbytes: int) -> None:
        """Keep ``raw``, made by :func:`shaped` for blocks of ``nbytes``, for reuse."""
        self._free.setdefault(nbytes, []).append(raw)

    def drop(self, nbytes: int) -> int:
        """Release buffers until at least ``nbytes`` (block bytes) are gone; returns the
        block bytes released."""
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


def read_only_view(data: np.ndarray) -> np.ndarray:
    """A view of ``data`` (C-contiguous) whose writeable flag cannot be set again.

    Its base is a read-only buffer, so ``a.flags.writeable = True`` raises instead of
    letting writes through a const pin that the manager would not save.
    """
    raw = memoryview(data.reshape(-1).view(np.uint8)).toreadonly()
    return np.frombuffer(raw, dtype=np.uint8).view(data.dtype).reshape(data.shape)
