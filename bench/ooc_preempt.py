"""Preemptive loading on vs off (VII-5.3): repeated scans, random access, compute ~ I/O.

Run inside a memory cgroup of budget + 128 MiB, as root::

    ../shared/tools/memcap 1152M python bench/ooc_preempt.py --size 4GiB --budget 1GiB

For each setting (``preemptive_fraction`` 0 = off, then ``--fraction`` = on) a fresh
manager fills a :class:`ooc.ManagedArray` of ``--size`` (so it lives in the swap file),
and then, page cache dropped before each:

1. ``--passes`` sequential const scans summing every block;
2. one sequential scan with a compute kernel per block calibrated to take about as long
   as reading a block did in the off run's scans; the share of I/O time hidden is
   ``(T_off - T_on) / (T_off - T_compute)``, ``T_compute`` being the kernel alone on a
   resident block, as many times;
3. random access: ``n_blocks`` const pins of blocks drawn at random (same sequence for
   both settings), summing each (last, since it teaches the ring a random order).

Figures: wall times and their ratio, ``misses`` (demand swap-in requests),
``preemptive_hits`` and hits/misses. Also in ``bench/out/ooc_preempt.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np
from _ooc_common import (
    DATA,
    MiB,
    Timer,
    drop_caches,
    memory_line,
    proc_status,
    require_cgroup,
    result,
    save_json,
    settle,
    size_arg,
    wait_idle,
)

import ooc

COLS = 512
KEYS = ("misses", "preemptive_hits", "preemptive_loads", "preemptive_waits", "swap_ins",
        "decays", "bytes_read", "bytes_written")


def _kernel(x: np.ndarray, scratch: np.ndarray, reps: int) -> float:
    """Compute load: ``reps`` elementwise passes over the block (holding the GIL between)."""
    for _ in range(reps):
        np.multiply(x, 1.0000001, out=scratch)
    return float(scratch[0, 0])


def _phase(m, name: str, body) -> dict:
    wait_idle(m)
    m.reset_counters()
    drop_caches()
    with Timer() as t:
        body()
    s = m.stats()
    out = {k: s[k] for k in KEYS}
    out["wall_s"] = t.s
    out["hits_per_miss"] = s["preemptive_hits"] / max(1, s["misses"])
    result(name, **out)
    return out


def run_setting(a, fraction: float, order: np.ndarray, reps: int | None,
                io_per_block: float | None) -> dict:
    rows = a.size // (COLS * 8)
    br = a.block // (COLS * 8)
    m = ooc.MemoryManager(a.budget, swap_dir=a.data, preemptive_fraction=fraction,
                          io_threads=a.io_threads, trace=False)
    arr = ooc.ManagedArray((rows, COLS), np.float64, block_rows=br, manager=m)
    label = f"preemptive_fraction={fraction}"
    with Timer() as t:
        for lo, _, x in arr.iter_blocks(const=False):
            x[...] = np.arange(lo * COLS, lo * COLS + x.size, dtype=np.float64).reshape(x.shape)
    settle(m, arr, a.budget)
    print(f"[{label}] filled {a.size / MiB:.0f} MiB in {t.s:.1f} s", flush=True)
    out: dict = {"fraction": fraction}

    def scans() -> None:
        for _ in range(a.passes):
            for _, _, x in arr.iter_blocks(const=True):
                x.sum()

    def random_access() -> None:
        for i in order:
            with ooc.adhere_to(arr.block(int(i)), const=True) as x:
                x.sum()

    out["seq"] = _phase(m, f"[{label}] {a.passes} sequential scans", scans)
    if reps is None:  # calibrate on this (off) run: kernel time per block ~ I/O per block
        io_per_block = out["seq"]["wall_s"] / (a.passes * arr.n_blocks)
        reps = _calibrate(arr, io_per_block)
        out["io_per_block_s"] = io_per_block
        out["kernel_reps"] = reps
    scratch = np.empty((br, COLS), np.float64)

    def compute_scan() -> None:
        for _, _, x in arr.iter_blocks(const=True):
            _kernel(x, scratch, reps)

    out["compute"] = _phase(m, f"[{label}] scan with compute ~ I/O per block", compute_scan)
    with ooc.adhere_to(arr.block(0), const=True) as x, Timer() as t:
        for _ in range(arr.n_blocks):
            _kernel(x, scratch, reps)
    out["compute_only_s"] = t.s
    result(f"[{label}] the compute kernel alone on a resident block", wall_s=t.s)
    # Random access last: it teaches the ring a random order, which the next
    # sequential pass would first have to unlearn.
    out["random"] = _phase(m, f"[{label}] random access, {len(order)} pins", random_access)
    out["reps"] = reps
    m.close()
    return out


def _calibrate(arr, io_per_block: float) -> int:
    scratch = np.empty(arr.block(0).shape, np.float64)
    with ooc.adhere_to(arr.block(0), const=True) as x:
        _kernel(x, scratch, 3)
        with Timer() as t:
            _kernel(x, scratch, 20)
    per_rep = t.s / 20
    reps = max(1, round(io_per_block / per_rep))
    print(f"calibration: I/O {io_per_block * 1e3:.2f} ms per block, kernel pass "
          f"{per_rep * 1e3:.2f} ms -> {reps} passes per block", flush=True)
    return reps


def arr_blocks(a) -> int:
    """Number of blocks of the benchmark array."""
    return -(-a.size // a.block)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", default="4GiB")
    p.add_argument("--budget", default="1GiB")
    p.add_argument("--block", default="4MiB")
    p.add_argument("--passes", type=int, default=3)
    p.add_argument("--fraction", type=float, default=0.1)
    p.add_argument("--io-threads", type=int, default=2)
    p.add_argument("--data", default=str(DATA))
    a = p.parse_args()
    a.size, a.budget, a.block = size_arg(a.size), size_arg(a.budget), size_arg(a.block)
    Path(a.data).mkdir(parents=True, exist_ok=True)
    require_cgroup(a.budget)
    base = proc_status()
    n_blocks = arr_blocks(a)
    order = np.random.default_rng(7).integers(0, n_blocks, n_blocks)
    off = run_setting(a, 0.0, order, None, None)
    on = run_setting(a, a.fraction, order, off["reps"], off["io_per_block_s"])
    mem = memory_line(base)
    res = {"args": vars(a), "off": off, "on": on, "mem": mem, "base": base}
    save_json("ooc_preempt", res)

    so, sn = off["seq"], on["seq"]
    print("\nsummary (on = preemptive_fraction "
          f"{a.fraction}, off = 0; same run, same data size):")
    print(f"  sequential x{a.passes}: wall off {so['wall_s']:.2f} s / on {sn['wall_s']:.2f} s "
          f"= {so['wall_s'] / sn['wall_s']:.2f}x (target >= 1.2x)")
    print(f"    hits/misses on: {sn['preemptive_hits']}/{sn['misses']} = "
          f"{sn['hits_per_miss']:.1f} (target >= 40)")
    print(f"    demand swap-in requests (misses) off {so['misses']} / on {sn['misses']} = "
          f"{so['misses'] / max(1, sn['misses']):.1f}x fewer (target >= 10x)")
    ro, rn = off["random"], on["random"]
    print(f"  random: wall off {ro['wall_s']:.2f} s / on {rn['wall_s']:.2f} s: on is "
          f"{rn['wall_s'] / ro['wall_s'] - 1:+.1%} (target <= +5 %); bytes read off "
          f"{ro['bytes_read'] / MiB:.0f} MiB / on {rn['bytes_read'] / MiB:.0f} MiB")
    co, cn = off["compute"]["wall_s"], on["compute"]["wall_s"]
    tc = 0.5 * (off["compute_only_s"] + on["compute_only_s"])
    hidden = (co - cn) / max(1e-9, co - tc)
    print(f"  compute ~ I/O ({off['reps']} kernel passes per block): off {co:.2f} s, on "
          f"{cn:.2f} s, compute alone {tc:.2f} s -> {hidden:.0%} of the I/O time hidden "
          "(target >= 50 %)")
    io = off["io_per_block_s"]
    print(f"    balance check: compute alone {tc / arr_blocks(a) * 1e3:.2f} ms per block against "
          f"I/O {io * 1e3:.2f} ms per block measured in the off scans")


if __name__ == "__main__":
    main()
