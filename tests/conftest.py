"""Shared fixtures: where the real simulation files live, and waiting without races.

Tests must pass on a busy machine: a test that waits for another thread or process
waits for a condition (``wait_until``, ``read_line``) with a generous timeout, never
for a fixed time, and interrupts work at a point the code under test reaches (an
event it sets, a task that blocks until the test releases it), never by racing it.
"""

from __future__ import annotations

import os
import selectors
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import pytest
from hypothesis import HealthCheck, settings

# The real third-party files sit beside the project, never inside it.
_DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SHARED_DATA = Path(os.environ.get("SPHOOC_SHARED_DATA", _DEFAULT_DATA)).resolve()

# Long enough for a loaded machine; only a hang takes this long.
WAIT_TIMEOUT_S = 120.0

# No time limits on examples: on a loaded machine an example may take many times its
# usual time, and that says nothing about the code under test.
settings.register_profile(
    "sphooc", deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("sphooc")

# A shell starts background jobs (``cmd &`` in a script, many CI runners) with SIGINT
# ignored, and Python then keeps it ignored: a Ctrl-C test would see no
# KeyboardInterrupt, and the subprocesses the tests start would inherit the ignored
# signal. Every test that interrupts something needs Python's own handler, so the suite
# installs it (subprocesses then start with the default disposition).
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGTERM) == signal.SIG_IGN:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data``; skips the test when the folder is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent")
    return SHARED_DATA


def _wait_until(condition: Callable[[], object], what: str,
                timeout: float = WAIT_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"still waiting for {what} after {timeout:.0f} s")
        time.sleep(0.002)


def _read_line(stream: IO[str], what: str, timeout: float = WAIT_TIMEOUT_S) -> str:
    # The child writes whole lines and flushes, so one readable pipe holds a whole line.
    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        if not selector.select(timeout):
            raise AssertionError(f"still waiting for {what} after {timeout:.0f} s")
    return stream.readline()


@pytest.fixture(scope="session")
def wait_until() -> Callable[..., None]:
    """``wait_until(condition, what, timeout=120)``: poll until ``condition()`` is true.

    Raises AssertionError naming ``what`` after ``timeout`` seconds.
    """
    return _wait_until


@pytest.fixture(scope="session")
def read_line() -> Callable[..., str]:
    """``read_line(stream, what, timeout=120)``: the next line of a child's text pipe.

    Returns ``""`` when the child closed the pipe (it ended); raises AssertionError
    naming ``what`` when nothing came for ``timeout`` seconds.
    """
    return _read_line


@pytest.fixture(autouse=True)
def _default_manager_restored():
    """Leave the process-wide default memory manager as the test found it.

    Commands run in-process (``main([... "--memory-limit", "256KiB"])``) configure the
    default; without this, a later test would run under that budget.
    """
    from sphooc.ooc import config

    saved = config._default
    yield
    with config._default_lock:
        config._default = saved
