"""Benchmark: the single-level SNSB kernels of two checkouts, alternated, in CPU time.

On a shared machine wall times swing by 2x between calls; the CPU time of one numba
thread does not, so kernel speed-ups are measured as that. Child processes of this
checkout and of ``--baseline`` alternate ``--rounds`` times on the same clumpy set
(``mapper._synthetic.clumpy_particles``); each reports its least CPU time per map
(``time.process_time``, after a JIT warm-up on a contiguous slice) and the map, and the
maps of the two are compared.

    python bench/mapper_kernel_ab.py --baseline /tmp/sphooc-before --rounds 3
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

UNIT = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
KERNELS = ("cubic_spline", "wendland_c2")


def _child(args: argparse.Namespace) -> None:
    import numba

    from sphooc import mapper
    from sphooc.mapper._synthetic import clumpy_particles

    numba.set_num_threads(1)
    pos, hsml, masses = clumpy_particles(args.n)
    call = mapper.project if args.dim == 2 else mapper.grid
    options = {"levels": 1} if "levels" in inspect.signature(call).parameters else {}
    result = {}
    for kernel in KERNELS:
        def run(p, h, m, res, kernel=kernel):
            return call(p, h, m, box=UNIT, shape=res, kernel=kernel, **options)

        run(pos[:2000].copy(), hsml[:2000].copy(), masses[:2000].copy(), 16)
        best = np.inf
        for _ in range(args.repeat):
            start = time.process_time()
            image = run(pos, hsml, masses, args.res)
            best = min(best, time.process_time() - start)
        np.save(f"{args.child}-{kernel}.npy", image)
        result[kernel] = best
    print(json.dumps(result))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", required=True, help="the other checkout")
    parser.add_argument("--n", type=int, default=10**6)
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    parser.add_argument("--res2d", type=int, default=512)
    parser.add_argument("--res3d", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--scratch", default=None)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--dim", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--res", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args)
        return
    here = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
    checkouts = {"before": os.path.abspath(args.baseline), "after": here}
    with tempfile.TemporaryDirectory(dir=args.scratch) as folder:
        for dim in args.dims:
            res = args.res2d if dim == 2 else args.res3d
            best = {(c, k): np.inf for c in checkouts for k in KERNELS}
            for _ in range(args.rounds):
                for name, path in checkouts.items():
                    prefix = os.path.join(folder, f"{name}-{dim}")
                    out = subprocess.run(
                        [sys.executable, os.path.abspath(__file__), "--baseline", path,
                         "--child", prefix, "--dim", str(dim), "--res", str(res),
                         "--n", str(args.n), "--repeat", str(args.repeat)],
                        env=dict(os.environ, PYTHONPATH=path), check=True,
                        capture_output=True, text=True,
                    ).stdout  # fmt: skip
                    for kernel, seconds in json.loads(out.strip().splitlines()[-1]).items():
                        best[name, kernel] = min(best[name, kernel], seconds)
            print(f"\n## {dim}D, {args.n} clumpy particles at {res}^{dim}, 1 thread, CPU "
                  f"seconds (least of {args.rounds} x {args.repeat}); load average "
                  f"{os.getloadavg()[0]:.1f}\n")
            print("| kernel | before | after | speed-up | max cell difference |")
            print("| --- | ---: | ---: | ---: | ---: |")
            for kernel in KERNELS:
                before = np.load(os.path.join(folder, f"before-{dim}-{kernel}.npy"))
                after = np.load(os.path.join(folder, f"after-{dim}-{kernel}.npy"))
                difference = np.abs(before - after).max() / np.abs(after).max()
                b, a = best["before", kernel], best["after", kernel]
                print(f"| {kernel} | {b:.3f} s | {a:.3f} s | {b / a:.2f}x | {difference:.1e} |",
                      flush=True)


if __name__ == "__main__":
    main()
