"""CPU time to compile every mapper and solver kernel once, in fresh processes, per checkout.

Run from the project root (``--baseline`` another checkout, e.g. a ``git worktree`` of
the code before a change)::

    python bench/compile_kernels.py --baseline /tmp/sphooc-before

Each case runs in a new Python process with ``PYTHONPATH`` at the checkout and
``NUMBA_CACHE_DIR`` set to a new empty directory (as a fresh clone or install), on a few
hundred particles, so that the process's CPU time is numba's compilation:

* ``mapper``: ``mapper.grid`` (3D) and ``mapper.project`` (native 2D), single-level
  SNSB, with every SPH kernel, and the NGP/CIC/TSC windows in 2D and 3D;
* ``multilevel``: the same at ``levels="auto"`` with the default kernel (coarse levels,
  the prolongation and the finish);
* ``solver``: ``smoothing_lengths``, ``sph_density``, symmetric ``neighbour_lists`` and
  one implicit conduction step (``conduct``) with the default kernel.

Prints the CPU time (user + system of the child) per case and checkout.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "mapper": """
import numpy as np
from sphooc import mapper
from sphooc.sph.kernels import KERNEL_NAMES
rng = np.random.default_rng(1)
pos = rng.random((500, 3)); h = 0.05 + 0.1 * rng.random(500); m = np.ones(500)
box = [(0, 1)] * 3
for kernel in KERNEL_NAMES:
    mapper.grid(pos, h, m, box=box, shape=16, kernel=kernel, levels=1)
    mapper.project(pos, h, m, box=box, shape=32, kernel=kernel, levels=1)
for method in ("ngp", "cic", "tsc"):
    mapper.grid(pos, h, m, box=box, shape=16, method=method)
    mapper.project(pos, h, m, box=box, shape=32, method=method)
""",
    "multilevel": """
import numpy as np
from sphooc import mapper
rng = np.random.default_rng(1)
pos = rng.random((500, 3)); h = 0.02 + 0.3 * rng.random(500); m = np.ones(500)
box = [(0, 1)] * 3
for periodic in (False, True):
    mapper.grid(pos, h, m, box=box, shape=32, periodic=periodic, tolerance=1e-2)
    mapper.project(pos, h, m, box=box, shape=128, periodic=periodic, tolerance=1e-2)
""",
    "solver": """
import numpy as np
from sphooc.solver import conduct, neighbour_lists, smoothing_lengths, sph_density
rng = np.random.default_rng(1)
n = 3000
pos = rng.random((n, 3)); m = np.full(n, 1.0 / n)
h, rho = smoothing_lengths(pos, m, 48, box_size=1.0)
sph_density(pos, m, h, box_size=1.0)
neighbour_lists(pos, h, box_size=1.0, mode="symmetric")
conduct(pos, m, rho, h, 1.0 + rng.random(n), 1e-3, 1.0, box_size=1.0)
""",
}


def _run(code: str, source: str) -> float:
    with tempfile.TemporaryDirectory() as cache:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        # cwd away from any checkout: "python -c" puts the working directory first on
        # sys.path, which would shadow PYTHONPATH's sphooc.
        subprocess.run([sys.executable, "-c", source], check=True, cwd=cache,
                       env={**os.environ, "PYTHONPATH": code, "NUMBA_CACHE_DIR": cache})
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    """Time every case in each checkout and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="the other checkout (e.g. the code before)")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    args = parser.parse_args()
    sides = {"this checkout": str(ROOT)}
    if args.baseline:
        sides = {"baseline": str(Path(args.baseline).resolve()), **sides}
    print(f"| case | {' | '.join(sides)} |")
    print(f"| --- |{' ---: |' * len(sides)}")
    for case in args.cases:
        times = [f"{_run(code, CASES[case]):.1f} CPU-s" for code in sides.values()]
        print(f"| {case} | {' | '.join(times)} |", flush=True)


if __name__ == "__main__":
    main()
