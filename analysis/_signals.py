"""Ctrl-C and SIGTERM stop a command cleanly: one line for the user, nothing left behind.

Both signals raise :class:`KeyboardInterrupt` in the main thread (SIGTERM as its
subclass :class:`Terminated`), so every ``with`` block unwinds: outputs being written are
removed (:mod:`sphooc.ooc.atomic`), memory managers close and delete their swap files.
Further signals are ignored while that happens, so a second Ctrl-C cannot cut the
clean-up short; SIGKILL still ends the process at once. Long numba kernels run in
bounded pieces (:mod:`sphooc.mapper.snsb`), so a signal acts within a fraction of a
second: Python handles it between two pieces.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any, NoReturn

__all__ = ["Terminated", "exit_process", "interrupt_exit_status", "run_interruptible",
           "stop_on_signals"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by SIGTERM."""


# Set by run_interruptible when a signal stopped the command (see exit_process).
_stopped_by_signal = False


def _handler(signum: int, _frame: FrameType | None) -> None:
    # Ignore the next ones: the clean-up that this exception starts must run to its end.
    for other in _SIGNALS:
        signal.signal(other, signal.SIG_IGN)
    if signum == signal.SIGTERM:
        raise Terminated
    raise KeyboardInterrupt


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise KeyboardInterrupt (SIGTERM: Terminated).

    The previous handlers are restored at the end. Outside the main thread nothing is
    changed (Python delivers signals to the main thread only).
    """
    try:
        previous = {signum: signal.signal(signum, _handler) for signum in _SIGNALS}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def interrupt_exit_status(interrupt: KeyboardInterrupt) -> int:
    """The shell's exit status for a process stopped by the signal behind ``interrupt``."""
    signum = signal.SIGTERM if isinstance(interrupt, Terminated) else signal.SIGINT
    return 128 + int(signum)


def run_interruptible(command: str, func: Callable[[Any], Any], args: Any) -> int:
    """Run a sub-command; a Ctrl-C or SIGTERM ends it with one line and status 130/143.

    Parameters
    ----------
    command : str
        The sub-command's name, for the message.
    func : callable
        The sub-command, called as ``func(args)``; returns an exit status or None.
    args : argparse.Namespace
        Its parsed options.

    Returns
    -------
    int
        ``func``'s status (0 for None), or 128 + the signal number when interrupted.
    """
    with stop_on_signals():
        try:
            return int(func(args) or 0)
        except KeyboardInterrupt as interrupt:
            what = "SIGTERM" if isinstance(interrupt, Terminated) else "Ctrl-C"
            print(f"sphooc {command}: stopped by {what}; no partial output was kept",
                  file=sys.stderr)
            global _stopped_by_signal
            _stopped_by_signal = True
            return interrupt_exit_status(interrupt)


def exit_process(status: int) -> NoReturn:
    """End the process with ``status``; at once, without module teardown, after a signal.

    After a normal run this is ``sys.exit(status)``. After :func:`run_interruptible`
    stopped a command on Ctrl-C or SIGTERM, the outputs are already removed and the
    user has the message; what is left is the interpreter's teardown of the 1600
    modules a command imports (numba, llvmlite, astropy, scipy, ...), 1 to 2 s on a
    busy machine, which would keep a stopped command alive past the second the user
    expects. So the exit handlers run (memory managers delete their swap, I/O threads
    stop: ``weakref.finalize`` and ``atexit`` callbacks), the standard streams are
    flushed, and the process ends with ``os._exit``. Only for the console entry points,
    never inside a caller's process (tests call :func:`sphooc.analysis.cli.main`).

    Parameters
    ----------
    status : int
        Exit status.
    """
    if not _stopped_by_signal:
        sys.exit(status)
    # The handlers atexit would run at a normal exit (CPython's own entry for it; the
    # module has no public one). Their errors are reported, as at a normal exit.
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)
