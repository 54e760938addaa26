"""End-to-end ``sphooc project`` of a big snapshot under a memory cgroup, with its baselines.

Run as root from the project root on a snapshot made by
``../shared/tools/make_big_snapshot.py`` (gas only, masses in the MassTable)::

    python bench/project_end_to_end.py /data/p3e7.hdf5 --resolution 2048 \\
        --budget 1GiB --cgroup 1536M

Each step runs in its own process, page cache dropped first (cold), in one run so that
the ratios compare like with like on a noisy machine:

* ``h5py``: ``read_direct`` of Coordinates and SmoothingLength in 4M-row blocks into
  reused buffers (the time to read what the map needs);
* ``in_memory``: the two fields read whole with h5py, the JIT warmed on a small slice,
  then ``mapper.project`` of the same particles with the same settings, timed alone
  (``--in-memory-rows N`` maps only the first N particles and scales the time by
  particles, for snapshots whose fields do not fit in memory); uncapped;
* ``project``: ``sphooc project SNAPSHOT --resolution R --memory-limit BUDGET --out
  X.npy`` inside ``../shared/tools/memcap CGROUP``, timed from the start of the process
  (imports, kernel loading and the figure-free output included);
* ``peer`` (``--peer``, when py-sphviewer2 is installed): the fastest peer, end to end
  in the same cgroup: the two fields read with h5py in ``--peer-rows`` blocks, each block
  rendered by ``sphviewer2.render`` (periodic, the whole box, its nested grids) and the
  maps summed (a projection is linear in the particles, so the sum is the map of all).
  Its map is compared with sphooc's: the L1 difference of the two maps, each divided by
  its own sum (the peer's kernel is not sphooc's, so this includes the kernel's
  difference), and each map's mass error.

Every child reports its wall time, its CPU time (all threads: on a shared machine the
figure least bent by other load), ``VmHWM``, ``RssAnon`` and the bytes it read from
the disk (``read_bytes`` of ``/proc/self/io``); memcap adds the cgroup's peak charge.
``--code DIR`` runs ``project`` from another checkout (the code before a change).
Extra CLI options go in ``--options '--levels 1'``. Figures go to
``bench/out/project_end_to_end_<name>.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _ooc_common import MEMCAP, OUT, drop_caches
from _ooc_common import proc_status as status

ROOT = Path(__file__).resolve().parent.parent


def _io_read_bytes() -> int:
    for line in Path("/proc/self/io").read_text().splitlines():
        if line.startswith("read_bytes:"):
            return int(line.split()[1])
    return -1


def _fields(path: str, rows: int | None) -> tuple:
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        gas = f["PartType0"]
        n = gas["Coordinates"].shape[0] if rows is None else min(rows, gas["Coordinates"].shape[0])
        pos = np.empty((n, 3), np.float32)
        hsml = np.empty(n, np.float32)
        gas["Coordinates"].read_direct(pos, np.s_[:n])
        gas["SmoothingLength"].read_direct(hsml, np.s_[:n])
        mass = float(f["Header"].attrs["MassTable"][0])
        box = float(f["Header"].attrs["BoxSize"])
        total = gas["Coordinates"].shape[0]
    return pos, hsml, mass, box, total


def child_h5py(args: argparse.Namespace) -> dict:
    """Read the two fields the map needs in 4M-row blocks; returns the figures."""
    import h5py
    import numpy as np

    start = time.perf_counter()
    nbytes = 0
    with h5py.File(args.snapshot, "r") as f:
        for name, tail in (("Coordinates", (3,)), ("SmoothingLength", ())):
            dataset = f["PartType0"][name]
            rows = 1 << 22
            buffer = np.empty((rows, *tail), np.float32)
            for a in range(0, dataset.shape[0], rows):
                view = buffer[: min(rows, dataset.shape[0] - a)]
                dataset.read_direct(view, np.s_[a:a + len(view)])
                nbytes += view.nbytes
    return {"seconds": time.perf_counter() - start, "bytes": nbytes}


def child_peer(args: argparse.Namespace) -> dict:
    """py-sphviewer2 over the snapshot in row blocks, maps summed; returns the figures."""
    import h5py
    import numba
    import numpy as np
    import sphviewer2

    start = time.perf_counter()
    level = int(np.rint(np.log2(args.resolution)))
    if 2**level != args.resolution:
        raise SystemExit(f"py-sphviewer2 needs a power of two pixels per side, not "
                         f"{args.resolution}")
    image = None
    read_seconds = 0.0
    with h5py.File(args.snapshot, "r") as f:
        gas = f["PartType0"]
        box = float(f["Header"].attrs["BoxSize"])
        mass = float(f["Header"].attrs["MassTable"][0])
        total = gas["Coordinates"].shape[0]
        rows = args.peer_rows
        pos = np.empty((rows, 3), np.float32)
        hsml = np.empty(rows, np.float32)
        masses = np.full(rows, mass)
        for a in range(0, total, rows):
            n = min(rows, total - a)
            t0 = time.perf_counter()
            gas["Coordinates"].read_direct(pos, np.s_[a:a + n], np.s_[:n])
            gas["SmoothingLength"].read_direct(hsml, np.s_[a:a + n], np.s_[:n])
            read_seconds += time.perf_counter() - t0
            part, _ = sphviewer2.render(
                pos[:n, 0], pos[:n, 1], pos[:n, 2], hsml[:n], masses[:n], Lbox=box,
                periodic=True, r_max=level, num_threads=numba.get_num_threads(),
            )  # fmt: skip
            image = part if image is None else image + part
    seconds = time.perf_counter() - start
    # Its images are [iy, ix], amount per unit area; sphooc's are [ix, iy].
    image = np.ascontiguousarray(np.asarray(image, dtype=np.float64).T)
    np.save(Path(args.out_dir) / "peer.npy", image)
    error = float(image.sum() * (box / args.resolution) ** 2 / (mass * total) - 1.0)
    return {"seconds": seconds, "read_seconds": read_seconds, "mass_error": error}


def compare_maps(out_dir: Path) -> dict:
    """L1 difference of sphooc's and the peer's maps, each divided by its own sum."""
    import numpy as np

    ours = np.load(out_dir / "map.npy", mmap_mode="r")
    peer = np.load(out_dir / "peer.npy", mmap_mode="r")
    ours_sum, peer_sum = float(ours.sum(dtype=np.float64)), float(peer.sum(dtype=np.float64))
    l1 = float(np.abs(ours / ours_sum - peer / peer_sum).sum())
    # The transposed orientation too, so that a flipped convention shows at once.
    l1_transposed = float(np.abs(ours / ours_sum - peer.T / peer_sum).sum())
    return {"peer_l1_of_normalised_maps": l1, "peer_l1_transposed": l1_transposed}


def child_in_memory(args: argparse.Namespace) -> dict:
    """The in-memory mapper on the same particles; returns the figures."""
    import numpy as np

    from sphooc import mapper

    t0 = time.perf_counter()
    pos, hsml, mass, box, total = _fields(args.snapshot, args.in_memory_rows)
    read_seconds = time.perf_counter() - t0
    masses = np.full(len(pos), mass)
    edges = [[0.0, box]] * 3
    options = {"box": edges, "shape": args.resolution, "axis": 2, "periodic": True,
               "method": "snsb", "kernel": "cubic_spline", **_levels(args.extra)}
    # Warm the JIT with the same dtypes on a contiguous slice (not timed).
    mapper.project(pos[:1000].copy(), hsml[:1000].copy(), masses[:1000].copy(), **options)
    t1, c1 = time.perf_counter(), time.process_time()
    image = mapper.project(pos, hsml, masses, **options)
    seconds = time.perf_counter() - t1
    cpu = time.process_time() - c1
    area = (box / args.resolution) ** 2
    error = float(image.sum() * area / masses.sum() - 1.0)
    return {"seconds": seconds, "read_seconds": read_seconds, "particles": len(pos),
            "scaled_seconds": seconds * total / len(pos), "cpu_seconds": cpu,
            "scaled_cpu_seconds": cpu * total / len(pos), "mass_error": error}


def _levels(extra: list[str]) -> dict:
    """``--levels``/``--tolerance`` of the extra CLI options, as mapper keywords."""
    out: dict = {}
    for flag, key, kind in (("--levels", "levels", str), ("--tolerance", "tolerance", float)):
        if flag in extra:
            value = extra[extra.index(flag) + 1]
            out[key] = int(value) if key == "levels" and value.isdigit() else kind(value)
    return out


def child_project(args: argparse.Namespace) -> dict:
    """``sphooc project`` in this process; returns the figures."""
    start = time.perf_counter()
    from sphooc.analysis.cli import main

    out = Path(args.out_dir) / "map.npy"
    code = main(["project", args.snapshot, "--resolution", str(args.resolution),
                 "--memory-limit", args.budget, "--out", str(out), *args.extra])
    seconds = time.perf_counter() - start
    if code:
        raise SystemExit(code)
    if not args.peer:
        out.unlink(missing_ok=True)  # kept only to compare with the peer's map
    return {"seconds": seconds}


def run_child(mode: str, args: argparse.Namespace, cap: str | None, code: Path) -> dict:
    """Run one step in a fresh process (in a memcap cgroup when ``cap``)."""
    command = [sys.executable, __file__, args.snapshot, "--child", mode,
               "--resolution", str(args.resolution), "--budget", args.budget,
               "--out-dir", str(args.out_dir)]
    if args.in_memory_rows is not None:
        command += ["--in-memory-rows", str(args.in_memory_rows)]
    command += ["--options", shlex.join(args.extra), "--peer-rows", str(args.peer_rows)]
    if args.peer:
        command.append("--peer")
    if cap is not None:
        command = [str(MEMCAP), cap, *command]
    env = {**os.environ, "PYTHONPATH": str(code), "SPHOOC_CODE_ROOT": str(code)}
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    lines = done.stdout.strip().splitlines()
    if done.returncode or not lines:
        raise SystemExit(f"{mode} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    result = json.loads(lines[-1])
    errors = done.stderr.strip().splitlines()
    result["stderr_tail"] = errors[-4:]
    result["stdout_tail"] = lines[-4:-1]
    if cap is not None:
        result["memcap"] = next((e for e in reversed(errors) if e.startswith("memcap:")), "")
    return result


def main() -> None:
    """Run the steps, print and save the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshot")
    parser.add_argument("--resolution", type=int, default=2048)
    parser.add_argument("--budget", default="1GiB")
    parser.add_argument("--cgroup", default="1536M")
    parser.add_argument("--in-memory-rows", type=int, default=None)
    parser.add_argument("--skip-in-memory", action="store_true")
    parser.add_argument("--code", type=Path, default=ROOT,
                        help="checkout whose sphooc runs the project step")
    parser.add_argument("--name", default=None, help="name of the output JSON")
    parser.add_argument("--peer", action="store_true",
                        help="also run py-sphviewer2 over the snapshot in the same cgroup")
    parser.add_argument("--peer-rows", type=int, default=1 << 22,
                        help="rows per py-sphviewer2 block (default 4M)")
    parser.add_argument("--child", choices=("h5py", "in_memory", "project", "peer"))
    parser.add_argument("--out-dir", type=Path, default=OUT / "project_end_to_end")
    parser.add_argument("--options", default="",
                        help="extra sphooc project options, quoted: --options '--levels 1'")
    args = parser.parse_args()
    args.extra = shlex.split(args.options)
    if args.child:
        cold = drop_caches()
        figures = {"h5py": child_h5py, "in_memory": child_in_memory,
                   "project": child_project, "peer": child_peer}[args.child](args)
        # CPU of the whole process (every thread), the figure least bent by other load.
        print(json.dumps({"mode": args.child, "cold": cold, "read_bytes": _io_read_bytes(),
                          "process_cpu_seconds": time.process_time(), **figures,
                          **status()}))
        return
    args.out_dir.mkdir(parents=True, exist_ok=True)
    results = {"h5py": run_child("h5py", args, None, ROOT)}
    print(json.dumps(results["h5py"]), flush=True)
    if not args.skip_in_memory:
        results["in_memory"] = run_child("in_memory", args, None, ROOT)
        print(json.dumps(results["in_memory"]), flush=True)
    results["project"] = run_child("project", args, args.cgroup, args.code)
    print(json.dumps(results["project"]), flush=True)
    if args.peer:
        results["peer"] = run_child("peer", args, args.cgroup, ROOT)
        print(json.dumps(results["peer"]), flush=True)
    summary = {
        "snapshot": args.snapshot, "resolution": args.resolution, "budget": args.budget,
        "cgroup": args.cgroup, "code": str(args.code), "extra": args.extra,
        "load_average": os.getloadavg(),
        "h5py_s": round(results["h5py"]["seconds"], 2),
        "project_s": round(results["project"]["seconds"], 2),
        "project_over_h5py": round(results["project"]["seconds"] / results["h5py"]["seconds"], 2),
        "project_read_GB": round(results["project"]["read_bytes"] / 1e9, 3),
        "fields_GB": round(results["h5py"]["bytes"] / 1e9, 3),
        "project_VmHWM_MiB": round(results["project"]["VmHWM"] / 2**20, 1),
        "project_memcap": results["project"]["memcap"],
        "results": results,
    }
    summary["project_cpu_s"] = round(results["project"]["process_cpu_seconds"], 2)
    if "in_memory" in results:
        mem = results["in_memory"]
        summary["in_memory_s"] = round(mem["scaled_seconds"], 2)
        summary["in_memory_cpu_s"] = round(mem["scaled_cpu_seconds"], 2)
        summary["project_over_in_memory"] = round(results["project"]["seconds"]
                                                  / mem["scaled_seconds"], 3)
        summary["project_over_in_memory_cpu"] = round(
            results["project"]["process_cpu_seconds"] / mem["scaled_cpu_seconds"], 3)
    if "peer" in results:
        summary["peer_s"] = round(results["peer"]["seconds"], 2)
        summary["peer_cpu_s"] = round(results["peer"]["process_cpu_seconds"], 2)
        summary["project_over_peer"] = round(results["project"]["seconds"]
                                             / results["peer"]["seconds"], 3)
        summary["peer_memcap"] = results["peer"]["memcap"]
        summary["peer_mass_error"] = results["peer"]["mass_error"]
        summary.update(compare_maps(args.out_dir))
        for name in ("map.npy", "peer.npy"):
            (args.out_dir / name).unlink(missing_ok=True)
    name = args.name or f"{Path(args.snapshot).stem}_{args.resolution}"
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"project_end_to_end_{name}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "results"}, indent=1))


if __name__ == "__main__":
    main()
