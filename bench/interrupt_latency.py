"""Time from Ctrl-C (SIGINT) to the CLI's one-line message and to the end of the process.

Usage::

    python bench/interrupt_latency.py SNAPSHOT [--after 4] [--repeat 3] [--only NAME]
    python bench/interrupt_latency.py --make-fof-snapshot FILE N

For ``halos`` on a snapshot large enough that its linking takes many seconds, make one
with ``--make-fof-snapshot FILE N`` (N dark-matter particles in NFW clumps,
:func:`sphooc.analysis.synthetic.clumpy_snapshot`) and pass it as ``SNAPSHOT``.

Each long command runs on a copy of ``SNAPSHOT`` in a temporary directory; SIGINT is sent
to its process group (as a terminal's Ctrl-C) once the process has used ``--after``
seconds of CPU time (so it is inside its compiled kernels, past start-up; for
``--workers``, whose workers compute, ``--after`` seconds of wall time), and two delays
are measured: until the "stopped by Ctrl-C" line appears on stderr (the signal acted:
the kernel piece returned and the stack unwound) and until the process has exited
(clean-up and interpreter exit included). Prints a Markdown table with the median and
worst of ``--repeat`` runs, and the load average.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PYTHON = [sys.executable, "-m", "sphooc"]

COMMANDS = {
    "project 2048^2 (snsb)": ["project", "{S}", "--resolution", "2048", "--memory-limit",
                              "64MiB", "--out", "p.npy"],
    "grid 256^3 (snsb)": ["grid", "{S}", "--resolution", "256", "--memory-limit", "32MiB",
                          "--out", "g.zarr"],
    "halos (FoF)": ["halos", "{S}", "--memory-limit", "1MiB", "--out", "c.hdf5"],
    "halos (FoF) in memory": ["halos", "{S}", "--out", "c.hdf5"],
    "halos (FoF) by slabs, 64 MiB": ["halos", "{S}", "--memory-limit", "64MiB", "--out",
                                     "c.hdf5"],
    "power 256^3, 16 MiB": ["power", "{S}", "--resolution", "256", "--memory-limit", "16MiB",
                            "--out", "pw.csv"],
    # Worker processes do the work, so the signal goes after --after seconds of wall time.
    "project 2048^2 (snsb), --workers 2": ["project", "{S}", "--resolution", "2048",
                                           "--levels", "1", "--workers", "2", "--out",
                                           "d.npy"],
}


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(argv: list[str], cwd: Path, after: float) -> tuple[float, float, str, int]:
    """Run, interrupt after ``after`` CPU seconds; return (to message, to exit, line, rc).

    The signal goes to the command's process group, as a terminal's Ctrl-C does (worker
    processes of ``--workers`` included). With ``--workers`` the command itself idles
    while its workers compute: ``after`` is then seconds of wall time.
    """
    process = subprocess.Popen([*PYTHON, *argv], cwd=cwd, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    started = time.perf_counter()
    on_workers = "--workers" in argv
    lines: list[tuple[float, str]] = []

    def read() -> None:
        for line in process.stderr:  # type: ignore[union-attr]
            lines.append((time.perf_counter(), line.rstrip("\n")))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    while process.poll() is None and (time.perf_counter() - started if on_workers
                                      else _cpu_seconds(process.pid)) < after:
        time.sleep(0.005)
    sent = time.perf_counter()
    with contextlib.suppress(ProcessLookupError):  # it may have ended on its own
        os.killpg(process.pid, signal.SIGINT)
    process.wait(timeout=600)
    ended = time.perf_counter()
    reader.join(timeout=10)
    stopped = [(t, line) for t, line in lines if "stopped by" in line]
    to_message = stopped[0][0] - sent if stopped else float("nan")
    last = lines[-1][1] if lines else ""
    return to_message, ended - sent, last, process.returncode


def make_fof_snapshot(path: Path, n_dm: int) -> None:
    """Write a Gadget-4 snapshot of ``n_dm`` clustered dark-matter particles (and 20000 gas)."""
    from sphooc.analysis.synthetic import clumpy_snapshot, write_with_sph_estimates

    write_with_sph_estimates(path, clumpy_snapshot(n_gas=20_000, n_dm=n_dm, seed=7))


def main() -> None:
    """Run every command ``--repeat`` times and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshot", type=Path, nargs="?")
    parser.add_argument("--after", type=float, default=4.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", default=None, help="run the commands whose name has this")
    parser.add_argument("--make-fof-snapshot", nargs=2, metavar=("FILE", "N"), default=None,
                        help="write a snapshot of N clustered dark-matter particles and stop")
    options = parser.parse_args()
    if options.make_fof_snapshot:
        make_fof_snapshot(Path(options.make_fof_snapshot[0]),
                          int(float(options.make_fof_snapshot[1])))
        return
    if options.snapshot is None:
        parser.error("SNAPSHOT is required")
    work = Path(tempfile.mkdtemp(prefix="sphooc-interrupt-"))
    try:
        snapshot = work / "S.hdf5"
        shutil.copyfile(options.snapshot, snapshot)
        print(f"load average before: {os.getloadavg()}")
        print("| command | to the message, median (worst) | to exit, median (worst) | "
              "last line |")
        print("| --- | ---: | ---: | --- |")
        for name, template in COMMANDS.items():
            if options.only and options.only not in name:
                continue
            argv = [a.replace("{S}", str(snapshot)) for a in template]
            runs = [measure(argv, work, options.after) for _ in range(options.repeat)]
            message = [r[0] for r in runs]
            exits = [r[1] for r in runs]
            print(f"| {name} | {statistics.median(message):.2f} s ({max(message):.2f} s) | "
                  f"{statistics.median(exits):.2f} s ({max(exits):.2f} s) | "
                  f"exit {runs[-1][3]}: {runs[-1][2]} |", flush=True)
        print(f"load average after: {os.getloadavg()}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
