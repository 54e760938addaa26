"""Feedback on long work: items done, rate and time left, on a terminal or in a log.

On a terminal a :class:`Progress` is a tqdm bar; when stderr is not a terminal (a batch
job, a pipe) it writes one line every ``interval`` seconds, such as::

    project: 12,000,000 / 30,000,000 particles (40 %), 2.1e+05 particles/s, ETA 1 min 26 s

and one line when the work is done. Library calls stay quiet unless asked
(``progress=True``); the command line shows it unless given ``--no-progress``.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, TextIO

from sphooc.errors import InputError

__all__ = ["INTERVAL_ENV", "Progress", "as_progress", "format_duration"]

#: Environment variable with the seconds between log lines off a terminal (default 15).
INTERVAL_ENV = "SPHOOC_PROGRESS_INTERVAL"
_DEFAULT_INTERVAL = 15.0


def format_duration(seconds: float) -> str:
    """``seconds`` as ``"42 s"``, ``"3 min 05 s"`` or ``"2 h 07 min"``."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


def _interval_from_env() -> float:
    text = os.environ.get(INTERVAL_ENV)
    if text is None or not text.strip():
        return _DEFAULT_INTERVAL
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{INTERVAL_ENV} must be a number of seconds, got {text!r}") from None
    if not value >= 0:
        raise InputError(f"{INTERVAL_ENV} must be >= 0 seconds, got {text!r}")
    return value


class Progress:
    """Count items (particles) of a long job and show how far it is.

    Parameters
    ----------
    total : int, optional
        Items expected (no percentage or ETA without it).
    desc : str
        What the job is, first on every line (``"project"``).
    unit : str
        What is counted (``"particles"``).
    stream : file, optional
        Where to write; ``sys.stderr`` when omitted.
    interval : float, optional
        Seconds between log lines off a terminal; ``$SPHOOC_PROGRESS_INTERVAL`` or 15.
    terminal : bool, optional
        Draw a tqdm bar (True) or write log lines (False); by default a bar when
        ``stream`` is a terminal.
    clock : callable
        Seconds, monotonic (injected by tests).
    enabled : bool
        False makes every method a no-op.
    """

    def __init__(self, total: int | None = None, *, desc: str = "", unit: str = "particles",
                 stream: TextIO | None = None, interval: float | None = None,
                 terminal: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 enabled: bool = True) -> None:
        self.total = None if total is None else int(total)
        self.desc = desc
        self.unit = unit
        self.enabled = bool(enabled)
        self.done = 0
        self._stream = stream
        self._clock = clock
        self._interval = _interval_from_env() if interval is None else float(interval)
        self._start = clock()
        self._last = self._start
        self._closed = False
        self._bar: Any = None
        if not self.enabled:
            return
        out = self._out()
        if terminal is None:
            isatty = getattr(out, "isatty", None)
            terminal = bool(isatty and isatty())
        if terminal:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, desc=desc or None, unit=" " + unit,
                             unit_scale=True, file=out, leave=True, dynamic_ncols=True)

    def _out(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    @property
    def rate(self) -> float:
        """Items per second so far (0 before any time has passed)."""
        elapsed = self._clock() - self._start
        return self.done / elapsed if elapsed > 0 else 0.0

    def line(self) -> str:
        """The log line for the current state."""
        head = f"{self.desc}: " if self.desc else ""
        rate = self.rate
        if self.total:
            share = 100.0 * self.done / self.total
            left = (self.total - self.done) / rate if rate > 0 else float("nan")
            return (f"{head}{self.done:,} / {self.total:,} {self.unit} ({share:.0f} %), "
                    f"{rate:.2g} {self.unit}/s, ETA {format_duration(left)}")
        return f"{head}{self.done:,} {self.unit}, {rate:.2g} {self.unit}/s"

    def update(self, n: int) -> None:
        """Count ``n`` more items done; write a log line when ``interval`` has passed."""
        if not self.enabled or self._closed:
            return
        self.done += int(n)
        if self._bar is not None:
            self._bar.update(int(n))
            return
        now = self._clock()
        if now - self._last >= self._interval:
            self._last = now
            self._write(self.line())

    def note(self, text: str) -> None:
        """Write one line of text (above the bar on a terminal)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.write(text, file=self._out())
        else:
            self._write(text)

    def _write(self, text: str) -> None:
        out = self._out()
        out.write(text + "\n")
        out.flush()

    def close(self) -> None:
        """End the bar, or write the closing line (items, time taken, rate)."""
        if not self.enabled or self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
            return
        head = f"{self.desc}: " if self.desc else ""
        elapsed = self._clock() - self._start
        self._write(f"{head}done, {self.done:,} {self.unit} in {format_duration(elapsed)} "
                    f"({self.rate:.2g} {self.unit}/s)")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        elif self._bar is not None:
            self._closed = True
            self._bar.close()
        else:
            self._closed = True  # no "done" line for work that failed


def as_progress(progress: bool | Progress | None, total: int | None = None,
                desc: str = "") -> tuple[Progress, bool]:
    """The reporter behind a ``progress=`` argument, and whether the caller owns it.

    Parameters
    ----------
    progress : bool, Progress or None
        True for a new :class:`Progress`; None or False for a silent one; a
        :class:`Progress` is used as it is (its owner closes it).
    total, desc
        For a new reporter.

    Returns
    -------
    (Progress, bool)
        The reporter, and True when the caller made it (and must close it).
    """
    if isinstance(progress, Progress):
        return progress, False
    if progress is not None and not isinstance(progress, bool):
        raise InputError(f"progress must be True, False, None or a Progress, got {progress!r}")
    return Progress(total, desc=desc, enabled=bool(progress)), True
