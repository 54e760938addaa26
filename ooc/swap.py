"""Swap storage: one private swap file per manager, addressed through a free-chunk list.

The swap file is made in a private directory (mode 0700) inside ``swap_dir``, itself 0600,
and is unlinked right after it is opened: only the file descriptor keeps it, so the kernel
frees its space when the descriptor is closed or the process dies, even by SIGKILL or the
OOM killer. The empty private directory stays while the swap is open (it names the swap's
place in statistics, errors and policy calls) and is removed by :meth:`FileSwap.close`,
which also runs at interpreter exit and when the object is collected; a killed process
leaves at most that empty directory, never swap data. Reads and writes are
``os.preadv``/``os.pwritev`` straight into the numpy buffers (they release the GIL).
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
import weakref
from collections.abc import Callable

import numpy as np

from ._errors import SwapFullError
from ._freelist import Extent, FreeList

__all__ = ["FileSwap", "SwapPolicy"]

SwapPolicy = str | Callable[[int, int, str], bool | int]
"""``"fail"``, ``"extend"``, or ``policy(needed, free, directory) -> bool | int``."""

_EXTEND_STEP = 64 << 20  # grow the swap by at least this much, to keep extensions rare


def _transfer(extents: list[Extent], array: np.ndarray,
              call: Callable[[memoryview, int], int]) -> int:
    """Move an array's bytes to or from its extents, one system call per piece, until
    each piece is complete (short reads and writes are retried)."""
    if not array.flags.c_contiguous:
        raise ValueError("swap I/O needs a C-contiguous array")
    view = memoryview(array.reshape(-1).view(np.uint8))
    pos = 0
    for offset, length in extents:
        done = 0
        while done < length:
            done += call(view[pos + done:pos + length], offset + done)
        pos += length
    return pos


def _open_unlinked(path: str) -> int:
    """Create ``path`` (0600, must not exist), unlink it at once; return its descriptor."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.unlink(path)
    except OSError:
        os.close(fd)
        raise
    return fd


def _remove(fd: int, directory: str) -> None:
    # Closing the descriptor frees the unlinked file's space; the directory is then empty.
    with contextlib.suppress(OSError):
        os.close(fd)
    with contextlib.suppress(OSError):
        os.rmdir(directory)


