"""Benchmark: 3D SNSB of a clumpy set onto a cubic grid, against classical SPH and the
swiftsimio voxel scatter (when installed), same data, after JIT warm-up.

The sphooc kernel methods run on one level (``levels=1``: the exact deposit).
``--baseline PATH`` times another checkout's sphooc SNSB (e.g. the code before a change)
on the same particles in the same run, in a child process, and compares its grids with
this one's.

    python3 bench/mapper_grid3d.py --n 1000000 --res 256 --baseline /tmp/sphooc-before
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time

if "--child" not in sys.argv:  # the child imports the baseline's sphooc (PYTHONPATH)
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numba
import numpy as np

from sphooc import mapper
from sphooc.mapper._peers import swiftsimio_voxels
from sphooc.mapper._synthetic import clumpy_particles

UNIT = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
KERNELS = ("cubic_spline", "wendland_c2")


def _grid(p, h, m, res, method, kernel):
    options = {}
    if "levels" in inspect.signature(mapper.grid).parameters and method != "cic":
        options["levels"] = 1  # a checkout from before levels= was single-level only
    return mapper.grid(p, h, m, box=UNIT, shape=res, method=method, kernel=kernel, **options)


def _time(run, pos, hsml, masses, res, repeat):
    best = np.inf
    cube = None
    for _ in range(repeat):
        cube = None
        start = time.perf_counter()
        cube = run(pos, hsml, masses, res)
        best = min(best, time.perf_counter() - start)
    return best, cube


def _child(path: str, repeat: int) -> None:
    data = np.load(path)
    pos, hsml, masses, res = data["pos"], data["hsml"], data["masses"], int(data["res"])
    timings = {}
    for kernel in KERNELS:
        def run(p, h, m, r, kernel=kernel):
            return _grid(p, h, m, r, "snsb", kernel)

        run(pos[:2000].copy(), hsml[:2000].copy(), masses[:2000].copy(), 16)
        timings[kernel], cube = _time(run, pos, hsml, masses, res, repeat)
        np.save(f"{path}-{kernel}.npy", cube)
        del cube
    print(json.dumps(timings))


def _baseline(args, pos, hsml, masses) -> None:
    with tempfile.TemporaryDirectory(dir=args.scratch) as folder:
        data = os.path.join(folder, "particles.npz")
        np.savez(data, pos=pos, hsml=hsml, masses=masses, res=args.res)
        env = dict(os.environ, PYTHONPATH=args.baseline)
        out = subprocess.run(
            [sys.executable, os.path.abspath(__file__), "--child", data,
             "--repeat", str(args.repeat)],
            env=env, check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        timings = json.loads(out.strip().splitlines()[-1])
        for kernel in KERNELS:
            before = np.load(f"{data}-{kernel}.npy")
            now = _grid(pos, hsml, masses, args.res, "snsb", kernel)
            difference = np.abs(before - now).max() / np.abs(now).max()
            error = before.sum() / args.res**3 / masses.sum() - 1.0
            name = f"baseline snsb-{kernel}"
            print(f"{name:32s} {timings[kernel]:9.3f} {args.n / timings[kernel] / 1e6:8.2f} "
                  f"{error:+11.2e}  (max cell difference from this checkout {difference:.1e})",
                  flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=10**6)
    parser.add_argument("--res", type=int, default=256)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--methods", nargs="+", default=["snsb", "sph", "broadened", "cic"])
    parser.add_argument("--baseline", help="another checkout to time in the same run")
    parser.add_argument("--scratch", default=None, help="folder for the baseline's data")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.child, args.repeat)
        return
    pos, hsml, masses = clumpy_particles(args.n)
    total = masses.sum()
    methods = {}
    for method in args.methods:
        for kernel in KERNELS:
            if method == "cic" and kernel != "cubic_spline":
                continue
            label = method if method == "cic" else f"{method}-{kernel}"

            def run(p, h, m, res, method=method, kernel=kernel):
                return _grid(p, h, m, res, method, kernel)

            methods[f"sphooc-{label}"] = run
    if importlib.util.find_spec("swiftsimio") is not None:
        methods["swiftsimio-voxels"] = swiftsimio_voxels
    print(f"# {args.n} clumpy particles onto {args.res}^3, H in cells "
          f"{hsml.min() * args.res:.2f} .. {hsml.max() * args.res:.1f}; "
          f"{numba.get_num_threads()} threads; load average {os.getloadavg()[0]:.1f}")
    small = slice(0, 2000)
    for run in methods.values():
        run(pos[small].copy(), hsml[small].copy(), masses[small].copy(), 16)
    print(f"{'method':32s} {'time [s]':>9s} {'Mpart/s':>8s} {'mass error':>11s}")
    for name, run in methods.items():
        best, cube = _time(run, pos, hsml, masses, args.res, args.repeat)
        error = cube.sum() / args.res**3 / total - 1.0
        print(f"{name:32s} {best:9.3f} {args.n / best / 1e6:8.2f} {error:+11.2e}", flush=True)
        del cube
    if args.baseline:
        _baseline(args, pos, hsml, masses)
    fractions = mapper.mass_fractions_by_s(pos, hsml, masses, box=UNIT, shape=args.res)
    edges = fractions.edges
    print("\nmass fractions by S (figure VI.5):")
    for lo, hi, f in zip(edges[:-1], edges[1:], fractions.fractions, strict=True):
        print(f"  {lo:8.4g} <= S < {hi:<8.4g} {f:8.2%}")
    print(f"  cut by the grid faces     {fractions.cut_fraction:8.2%}")


if __name__ == "__main__":
    main()
