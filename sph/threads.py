"""Run one compiled ``nogil`` kernel call per thread on a shared pool of Python threads.

The compiled kernels take a thread number ``t`` and do that thread's share of the work
(e.g. the binning's work units ``t, t + threads, ...`` into its own private image).
Running those calls on Python threads instead of a ``numba.prange`` over the threads
gives the same results to the bit, and numba compiles the kernel without its parallel
pipeline: the mapper's deposit kernels compile in a third of the CPU time.
"""

from __future__ import annotations

import concurrent.futures
import functools
import os
import threading
from collections.abc import Callable

import numba

__all__ = ["run_per_thread", "thread_share", "threaded"]

_pool: concurrent.futures.ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def _forget_pool_in_child() -> None:
    # A forked child has none of the parent's pool threads: its first call must start
    # a pool of its own (the parent's would take the shares and never run them).
    global _pool, _pool_size, _pool_lock
    _pool = None
    _pool_size = 0
    _pool_lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool_in_child)


def _executor(threads: int) -> concurrent.futures.ThreadPoolExecutor:
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < threads:
            old = _pool
            _pool = concurrent.futures.ThreadPoolExecutor(
                max_workers=threads, thread_name_prefix="sphooc-kernel"
            )
            _pool_size = threads
            if old is not None:
                old.shutdown(wait=False)
        return _pool


def run_per_thread(call: Callable[[int], None], threads: int) -> None:
    """Call ``call(t)`` for ``t`` in ``range(threads)``, concurrently, and wait for all.

    Parameters
    ----------
    call : callable
        One thread's share of the work; a compiled ``nogil`` function releases the GIL,
        so the calls run in parallel.
    threads : int
        Number of calls (at least 1). With 1 the call runs in the calling thread.

    Notes
    -----
    Every call has finished when this returns or raises, also after a
    ``KeyboardInterrupt`` in the waiting thread: no kernel writes into an image after
    its caller has moved on. The first exception of a call is raised here.
    """
    if threads <= 1:
        call(0)
        return
    pool = _executor(threads - 1)
    # The calling thread does share 0 itself: one hand-off fewer per call.
    futures = [pool.submit(call, t) for t in range(1, threads)]
    interrupted: BaseException | None = None
    try:
        call(0)
    except BaseException as error:
        interrupted = error
    # Bounded pieces: waiting for the other shares is short, and must happen before the
    # caller may free or reuse the images they write into. A signal that arrives while
    # waiting is raised once they are done.
    while True:
        try:
            concurrent.futures.wait(futures)
            break
        except BaseException as error:
            interrupted = interrupted or error
    if interrupted is not None:
        raise interrupted
    for future in futures:
        future.result()


@numba.njit(cache=True, inline="always")
def thread_share(start: int, stop: int, thread: int, threads: int) -> tuple[int, int]:
    """Thread ``thread``'s contiguous part ``[lo, hi)`` of ``range(start, stop)``.

    The parts of ``threads`` threads tile the range in order, as a static ``prange``
    schedule does; compiled code only.
    """
    count = max(stop - start, 0)
    return start + count * thread // threads, start + count * (thread + 1) // threads


def threaded(share: Callable[..., None]) -> Callable[..., None]:
    """A Python function that runs a compiled kernel's shares on every numba thread.

    Parameters
    ----------
    share : numba dispatcher
        ``share(*arguments, thread, threads)`` does the part of the work of thread
        ``thread`` of ``threads`` (e.g. the rows of :func:`thread_share`), writing only
        its own outputs; compiled ``nogil``.

    Returns
    -------
    callable
        ``call(*arguments)``, with ``threads = numba.get_num_threads()`` of the calling
        thread, and the docstring of ``share``.
    """

    @functools.wraps(share.py_func if hasattr(share, "py_func") else share)
    def call(*arguments: object) -> None:
        threads = numba.get_num_threads()
        run_per_thread(lambda thread: share(*arguments, thread, threads), threads)

    return call