class FileSwap:
    """Swap space in one file: allocation of extents, policies when full, raw I/O.

    Parameters
    ----------
    swap_dir : str, optional
        Where the private swap directory is made; default ``SPHOOC_SWAP_DIR`` or the
        system temporary directory.
    swap_limit : int, optional
        Hard cap of the swap size in bytes; default the free disk space.
    swap_size : int, optional
        Initial swap capacity in bytes; default ``swap_limit`` or, without one, the free
        disk space at creation.
    policy : str or callable
        What to do when a block does not fit even after dropping const copies:
        ``"fail"`` raises :class:`ooc.SwapFullError`; ``"extend"`` grows the capacity
        while the disk has room, never past ``swap_limit``; a callable
        ``policy(needed, free, directory)`` returns False (fail), True (extend as
        ``"extend"``) or a number of bytes to add.
    reclaim : callable, optional
        ``reclaim(nbytes) -> int`` frees swap copies that are not needed (const copies of
        resident blocks); asked before the policy.
    drop_cache : bool
        Advise the kernel to drop the page cache of swap data after each transfer, so
        swapped blocks do not also sit in the page cache.
    """

    def __init__(self, swap_dir: str | None = None, swap_limit: int | None = None,
                 swap_size: int | None = None, policy: SwapPolicy = "fail",
                 reclaim: Callable[[int], int] | None = None, drop_cache: bool = True) -> None:
        if not (policy in ("fail", "extend") or callable(policy)):
            raise ValueError(f'swap_policy must be "fail", "extend" or a callable, got {policy!r}')
        if swap_dir is None:
            swap_dir = os.environ.get("SPHOOC_SWAP_DIR") or tempfile.gettempdir()
        parent = swap_dir
        if not os.path.isdir(parent):
            raise FileNotFoundError(f"swap_dir {parent!r} is not a directory")
        self.policy = policy
        self.swap_limit = swap_limit
        self.drop_cache = drop_cache and hasattr(os, "posix_fadvise")
        self._reclaim = reclaim
        self.directory = tempfile.mkdtemp(prefix="sphooc-swap-", dir=parent)  # mode 0700
        self.path = os.path.join(self.directory, "swap.0")  # the name it had; now unlinked
        try:
            self._fd = _open_unlinked(self.path)
        except OSError:
            with contextlib.suppress(OSError):
                os.rmdir(self.directory)
            raise
        self._finalizer = weakref.finalize(self, _remove, self._fd, self.directory)
        if swap_size is None:
            swap_size = swap_limit if swap_limit is not None else self._disk_free()
        if swap_limit is not None:
            swap_size = min(swap_size, swap_limit)
        self._free = FreeList(int(swap_size))

    # -- space ---------------------------------------------------------------------------
    @property
    def capacity(self) -> int:
        """Current swap capacity in bytes."""
        return self._free.capacity

    @property
    def free_bytes(self) -> int:
        """Free bytes of the current capacity."""
        return self._free.free_bytes

    @property
    def used_bytes(self) -> int:
        """Bytes held by stored blocks."""
        return self._free.capacity - self._free.free_bytes

    @property
    def free_chunks(self) -> list[Extent]:
        """The free list, ``(offset, length)`` sorted by offset."""
        return self._free.chunks

    def _disk_free(self) -> int:
        # Free space of the file system holding the (unlinked) swap file, unprivileged.
        st = os.fstatvfs(self._fd)
        return st.f_bavail * st.f_frsize

    def allocate(self, nbytes: int) -> list[Extent]:
        """Reserve room for ``nbytes``: first fit, split over gaps, drop const copies, policy.

        Raises
        ------
        SwapFullError
            When the policy refuses to grow the swap or the disk/limit has no room.
        """
        extents = self._free.allocate(nbytes)
        if extents is None and self._reclaim is not None:
            self._reclaim(nbytes - self._free.free_bytes)
            extents = self._free.allocate(nbytes)
        while extents is None:
            self._apply_policy(nbytes)
            extents = self._free.allocate(nbytes)
        return extents

    def release(self, extents: list[Extent]) -> None:
        """Give extents back to the free list."""
        self._free.release(extents)

    def _apply_policy(self, nbytes: int) -> None:
        short = nbytes - self._free.free_bytes
        decision: bool | int = self.policy == "extend"
        if callable(self.policy):
            decision = self.policy(nbytes, self._free.free_bytes, self.directory)
        if decision is False or decision is None or decision == 0:
            reason = "policy refused to extend" if callable(self.policy) else 'swap_policy="fail"'
            raise SwapFullError(self.directory, nbytes, self._free.free_bytes, reason)
        want = max(short, _EXTEND_STEP) if decision is True else max(int(decision), short)
        room = self._disk_free() - (self._file_size_pending())
        if self.swap_limit is not None:
            room = min(room, self.swap_limit - self._free.capacity)
        if room < short:
            why = "swap_limit reached" if self.swap_limit is not None else "disk full"
            raise SwapFullError(self.directory, nbytes, self._free.free_bytes, why)
        self._free.grow(min(want, room))

    def _file_size_pending(self) -> int:
        # Capacity handed out but not yet written lies in the sparse file's future.
        return max(0, self._free.capacity - os.fstat(self._fd).st_size)

    # -- I/O -------------------------------------------------------------------------------
    def write(self, extents: list[Extent], data: np.ndarray) -> int:
        """Write a C-contiguous array into its extents; returns the bytes written."""
        n = _transfer(extents, data, self._pwrite)
        self._drop_cache(extents)
        return n

    def read(self, extents: list[Extent], out: np.ndarray) -> int:
        """Read extents into a C-contiguous array; returns the bytes read."""
        n = _transfer(extents, out, self._pread)
        self._drop_cache(extents)
        return n

    def _drop_cache(self, extents: list[Extent]) -> None:
        # The block now lives in our buffer (read) or is on its way to disk (write): its
        # page-cache copy would only double the memory charged to this process's cgroup.
        # DONTNEED drops clean pages now and starts write-back of dirty ones.
        if self.drop_cache:
            for offset, length in extents:
                os.posix_fadvise(self._fd, offset, length, os.POSIX_FADV_DONTNEED)

    def _pwrite(self, view: memoryview, offset: int) -> int:
        try:
            return os.pwritev(self._fd, [view], offset)
        except OSError as error:
            if error.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                raise SwapFullError(self.directory, len(view), 0,
                                    os.strerror(error.errno)) from error
            raise

    def _pread(self, view: memoryview, offset: int) -> int:
        n = os.preadv(self._fd, [view], offset)
        if n == 0:
            raise OSError(f"swap file {self.path} (unlinked) ends before offset {offset}")
        return n

    def fileno(self) -> int:
        """The swap file's descriptor (the file is unlinked: ``/proc/self/fd/<fd>`` names it)."""
        return self._fd

    def close(self) -> None:
        """Close the swap file (freeing its space) and remove its private directory."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        """Whether the swap file has been removed."""
        return not self._finalizer.alive
