"""Make the C allocator return large freed buffers to the operating system.

glibc serves allocations below its (dynamic, up to 32 MiB) mmap threshold from heaps
and per-thread arenas and keeps what is freed there for reuse. An out-of-core run frees
and allocates tens-of-MB temporaries all the time, often in other threads than the ones
that allocated them, so the process's resident memory grows far past the budget the
manager keeps, until a memory cgroup or the OOM killer ends it. A fixed threshold of
64 KiB makes every buffer of that size and more its own mapping, unmapped when freed;
small objects are untouched. (At 1 MiB, the streaming gridder's bucket slices of 64 KiB
to 1 MiB fragmented the heap enough that a 1024^3 grid under a 2 GiB budget was
OOM-killed; see BENCHMARKS.md.)
The manager's own block buffers are pooled (``ooc._pool``), so they do not pay
for the fresh mappings.

Set ``SPHOOC_MALLOC_TUNING=0`` to leave the allocator alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["tune_allocator"]

# mallopt parameters from glibc's malloc.h.
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_THRESHOLD_BYTES = 64 << 10

_tuned: bool | None = None


def tune_allocator() -> bool:
    """Fix glibc's mmap and trim thresholds at 64 KiB, once per process.

    Returns
    -------
    bool
        Whether the allocator was tuned (False on other C libraries, or when
        ``SPHOOC_MALLOC_TUNING=0``).
    """
    global _tuned
    if _tuned is not None:
        return _tuned
    _tuned = False
    if os.environ.get("SPHOOC_MALLOC_TUNING", "1").strip().lower() in ("0", "no", "false"):
        return False
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _tuned = bool(mallopt(_M_MMAP_THRESHOLD, _THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _THRESHOLD_BYTES)
    )
    return _tuned
