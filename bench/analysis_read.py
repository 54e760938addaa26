"""Reading one field of a >= 8 GB snapshot under a 1 GiB budget: sphooc against h5py.

Run as root (the page cache is dropped before every pass) from the project root::

    python bench/analysis_read.py --size 8GiB --budget 1GiB

It writes a Gadget-4 style HDF5 snapshot whose ``PartType1/Coordinates`` alone (float32,
contiguous) holds ``--size`` bytes into ``--data``, then runs each reader in a
child process inside a memory cgroup of budget + 128 MiB
(``../shared/tools/memcap``; ``--headroom`` sets the margin), cold cache:

* ``h5py``: ``Dataset.read_direct`` of 4 MiB row blocks into one reused buffer, summed;
* ``sphooc``: ``analysis.load(path, manager=MemoryManager(budget))`` and
  ``snap.dm["Coordinates"].iter_blocks()``, summed.

Both sums must agree (to 1e-12: the readers add blocks of different sizes). It prints
throughput (field bytes / wall time), the ratio
sphooc / h5py, each child's ``RssAnon`` and ``VmHWM`` and memcap's peak charged memory,
and deletes the file at the end unless ``--keep``. Figures go to
``bench/out/analysis_read_<size>_cap<limit>.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _ooc_common import MEMCAP, OUT, MiB, drop_caches, size_arg
from _ooc_common import proc_status as status


def prepare(path: Path, size: int) -> int:
    """Write the snapshot; returns the particle count."""
    import h5py
    import numpy as np

    n = size // 12 + 1  # the one (n, 3) float32 field is the whole --size
    step = 1 << 22
    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs["NumPart_ThisFile"] = np.array([0, n, 0, 0, 0, 0], dtype=np.uint64)
        header.attrs["NumPart_Total"] = np.array([0, n, 0, 0, 0, 0], dtype=np.uint64)
        header.attrs["MassTable"] = np.array([0, 1.0, 0, 0, 0, 0])
        header.attrs["BoxSize"] = 1000.0
        header.attrs["Time"] = 1.0
        header.attrs["Redshift"] = 0.0
        header.attrs["NumFilesPerSnapshot"] = np.int32(1)
        group = f.create_group("PartType1")
        coordinates = group.create_dataset("Coordinates", (n, 3), dtype="f4")
        rng = np.random.default_rng(0)
        for start in range(0, n, step):
            stop = min(n, start + step)
            block = rng.uniform(0, 1000, (stop - start, 3)).astype(np.float32)
            coordinates[start:stop] = block
    return n


def read_h5py(path: Path, block_bytes: int) -> tuple[float, int]:
    """Sum Coordinates with h5py read_direct; returns (sum, bytes)."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        dataset = f["PartType1/Coordinates"]
        n = dataset.shape[0]
        rows = block_bytes // 12
        buffer = np.empty((rows, 3), dtype=np.float32)
        total = 0.0
        for start in range(0, n, rows):
            stop = min(n, start + rows)
            view = buffer[: stop - start]
            dataset.read_direct(view, np.s_[start:stop])
            total += float(view.sum(dtype=np.float64))
        return total, n * 12


def read_sphooc(path: Path, budget: int) -> tuple[float, int, dict]:
    """Sum Coordinates through analysis.load under a MemoryManager of ``budget``."""
    import numpy as np

    from sphooc import analysis, ooc

    with ooc.MemoryManager(budget) as manager:
        snap = analysis.load(path, manager=manager)
        field = snap.dm["Coordinates"]
        total = 0.0
        for _, _, block in field.iter_blocks():
            total += float(block.sum(dtype=np.float64))
        stats = manager.stats()
    keep = ("source_bytes_read", "bytes_written", "swap_outs", "peak_resident_bytes")
    return total, field.shape[0] * 12, {k: stats[k] for k in keep}


