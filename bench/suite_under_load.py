"""Run the whole test suite several times while CPU-bound processes compete for the cores.

The suite must pass on a busy machine (a shared CI runner, a laptop compiling something
else): no test may depend on how fast the machine is. This script starts ``--busy``
busy-loop processes, runs ``python -m pytest -q`` (plus any arguments after ``--``)
``--runs`` times in the repository root, and prints each run's duration and pytest's
summary line. The busy loops are stopped when the script ends, also on Ctrl-C, SIGTERM
or a failure; they also stop by themselves if this script dies (they watch their
parent). Each run's full output is kept in ``bench/out/suite_under_load/run-N.txt``.

Usage::

    python bench/suite_under_load.py                 # 3 runs beside 2 busy loops
    python bench/suite_under_load.py --runs 1 -- -m "not slow" tests/ooc
    python bench/suite_under_load.py --runs 1 --ci    # bash .ci/run (install, ruff, tests)

Exit status 0 when every run passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import FrameType

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "bench" / "out" / "suite_under_load"

# A CPU-bound loop that ends when its parent (this script) is gone.
_BUSY_LOOP = """
import os, signal, sys
signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C ends it quietly
parent = int(sys.argv[1])
while os.getppid() == parent:
    for _ in range(2_000_000):
        pass
"""

# pytest's last line: "== 530 passed, 25 skipped, 2 deselected in 301.52s (0:05:01) ==".
_SUMMARY = re.compile(r"^=*\s*(\d+ \w+.* in [0-9.]+s.*?)\s*=*$")


def start_busy_loops(count: int) -> list[subprocess.Popen[bytes]]:
    """Start ``count`` CPU-bound processes.

    Parameters
    ----------
    count : int
        Number of busy-loop processes.

    Returns
    -------
    list of subprocess.Popen
        The processes; stop them with :func:`stop_busy_loops`.
    """
    return [
        subprocess.Popen([sys.executable, "-c", _BUSY_LOOP, str(os.getpid())],
                         stdin=subprocess.DEVNULL)
        for _ in range(count)
    ]


def _cpu_seconds(pid: int) -> float:
    # utime + stime of a live process (Linux); 0 where /proc is not available.
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stop_busy_loops(loops: list[subprocess.Popen[bytes]]) -> float:
    """Stop the busy loops and reap them.

    Parameters
    ----------
    loops : list of subprocess.Popen
        As returned by :func:`start_busy_loops`.

    Returns
    -------
    float
        CPU seconds the busy loops still running used together (user + system).
    """
    cpu = sum(_cpu_seconds(loop.pid) for loop in loops if loop.poll() is None)
    for loop in loops:
        if loop.poll() is None:
            loop.terminate()
    for loop in loops:
        try:
            loop.wait(timeout=30)
        except subprocess.TimeoutExpired:
            loop.kill()
            loop.wait()
    return cpu


def summary_line(output: str) -> str:
    """pytest's closing summary (``"530 passed, 25 skipped in 301.52s"``), or a note."""
    for line in reversed(output.splitlines()):
        match = _SUMMARY.match(line.strip())
        if match:
            return match.group(1)
    return "no pytest summary (see the log)"


def run_suite(index: int, pytest_args: list[str], ci: bool = False) -> tuple[float, int, str]:
    """Run the suite once in the repository root.

    Parameters
    ----------
    index : int
        Number of the run (names its log file).
    pytest_args : list of str
        Extra arguments of ``python -m pytest -q``.
    ci : bool
        Run ``bash .ci/run`` (CI's whole job) instead of pytest.

    Returns
    -------
    tuple of (float, int, str)
        Wall seconds, pytest's exit status and its summary line.
    """
    LOGS.mkdir(parents=True, exist_ok=True)
    log = LOGS / f"run-{index}.txt"
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *pytest_args]
    if ci:
        command = ["bash", str(ROOT / ".ci" / "run")]
    started = time.perf_counter()
    with open(log, "w") as out:
        done = subprocess.run(command, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
                              check=False)
    seconds = time.perf_counter() - started
    return seconds, done.returncode, summary_line(log.read_text())


def _raise_exit(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="suite runs (default 3)")
    parser.add_argument("--busy", type=int, default=2,
                        help="CPU-bound processes beside the suite (default 2)")
    parser.add_argument("--ci", action="store_true",
                        help="run bash .ci/run instead of pytest (on a clean clone: cold cache)")
    parser.add_argument("pytest_args", nargs="*",
                        help="after --: extra arguments of python -m pytest -q")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.busy < 0:
        parser.error("--runs must be >= 1 and --busy >= 0")
    if args.ci and args.pytest_args:
        parser.error("--ci runs .ci/run as it is: no pytest arguments")
    # SIGTERM (a CI job cancelled) unwinds like Ctrl-C, through the finally below.
    signal.signal(signal.SIGTERM, _raise_exit)
    what = "bash .ci/run" if args.ci else f"python -m pytest -q {' '.join(args.pytest_args)}"
    print(f"{os.cpu_count()} CPUs, {args.busy} busy loops, {args.runs} runs of "
          f"{what}".rstrip(), flush=True)
    results = []
    loops = start_busy_loops(args.busy)
    started = time.perf_counter()
    try:
        for index in range(1, args.runs + 1):
            seconds, status, summary = run_suite(index, args.pytest_args, args.ci)
            results.append(status)
            verdict = "passed" if status == 0 else f"FAILED (exit {status})"
            print(f"run {index}: {seconds:7.1f} s  {verdict}  {summary}", flush=True)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        return 130
    finally:
        elapsed = time.perf_counter() - started
        cpu = stop_busy_loops(loops)
        print(f"busy loops: {cpu:.0f} CPU-s in {elapsed:.0f} s "
              f"({cpu / max(elapsed, 1e-9):.2f} cores on average); logs in "
              f"{LOGS.relative_to(ROOT)}", flush=True)
    return 0 if results and all(status == 0 for status in results) else 1


if __name__ == "__main__":
    sys.exit(main())
