"""ooc.progress: particles done, rate and ETA, as a log line off a terminal."""

from __future__ import annotations

import io
import re

import pytest

from sphooc.errors import InputError
from sphooc.ooc.progress import INTERVAL_ENV, Progress, as_progress, format_duration


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_log_lines_every_interval_with_count_rate_and_eta() -> None:
    clock, out = _Clock(), io.StringIO()
    progress = Progress(1_000_000, desc="project", stream=out, interval=15.0, clock=clock,
                        terminal=False)
    clock.now += 10.0
    progress.update(100_000)
    assert out.getvalue() == ""  # before the first interval: nothing yet
    clock.now += 10.0
    progress.update(300_000)  # 400k in 20 s: 2e4/s, 600k left: 30 s
    assert out.getvalue() == (
        "project: 400,000 / 1,000,000 particles (40 %), 2e+04 particles/s, ETA 30 s\n")
    clock.now += 5.0
    progress.update(100_000)
    assert out.getvalue().count("\n") == 1  # 5 s since the last line
    clock.now += 95.0
    progress.update(500_000)
    progress.close()
    lines = out.getvalue().splitlines()
    assert lines[1].startswith("project: 1,000,000 / 1,000,000 particles (100 %)")
    assert lines[2] == "project: done, 1,000,000 particles in 2 min 00 s (8.3e+03 particles/s)"
    progress.close()  # idempotent
    assert len(out.getvalue().splitlines()) == 3


def test_unknown_total_gives_count_and_rate() -> None:
    clock, out = _Clock(), io.StringIO()
    progress = Progress(None, desc="grid", stream=out, interval=0.0, clock=clock,
                        terminal=False)
    clock.now += 4.0
    progress.update(2000)
    assert out.getvalue() == "grid: 2,000 particles, 5e+02 particles/s\n"


def test_failed_work_writes_no_done_line() -> None:
    out = io.StringIO()
    with pytest.raises(RuntimeError), Progress(10, stream=out, interval=1e9, terminal=False):
        raise RuntimeError("boom")
    assert out.getvalue() == ""


def test_disabled_progress_is_silent() -> None:
    out = io.StringIO()
    progress, owned = as_progress(False, total=10)
    assert owned and not progress.enabled
    progress._stream = out
    progress.update(10)
    progress.note("compiling")
    progress.close()
    assert out.getvalue() == ""
    given = Progress(5, stream=out, terminal=False)
    assert as_progress(given) == (given, False)
    with pytest.raises(InputError, match="progress must be"):
        as_progress("yes")


def test_terminal_draws_a_tqdm_bar() -> None:
    out = io.StringIO()
    with Progress(1000, desc="project", stream=out, terminal=True) as progress:
        progress.update(500)
        progress.note("a note")
    text = out.getvalue()
    assert "a note" in text
    assert re.search(r"project: +\d+%", text) or "500" in text


def test_interval_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(INTERVAL_ENV, "0")
    out = io.StringIO()
    progress = Progress(10, stream=out, terminal=False)
    progress.update(1)
    assert out.getvalue().count("\n") == 1
    monkeypatch.setenv(INTERVAL_ENV, "soon")
    with pytest.raises(InputError, match=INTERVAL_ENV):
        Progress(10, stream=out, terminal=False)


def test_format_duration() -> None:
    assert format_duration(42.4) == "42 s"
    assert format_duration(185) == "3 min 05 s"
    assert format_duration(7620) == "2 h 07 min"
    assert format_duration(float("nan")) == "?"
