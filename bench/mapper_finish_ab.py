"""A/B of the multi-level finish and the deposit scratch: two checkouts, bitwise, CPU time.

Times, in a child process per checkout and alternated ``--rounds`` times, the pieces
that the at-scale projection spends its fixed and per-chunk time on:

* ``smooth_axis`` (point samples <-> cell averages) on a 4096^2 map and a 256^3 grid,
  both signs of the coefficient (the negative one runs the sign limiter);
* ``prolong_2d`` / ``prolong_3d`` (coarse level carried down by a factor 2, periodic);
* with ``--snapshot``, a streamed ``mapper.project_chunks`` of its first ``--rows``
  particles at 4096^2 in 2^20-particle chunks under a 1 GiB manager, at
  ``tolerance=1e-2`` and ``levels=1`` (the deposits' scratch and the finish together).

Every output of the two checkouts must be equal to the bit (signs of zeros included);
the table gives the best CPU time (all threads) of each side and their ratio::

    git worktree add /tmp/sphooc-before 80c0695
    python bench/mapper_finish_ab.py --baseline /tmp/sphooc-before \\
        --snapshot snap3e8.hdf5 --rows 3000000
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _field(rng, shape):
    # Mostly positive, with zeros and a few small negatives (the limiter acts).
    values = abs(rng.normal(size=shape)) * (rng.random(shape) < 0.7)
    values[rng.random(shape) < 0.05] *= -0.1
    return values


def _cases(snapshot: str | None, rows: int):
    """``name -> run()`` returning the output array (imports the checkout's sphooc)."""
    import numpy as np

    from sphooc.mapper._prolong import child_weights, prolong_2d, prolong_3d, smooth_axis

    rng = np.random.default_rng(3)
    cases = {}
    for shape in [(4096, 4096, 1), (256, 256, 256)]:
        source = _field(rng, shape)
        for coef in (1.0 / 24.0, -1.0 / 24.0):
            def smooth(source=source, coef=coef):
                out = source
                for axis in range(3):
                    if source.shape[axis] > 1:
                        target = np.empty_like(out)
                        smooth_axis(out, target, axis, True, coef)
                        out = target
                return out
            cases[f"smooth_axis {shape} coef {coef:+.4f}"] = smooth
    weights = child_weights(2, 3)
    coarse2 = _field(rng, (2048, 2048, 1))
    coarse3 = _field(rng, (128, 128, 128))

    def prolong2():
        buf = np.zeros((4096, 4096, 1))
        prolong_2d(coarse2, 0, True, 2048, True, 2, 0, 0, 0, 2047, weights, buf, 0, 4096)
        return buf

    def prolong3():
        buf = np.zeros((256, 256, 256))
        prolong_3d(coarse3, 0, True, 128, True, 2, 0, 0, 0, 0, 127, weights, buf, 0, 256,
                   256)
        return buf
    cases["prolong_2d 2048^2 -> 4096^2"] = prolong2
    cases["prolong_3d 128^3 -> 256^3"] = prolong3
    if snapshot:
        import h5py

        from sphooc import mapper, ooc

        with h5py.File(snapshot, "r") as f:
            box = float(f["Header"].attrs["BoxSize"])
            pos = f["PartType0/Coordinates"][:rows]
            hsml = f["PartType0/SmoothingLength"][:rows]
        masses = np.ones(len(pos))
        manager = ooc.MemoryManager("1GiB")

        def chunks(step=1 << 20):
            for a in range(0, len(pos), step):
                yield pos[a:a + step], hsml[a:a + step], masses[a:a + step]
        for label, levels in (("tolerance 1e-2", {"levels": "auto", "tolerance": 1e-2}),
                              ("levels 1", {"levels": 1})):
            def stream(levels=levels):
                result = mapper.project_chunks(
                    chunks(), box=[[0.0, box]] * 3, shape=(4096, 4096), axis=2,
                    periodic=True, method="snsb", kernel="cubic_spline", manager=manager,
                    **levels)  # fmt: skip
                image = result.to_numpy()
                result.free()
                return image
            cases[f"project_chunks {len(pos)} particles 4096^2, {label}"] = stream
    return cases


def child(args: argparse.Namespace) -> None:
    """Run every case once to compile, then time it; save outputs, print timings."""
    import numpy as np

    cases = _cases(args.snapshot, args.rows)
    seconds, outputs = {}, {}
    for name, run in cases.items():
        outputs[name] = run()  # first call: compiled or loaded from the cache
        start = time.process_time()
        run()
        seconds[name] = time.process_time() - start
    np.savez(args.child, **{f"a{i}": outputs[name] for i, name in enumerate(cases)})
    print(json.dumps(seconds))


def main() -> None:
    """Alternate the two checkouts, compare their outputs and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="the other checkout (e.g. the code before)")
    parser.add_argument("--snapshot", help="Gadget-4 HDF5 file for the streamed projection")
    parser.add_argument("--rows", type=int, default=3_000_000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    import numpy as np

    sides = {"after": str(ROOT)}
    if args.baseline:
        sides = {"before": args.baseline, **sides}
    best: dict[str, dict[str, float]] = {side: {} for side in sides}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.rounds):
            for side, code in sides.items():
                out = os.path.join(folder, f"{side}.npz")
                command = [sys.executable, __file__, "--child", out, "--rows", str(args.rows)]
                if args.snapshot:
                    command += ["--snapshot", args.snapshot]
                done = subprocess.run(command, capture_output=True, text=True, check=True,
                                      env={**os.environ, "PYTHONPATH": code})
                for name, value in json.loads(done.stdout.strip().splitlines()[-1]).items():
                    best[side][name] = min(value, best[side].get(name, float("inf")))
        if "before" in sides:
            before = np.load(os.path.join(folder, "before.npz"))
            after = np.load(os.path.join(folder, "after.npz"))
            same = all(np.array_equal(before[k], after[k])
                       and np.array_equal(np.signbit(before[k]), np.signbit(after[k]))
                       for k in before.files)
            print(f"outputs equal to the bit: {same}")
    print(f"load average {os.getloadavg()[0]:.1f}\n")
    names = list(best["after"])
    if "before" in sides:
        print("| case | before CPU | after CPU | speed-up |\n| --- | ---: | ---: | ---: |")
        for name in names:
            a, b = best["before"][name], best["after"][name]
            print(f"| {name} | {a:.3f} s | {b:.3f} s | {a / b:.2f}x |")
    else:
        print("| case | CPU |\n| --- | ---: |")
        for name in names:
            print(f"| {name} | {best['after'][name]:.3f} s |")


if __name__ == "__main__":
    main()
