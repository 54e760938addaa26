"""Peak RSS of one ``sphooc`` command against ``sphooc info`` on the same snapshot.

Each run is a fresh process (``python -m sphooc ARGS``); its peak resident set comes
from ``RUSAGE_CHILDREN`` of a wrapper process, as in
``tests/analysis/test_reliability_budget.py``. The command runs ``--warm`` times first,
unmeasured, so that numba's cache holds its kernels (a first compilation takes LLVM's
memory, which is no part of the budget).

    python bench/command_peak.py grid S.hdf5 --resolution 256 --memory-limit 64MiB \\
        --out g.zarr
"""

from __future__ import annotations

import argparse
import subprocess
import sys

_WRAPPER = (
    "import resource, subprocess, sys; "
    "done = subprocess.run([sys.executable, '-m', 'sphooc', *sys.argv[1:]], "
    "capture_output=True, text=True); "
    "sys.exit(done.stderr) if done.returncode else None; "
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
)


def peak_mib(arguments: list[str]) -> float:
    """Peak RSS of one ``python -m sphooc`` run with ``arguments``, MiB."""
    done = subprocess.run([sys.executable, "-c", _WRAPPER, *arguments], capture_output=True,
                          text=True, check=False)
    if done.returncode:
        raise SystemExit(f"sphooc {' '.join(arguments)} failed: {done.stderr}")
    return int(done.stdout.split()[-1]) / 1024


def main() -> None:
    """Print the peak RSS of the command and of ``sphooc info`` on its snapshot."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--warm", type=int, default=1,
                        help="unmeasured runs first (numba's cache), default 1")
    parser.add_argument("command", help="sphooc sub-command, e.g. project or grid")
    parser.add_argument("snapshot", help="snapshot file")
    args, rest = parser.parse_known_args()
    arguments = [args.command, args.snapshot, *rest]
    for _ in range(args.warm):
        peak_mib(arguments)
    baseline = peak_mib(["info", args.snapshot])
    peak = peak_mib(arguments)
    print(f"sphooc {' '.join(arguments)}: peak {peak:.1f} MiB; "
          f"sphooc info: {baseline:.1f} MiB")


if __name__ == "__main__":
    main()
