"""Benchmark: sphooc's native 2D SNSB projection against its peers, in one run.

Every tool projects the same particles along z onto the unit square; each is warmed up
(JIT) on a small contiguous slice with the same dtypes, then timed (best of
``--repeat``). For each map: wall time, relative L1 difference from sphooc's exact
single-level SNSB with the matching kernel (``sum |map - exact| / sum exact``), and mass
error (integral of the map over the particles' total mass, minus one; every particle's
support lies inside the map).

Sets: ``clumpy`` (``mapper._synthetic.clumpy_particles``, 10^6 particles at 512^2 by
default) and ``snapshot`` (the first ``--snapshot-n`` particles of a Gadget-4 HDF5 file
such as ``../shared/tools/make_big_snapshot.py`` writes, scaled to the unit box, those
whose supports lie inside it, at 4096^2). The peers are optional (the ``bench`` extra:
swiftsimio, py-sphviewer2); those not installed are left out. ``--baseline PATH`` times
another checkout's sphooc (e.g. the main branch before a change) on the same particles
in the same run, in a child process, and compares its maps with this one's.

    python bench/mapper_project.py --sets clumpy snapshot --snapshot /tmp/snap.hdf5 \\
        --baseline /tmp/sphooc-before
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

if "--child" not in sys.argv:  # the child imports the baseline's sphooc (PYTHONPATH)
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numba
import numpy as np

UNIT = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
KERNELS = ["cubic_spline", "wendland_c2"]
TOLERANCES = (1e-3, 1e-2, 3e-2)


def _project(pos, hsml, masses, res, kernel, **options):
    """A map by this process's sphooc: exact single-level SNSB unless ``options`` say."""
    from sphooc import mapper

    if _multilevel_supported():  # a checkout from before levels= was single-level only
        options = {"levels": 1, **options}
    return mapper.project(pos, hsml, masses, box=UNIT, shape=res, method="snsb",
                          kernel=kernel, **options)


def _timed(run, pos, hsml, masses, repeat: int) -> tuple[float, np.ndarray]:
    small = slice(0, min(2000, pos.shape[0]))
    run(pos[small].copy(), hsml[small].copy(), masses[small].copy())  # JIT warm-up
    best = np.inf
    image = None
    for _ in range(repeat):
        image = None
        start = time.perf_counter()
        image = run(pos, hsml, masses)
        best = min(best, time.perf_counter() - start)
    return best, image


def _multilevel_supported() -> bool:
    from sphooc import mapper

    parameters = inspect.signature(mapper.project).parameters
    return "levels" in parameters and "tolerance" in parameters


def _ours(pos, hsml, masses, res, repeat, maps_to=None) -> dict:
    """Times (and maps) of this checkout's sphooc: exact SNSB per kernel, multi-level."""
    results = {}
    for kernel in KERNELS:
        best, image = _timed(lambda p, h, m, k=kernel: _project(p, h, m, res, k),
                             pos, hsml, masses, repeat)
        results[f"sphooc snsb levels=1 {kernel}"] = best
        if maps_to is not None:
            np.save(f"{maps_to}-{kernel}.npy", image)
    return results


def _child(args: argparse.Namespace) -> None:
    data = np.load(args.child)
    timings = _ours(data["pos"], data["hsml"], data["masses"], int(data["res"]), args.repeat,
                    maps_to=args.child)
    print(json.dumps(timings))


def _clumpy(n: int):
    from sphooc.mapper._synthetic import clumpy_particles

    return clumpy_particles(n)


def _snapshot(path: str, n: int, h_scale: float):
    import h5py

    with h5py.File(path, "r") as f:
        box = float(f["Header"].attrs["BoxSize"])
        pos = f["PartType0/Coordinates"][:n].astype(np.float64) / box
        hsml = f["PartType0/SmoothingLength"][:n].astype(np.float64) / box * h_scale
        mass = float(f["Header"].attrs["MassTable"][0])
    inside = np.all((pos[:, :2] - hsml[:, None] > 0.0) & (pos[:, :2] + hsml[:, None] < 1.0),
                    axis=1)
    return (np.ascontiguousarray(pos[inside]), np.ascontiguousarray(hsml[inside]),
            np.full(int(inside.sum()), mass))


def _row(name: str, seconds: float, l1: float | None, mass_error: float) -> str:
    l1_text = "-" if l1 is None else f"{l1:.2e}"
    return f"| {name} | {seconds:.3f} s | {l1_text} | {mass_error:+.1e} |"


