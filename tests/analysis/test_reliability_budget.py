"""Every command stays within its memory budget: peak RSS <= budget + baseline + 64 MiB.

The baseline is the peak RSS of ``sphooc info`` on the same file, which imports what
the commands import and allocates nothing large. Peaks are the children's maximum RSS
(``getrusage(RUSAGE_CHILDREN)`` is cumulative, so every command runs from a fresh
measuring process). Every command first runs once on a tiny grid, unmeasured, so that
numba's on-disk cache holds its kernels: a first compilation (a fresh checkout) takes
LLVM's memory, 40 MiB more, which is no part of the command's budget. Figures are
measured in ``test_figures_budget.py`` (``.npy`` and ``.csv`` outputs here).
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

_MEASURE = """
import resource, subprocess, sys
done = subprocess.run([sys.executable, "-m", "sphooc", *sys.argv[1:]], capture_output=True,
                      text=True)
if done.returncode:
    sys.exit(done.stderr)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""
BUDGET = 16 << 20
SLACK = 64 << 20


@pytest.fixture(scope="module")
def snapshot(shared_data, tmp_path_factory):
    source = shared_data / "gadget4_lcdm_gas" / "snapshot_004.hdf5"
    if not source.exists():
        pytest.skip(f"{source} is absent")
    copy = tmp_path_factory.mktemp("budget") / "S.hdf5"
    shutil.copyfile(source, copy)
    return copy


def _peak(*argv) -> int:
    done = subprocess.run([sys.executable, "-c", _MEASURE, *map(str, argv)],
                          capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    return int(done.stdout.split()[-1])


def _warm(*argv) -> None:
    # In this process: the kernels land in numba's on-disk cache all the same, without
    # a fresh interpreter's imports per warm-up run.
    from sphooc.analysis.cli import main

    assert main([str(a) for a in argv]) == 0


@pytest.fixture(scope="module")
def baseline(snapshot):
    return _peak("info", snapshot)


COMMANDS = [
    ["project", "--resolution", "512", "--out", "{T}/p.npy"],
    ["grid", "--resolution", "96", "--out", "{T}/g.zarr"],
    ["halos", "--out", "{T}/c.hdf5"],
    ["profile", "--halo", "0", "--species", "dm", "--field", "density", "--out", "{T}/r.csv"],
    ["power", "--resolution", "32", "--out", "{T}/pw.csv"],
    ["power", "--resolution", "128", "--out", "{T}/pw.csv"],  # out of core
]
IDS = ["project-512", "grid-96", "halos", "profile", "power-32", "power-128"]


@pytest.fixture(scope="module")
def compiled(snapshot, tmp_path_factory):
    """Each command once on a tiny grid, so that its kernels are in numba's cache."""
    work = tmp_path_factory.mktemp("warm")
    done = set()
    for name, *options in COMMANDS:
        options = [o.format(T=work) for o in options]
        if "--resolution" in options:
            options[options.index("--resolution") + 1] = "8"
        if tuple(options) not in done:  # the two power runs warm up alike
            done.add(tuple(options))
            _warm(name, snapshot, *options, "--memory-limit", str(BUDGET))


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS, ids=IDS)
def test_peak_memory_of_each_command(snapshot, compiled, baseline, tmp_path, command):
    name, *options = command
    options = [o.format(T=tmp_path) for o in options]
    peak = _peak(name, snapshot, *options, "--memory-limit", str(BUDGET))
    print(f"{name}: peak {peak / 2**20:.1f} MiB, baseline {baseline / 2**20:.1f} MiB")
    assert peak <= BUDGET + baseline + SLACK, (
        f"{name}: peak {peak >> 20} MiB, baseline {baseline >> 20} MiB, "
        f"budget {BUDGET >> 20} MiB"
    )


# Maps and grids held whole, in one block, under a 64 MiB budget: a 2048^2 map and a
# 160^3 grid (32 and 31 MiB). The multi-level finish, the map handed to the caller and
# the file written from it must not add full-size copies of them outside the budget.
WHOLE_BUDGET = 64 << 20
WHOLE = [
    # FITS too: its data is written in strips from the map's own array (a whole
    # transposed copy, 32 MiB here, took it over the limit: 321 MiB against 313).
    ["project", "--resolution", "2048", "--levels", "1", "--out", "{T}/p.fits"],
    ["project", "--resolution", "2048", "--levels", "auto", "--out", "{T}/p.npy"],
    ["grid", "--resolution", "160", "--out", "{T}/g.zarr"],
]
WHOLE_IDS = ["project-2048-levels-1-fits", "project-2048-levels-auto", "grid-160-zarr"]
# Warm-up runs small enough to be quick and large enough that coarse levels are used
# (their kernels must be in numba's cache too).
WHOLE_WARM = {"project": "512", "grid": "160"}


@pytest.fixture(scope="module")
def compiled_whole(snapshot, tmp_path_factory):
    """The kernels of the whole-grid runs (single level and coarse levels) in the cache."""
    work = tmp_path_factory.mktemp("warm-whole")
    for name, *options in WHOLE:
        options = [o.format(T=work) for o in options]
        options[options.index("--resolution") + 1] = WHOLE_WARM[name]
        _warm(name, snapshot, *options, "--memory-limit", str(WHOLE_BUDGET))


@pytest.mark.slow
@pytest.mark.parametrize("command", WHOLE, ids=WHOLE_IDS)
def test_peak_memory_of_a_map_held_whole(snapshot, compiled_whole, baseline, tmp_path,
                                         command):
    name, *options = command
    options = [o.format(T=tmp_path) for o in options]
    peak = _peak(name, snapshot, *options, "--memory-limit", str(WHOLE_BUDGET))
    shown = " ".join(o for o in command if o != "--out" and not o.startswith("{T}"))
    print(f"{shown}: peak {peak / 2**20:.1f} MiB, "
          f"baseline {baseline / 2**20:.1f} MiB")
    assert peak <= WHOLE_BUDGET + baseline + SLACK, (
        f"{name}: peak {peak >> 20} MiB, baseline {baseline >> 20} MiB, "
        f"budget {WHOLE_BUDGET >> 20} MiB"
    )
