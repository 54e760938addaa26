"""SIGTERM and Ctrl-C stop a command with one line, status 128 + signal, nothing left.

Each run is a subprocess that signals itself at a known point (a hook on the first
slab written, on the first piece of the S-value kernel, or on the first piece of the
friends-of-friends linking), never after a sleep.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_RUN = """
import os, signal, sys
from sphooc.analysis.cli import main
from sphooc.mapper import snsb, zarr_io

when, signum = sys.argv[1], getattr(signal, sys.argv[2])
if when == "slab":  # the first slab of the grid is in the store
    real_write = zarr_io.ZarrGridWriter.write
    def write(self, *args):
        real_write(self, *args)
        os.kill(os.getpid(), signum)
    zarr_io.ZarrGridWriter.write = write
elif when == "piece":  # the first piece of the S-value kernel has run
    snsb.PIECE_EVALUATIONS = 1 << 10
    real_call = snsb.call_kernel
    def call(*args):
        real_call(*args)
        os.kill(os.getpid(), signum)
    snsb.call_kernel = call
elif when == "fof":  # the first piece of the friends-of-friends linking has run
    from sphooc.analysis import _fof, _fof_core

    _fof_core.PIECE_PARTICLES = 256
    real_link = _fof.link_runs
    pieces = []
    def link(*args):
        if pieces:
            sys.stderr.write("a second piece ran\\n")
        n_runs = len(args[2])
        if (args[8] - args[7] if len(args) == 11 else n_runs) >= n_runs:
            sys.stderr.write("one piece held every cell\\n")
        real_link(*args)
        pieces.append(1)
        os.kill(os.getpid(), signum)
    _fof.link_runs = link
if os.environ.get("SPHOOC_TEST_CONSOLE"):  # the console entry point, as `sphooc` runs it
    from sphooc.analysis.cli import console_main

    class Teardown:  # says whether the interpreter tore its modules down
        def __del__(self):
            sys.stderr.write("module teardown\\n")

    keep = Teardown()
    sys.argv = ["sphooc", *sys.argv[3:]]
    console_main()
sys.exit(main(sys.argv[3:]))
"""



def _run(tmp_path, when, signame, *argv, console=False):
    system_tmp = tmp_path / "system-tmp"
    system_tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(system_tmp)}
    if console:
        env["SPHOOC_TEST_CONSOLE"] = "1"
    if argv and argv[0] in ("project", "grid", "halos"):
        argv = (*argv, "--no-progress")  # stderr holds the stop message alone
    done = subprocess.run([sys.executable, "-c", _RUN, when, signame, *map(str, argv)],
                          capture_output=True, text=True, env=env, timeout=300, check=False)
    assert list(system_tmp.iterdir()) == []  # no swap or scratch left in the temp dir
    system_tmp.rmdir()
    return done


def _check_grid_stopped(snapshot, tmp_path, signame, status, *, console=False):
    # A signal while ``sphooc grid`` writes a slab: its exit status, one line saying so,
    # and nothing left of the output or of the swap.
    swap = tmp_path / "swap"
    swap.mkdir()
    done = _run(tmp_path, "slab", signame, "grid", snapshot, "--resolution", "64",
                "--memory-limit", "1MiB", "--swap-dir", swap, "--out", tmp_path / "g.zarr",
                console=console)
    assert done.returncode == status, done.stderr
    what = "SIGTERM" if signame == "SIGTERM" else "Ctrl-C"
    assert done.stderr.strip().splitlines() == [
        f"sphooc grid: stopped by {what}; no partial output was kept"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S.hdf5", "swap"]
    assert list(swap.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize(("signame", "status"), [("SIGTERM", 143), ("SIGINT", 130)])
def test_signal_while_writing_a_grid_leaves_nothing(snapshot, tmp_path, signame, status):
    _check_grid_stopped(snapshot, tmp_path, signame, status)


@pytest.mark.slow
def test_ctrl_c_inside_the_s_value_kernel(snapshot, tmp_path):
    done = _run(tmp_path, "piece", "SIGINT", "project", snapshot, "--resolution", "64",
                "--out", tmp_path / "map.png")
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines() == [
        "sphooc project: stopped by Ctrl-C; no partial output was kept"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S.hdf5"]


@pytest.mark.slow
@pytest.mark.parametrize(("signame", "status", "memory"), [
    ("SIGINT", 130, []),  # linked in memory
    ("SIGTERM", 143, ["--memory-limit", "1MiB"]),  # by slabs, scratch in the swap dir
])
def test_signal_inside_the_fof_linking(snapshot, tmp_path, signame, status, memory):
    swap = tmp_path / "swap"
    swap.mkdir()
    done = _run(tmp_path, "fof", signame, "halos", snapshot, *memory, "--swap-dir", swap,
                "--out", tmp_path / "c.hdf5")
    assert done.returncode == status, done.stderr
    what = "SIGTERM" if signame == "SIGTERM" else "Ctrl-C"
    # One line: no traceback, and no second piece of the kernel ran.
    assert done.stderr.strip().splitlines() == [
        f"sphooc halos: stopped by {what}; no partial output was kept"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S.hdf5", "swap"]
    assert list(swap.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize(("signame", "status"), [("SIGTERM", 143), ("SIGINT", 130)])
def test_console_exits_at_once_after_a_signal(snapshot, tmp_path, signame, status):
    """The console entry point skips the module teardown after a signal (1-2 s of a
    busy machine), but still runs the exit handlers: the swap directory is removed."""
    _check_grid_stopped(snapshot, tmp_path, signame, status, console=True)


@pytest.mark.slow
def test_console_tears_down_normally_without_a_signal(snapshot, tmp_path):
    done = _run(tmp_path, "none", "SIGINT", "info", snapshot, console=True)
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines()[-1] == "module teardown"