def _table(label, pos, hsml, masses, res, args) -> None:
    from sphooc.mapper._peers import PEER_KERNELS, available_peers, peer_projection

    total = masses.sum()
    hp = hsml * res
    print(f"\n## {label}: {pos.shape[0]} particles at {res}^2, H {hp.min():.2f} .. "
          f"{hp.max():.1f} px (median {np.median(hp):.2f}); {numba.get_num_threads()} "
          f"threads; load average {os.getloadavg()[0]:.1f}", flush=True)
    print("\n| tool | time | L1 from exact SNSB | mass error |\n| --- | ---: | ---: | ---: |")
    exact = {}
    for kernel in KERNELS:
        best, image = _timed(lambda p, h, m, k=kernel: _project(p, h, m, res, k),
                             pos, hsml, masses, args.repeat)
        exact[kernel] = image
        print(_row(f"sphooc snsb levels=1, {kernel}", best, 0.0,
                   image.sum() / res**2 / total - 1.0), flush=True)
    if args.baseline:
        with tempfile.TemporaryDirectory(dir=args.scratch) as folder:
            data = os.path.join(folder, "particles.npz")
            np.savez(data, pos=pos, hsml=hsml, masses=masses, res=res)
            env = dict(os.environ, PYTHONPATH=args.baseline)
            out = subprocess.run(
                [sys.executable, os.path.abspath(__file__), "--child", data,
                 "--repeat", str(args.repeat), "--kernels", *KERNELS],
                env=env, check=True, capture_output=True, text=True,
            ).stdout  # fmt: skip
            timings = json.loads(out.strip().splitlines()[-1])
            for kernel in KERNELS:
                before = np.load(f"{data}-{kernel}.npy")
                difference = np.abs(before - exact[kernel]).max() / np.abs(exact[kernel]).max()
                seconds = timings[f"sphooc snsb levels=1 {kernel}"]
                print(_row(f"sphooc snsb levels=1, {kernel}, baseline {args.baseline_label}"
                           f" (max cell difference {difference:.1e})", seconds,
                           np.abs(before - exact[kernel]).sum() / exact[kernel].sum(),
                           before.sum() / res**2 / total - 1.0), flush=True)
    if _multilevel_supported():
        kernel = "cubic_spline"
        for tolerance in TOLERANCES:
            best, image = _timed(
                lambda p, h, m, t=tolerance: _project(p, h, m, res, "cubic_spline",
                                                      levels="auto", tolerance=t),
                pos, hsml, masses, args.repeat)  # fmt: skip
            l1 = np.abs(image - exact[kernel]).sum() / exact[kernel].sum()
            print(_row(f"sphooc snsb levels=auto tolerance={tolerance:g}, {kernel}", best, l1,
                       image.sum() / res**2 / total - 1.0), flush=True)
    peers = available_peers() if args.peers is None else args.peers
    for name in peers:
        if name.startswith("sarracen") or PEER_KERNELS[name] not in exact:
            continue  # minutes per map at these sizes, or no exact map to compare with
        best, image = _timed(lambda p, h, m, name=name: peer_projection(name, p, h, m, res),
                             pos, hsml, masses, args.repeat)
        reference = exact[PEER_KERNELS[name]]
        l1 = np.abs(image - reference).sum() / reference.sum()
        print(_row(f"{name} (against {PEER_KERNELS[name]})", best, l1,
                   image.sum() / res**2 / total - 1.0), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", default=["clumpy"], choices=["clumpy", "snapshot"])
    parser.add_argument("--n", type=int, default=10**6, help="particles of the clumpy set")
    parser.add_argument("--res", type=int, default=512, help="pixels per side, clumpy set")
    parser.add_argument("--snapshot", help="Gadget-4 HDF5 file of the snapshot set")
    parser.add_argument("--snapshot-n", type=int, default=10**7)
    parser.add_argument("--snapshot-res", type=int, default=4096)
    parser.add_argument("--snapshot-h-scale", type=float, default=1.0,
                        help="factor on the smoothing lengths: 30**(-1/3) makes a file "
                        "written with --particles 1e7 the first 10^7 rows of one written "
                        "with --particles 3e8 --replicate 30 (same positions)")
    parser.add_argument("--peers", nargs="*", default=None,
                        help="peer names (default: all installed)")
    parser.add_argument("--baseline", help="another checkout to time in the same run")
    parser.add_argument("--baseline-label", default="before")
    parser.add_argument("--scratch", default=None, help="folder for the baseline's data")
    parser.add_argument("--repeat", type=int, default=2, help="best of this many")
    parser.add_argument("--snapshot-repeat", type=int, default=1,
                        help="best of this many, snapshot set")
    parser.add_argument("--kernels", nargs="+", default=KERNELS,
                        help="kernels of the exact maps (the peers need theirs)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    KERNELS[:] = args.kernels
    if args.child:
        _child(args)
        return
    for name in args.sets:
        if name == "clumpy":
            pos, hsml, masses = _clumpy(args.n)
            _table(f"clumpy set (clumpy_particles({args.n}))", pos, hsml, masses, args.res,
                   args)
        else:
            if not args.snapshot:
                parser.error("--sets snapshot needs --snapshot FILE")
            pos, hsml, masses = _snapshot(args.snapshot, args.snapshot_n,
                                          args.snapshot_h_scale)
            args.repeat = args.snapshot_repeat
            _table(f"snapshot set (first {args.snapshot_n} of {args.snapshot}, supports "
                   "inside the map)", pos, hsml, masses, args.snapshot_res, args)


if __name__ == "__main__":
    main()
