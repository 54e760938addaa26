"""sph.threads: per-thread shares on Python threads, the same as a serial loop."""

from __future__ import annotations

import threading

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sphooc.sph.threads import run_per_thread, thread_share, threaded


@numba.njit(cache=True)
def _shares(start, stop, threads):  # pragma: no cover - compiled
    out = np.empty((threads, 2), dtype=np.int64)
    for thread in range(threads):
        lo, hi = thread_share(start, stop, thread, threads)
        out[thread, 0] = lo
        out[thread, 1] = hi
    return out


@given(st.integers(-50, 50), st.integers(0, 10_000), st.integers(1, 64))
def test_thread_shares_tile_the_range_in_order(start, length, threads):
    shares = _shares(start, start + length, threads)
    assert shares[0, 0] == start and shares[-1, 1] == start + length
    assert np.all(shares[1:, 0] == shares[:-1, 1])  # contiguous, in order
    sizes = shares[:, 1] - shares[:, 0]
    assert sizes.min() >= 0 and sizes.max() - sizes.min() <= 1  # balanced


@numba.njit(cache=True, nogil=True)
def _square_share(values, out, thread, threads):  # pragma: no cover - compiled
    lo, hi = thread_share(0, values.size, thread, threads)
    for i in range(lo, hi):
        out[i] = values[i] * values[i]


_square = threaded(_square_share)


@pytest.mark.parametrize("threads", [1, 2, 3, 7])
def test_the_shares_of_a_kernel_do_every_row_once(threads):
    values = np.arange(1001, dtype=np.float64)
    out = np.full(values.size, np.nan)
    run_per_thread(lambda thread: _square_share(values, out, thread, threads), threads)
    np.testing.assert_array_equal(out, values * values)


def test_threaded_runs_the_shares_on_numba_s_threads():
    values = np.arange(1001, dtype=np.float64)
    out = np.full(values.size, np.nan)
    _square(values, out)
    np.testing.assert_array_equal(out, values * values)
    assert _square.__doc__ == _square_share.py_func.__doc__


def test_every_share_runs_once_and_share_zero_in_the_caller():
    seen: dict[int, str] = {}
    lock = threading.Lock()

    def share(thread: int) -> None:
        with lock:
            assert thread not in seen
            seen[thread] = threading.current_thread().name

    run_per_thread(share, 4)
    assert sorted(seen) == [0, 1, 2, 3]
    assert seen[0] == threading.current_thread().name


def test_an_error_in_another_share_is_raised():
    def share(thread: int) -> None:
        if thread == 1:
            raise ValueError("share 1 failed")

    with pytest.raises(ValueError, match="share 1 failed"):
        run_per_thread(share, 2)


def test_an_interrupt_waits_for_the_other_shares():
    # Share 1 holds on for a while; share 0 is interrupted at once. The caller must not
    # get the KeyboardInterrupt before share 1 is done (it still writes its output).
    done = threading.Event()
    never = threading.Event()

    def share(thread: int) -> None:
        if thread == 0:
            raise KeyboardInterrupt
        never.wait(1.0)
        done.set()

    with pytest.raises(KeyboardInterrupt):
        run_per_thread(share, 2)
    assert done.is_set()


def test_a_signal_while_waiting_is_raised_after_the_shares():
    # Ctrl-C reaches the calling thread while it waits for share 1: it keeps waiting,
    # then raises the KeyboardInterrupt.
    import os
    import signal

    done = threading.Event()
    never = threading.Event()

    def share(thread: int) -> None:
        if thread == 1:
            os.kill(os.getpid(), signal.SIGINT)
            never.wait(1.0)
            done.set()

    with pytest.raises(KeyboardInterrupt):
        run_per_thread(share, 2)
    assert done.is_set()


# Python 3.12+ warns that forking a multi-threaded process may deadlock: that is the case
# tested here.
@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_a_forked_child_runs_its_shares_on_a_pool_of_its_own():
    # The parent's pool threads do not exist in a fork; a call there must not wait
    # on them forever.
    import multiprocessing

    together = threading.Barrier(3, timeout=60)
    # The parent's pool is started with both its threads (the shares meet at a barrier).
    run_per_thread(lambda thread: together.wait(), 3)

    context = multiprocessing.get_context("fork")
    child = context.Process(target=run_per_thread, args=(_noop_share, 3))
    child.start()
    child.join(timeout=60)
    alive = child.is_alive()
    if alive:
        child.kill()
    assert not alive and child.exitcode == 0


def _noop_share(thread: int) -> None:
    del thread