def child(args: argparse.Namespace) -> None:
    """One cold pass in this process; prints a JSON line."""
    # Imports (astropy, numba caches, ...) are not part of the read: do them first.
    import h5py  # noqa: F401
    import numpy  # noqa: F401

    if args.mode == "sphooc":
        from sphooc import (
            analysis,  # noqa: F401
            ooc,  # noqa: F401
        )
    cold = drop_caches()
    start = time.perf_counter()
    extra: dict = {}
    if args.mode == "h5py":
        total, nbytes = read_h5py(args.path, 4 * MiB)
    else:
        total, nbytes, extra = read_sphooc(args.path, args.budget)
    seconds = time.perf_counter() - start
    print(json.dumps({"mode": args.mode, "sum": total, "bytes": nbytes, "seconds": seconds,
                      "GBps": nbytes / seconds / 1e9, "cold": cold, **status(), **extra}))


def main() -> None:
    """Prepare the file, run both readers in memory-capped children, report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=size_arg, default=size_arg("8GiB"))
    parser.add_argument("--budget", type=size_arg, default=size_arg("1GiB"))
    parser.add_argument("--data", type=Path, default=OUT / "analysis_data")
    parser.add_argument("--keep", action="store_true", help="keep the snapshot file")
    parser.add_argument("--headroom", type=size_arg, default=size_arg("128MiB"),
                        help="memory cgroup limit above the budget (interpreter, page cache)")
    parser.add_argument("--repeat", type=int, default=1, help="passes per reader")
    parser.add_argument("--child", choices=("h5py", "sphooc"), dest="mode")
    parser.add_argument("--path", type=Path)
    args = parser.parse_args()
    if args.mode:
        child(args)
        return
    args.data.mkdir(parents=True, exist_ok=True)
    path = args.data / "snap_big.hdf5"
    if not path.exists() or path.stat().st_size < args.size:
        start = time.perf_counter()
        n = prepare(path, args.size)
        print(f"wrote {path} ({path.stat().st_size / 1e9:.2f} GB, {n} particles) "
              f"in {time.perf_counter() - start:.0f} s", flush=True)
    cap = f"{(args.budget + args.headroom) // MiB}M"
    results = []
    try:
        for _ in range(args.repeat):
            for mode in ("h5py", "sphooc"):
                command = [str(MEMCAP), cap, sys.executable, __file__, "--child", mode,
                           "--path", str(path), "--budget", str(args.budget)]
                done = subprocess.run(command, capture_output=True, text=True, check=True)
                line = json.loads(done.stdout.strip().splitlines()[-1])
                line["memcap"] = done.stderr.strip().splitlines()[-1]
                results.append(line)
                print(json.dumps(line), flush=True)
    finally:
        if not args.keep:
            path.unlink(missing_ok=True)
    by_mode: dict[str, list[dict]] = {}
    for line in results:
        by_mode.setdefault(line["mode"], []).append(line)
    sums = {line["sum"] for line in results}
    # The readers add up blocks of different sizes: equal to rounding, not bit for bit.
    if max(sums) - min(sums) > 1e-12 * max(abs(s) for s in sums):
        raise SystemExit(f"readers disagree: sums {sums}")
    best = {mode: max(lines, key=lambda x: x["GBps"]) for mode, lines in by_mode.items()}
    ratio = best["sphooc"]["GBps"] / best["h5py"]["GBps"]
    summary = {
        "file_GB": round(args.size / 1e9, 2),
        "field_GB": round(results[0]["bytes"] / 1e9, 2),
        "budget_MiB": args.budget // MiB,
        "memcap_MiB": (args.budget + args.headroom) // MiB,
        "h5py_GBps": round(best["h5py"]["GBps"], 3),
        "sphooc_GBps": round(best["sphooc"]["GBps"], 3),
        "ratio": round(ratio, 3),
        "sphooc_RssAnon_MiB": round(best["sphooc"]["RssAnon"] / MiB, 1),
        "sphooc_VmHWM_MiB": round(best["sphooc"]["VmHWM"] / MiB, 1),
        "h5py_VmHWM_MiB": round(best["h5py"]["VmHWM"] / MiB, 1),
        "sphooc_memcap": best["sphooc"]["memcap"],
        "h5py_memcap": best["h5py"]["memcap"],
        "runs": results,
    }
    OUT.mkdir(parents=True, exist_ok=True)
    name = f"analysis_read_{args.size // (1 << 30)}GiB_cap{(args.budget + args.headroom) // MiB}M"
    (OUT / f"{name}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}, indent=1))


if __name__ == "__main__":
    main()
