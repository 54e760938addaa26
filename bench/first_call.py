"""First-call time of ``sphooc project`` in a fresh process: cold against warm numba cache.

Run from the project root::

    python bench/first_call.py ../shared/data/gadget4_lcdm_gas/snapshot_004.hdf5

Runs ``python -m sphooc project SNAPSHOT --resolution 256 --out X.npy`` three times in
fresh processes with ``NUMBA_CACHE_DIR`` set to a new empty directory (so the first
run compiles every kernel and computes the projected-kernel table, and the next two
load them), and prints each run's wall time, CPU time (user + system of the child)
and whether it printed the "compiling" line. ``--code DIR`` runs another checkout.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    """Run the three processes and print their figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshot")
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--code", type=Path, default=ROOT)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(args.code)}
        for run in range(args.runs):
            out = Path(cache) / "map.npy"
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "sphooc", "project", args.snapshot,
                                   "--resolution", str(args.resolution), "--out", str(out)],
                                  capture_output=True, text=True, env=env, cwd=cache)
            wall = time.perf_counter() - start
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if done.returncode:
                raise SystemExit(done.stderr)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            print(json.dumps({"run": run, "cache": "cold" if run == 0 else "warm",
                              "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                              "compiling_line": "compiling" in done.stderr,
                              "load_average": os.getloadavg()[0]}), flush=True)


if __name__ == "__main__":
    main()
