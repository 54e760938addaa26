"""Peak anonymous memory of an out-of-core run against the budget, and no OOM kill.

Run inside a memory cgroup of budget + 128 MiB, as root::

    ../shared/tools/memcap 1152M python bench/ooc_peakmem.py --size 4GiB --budget 1GiB

After the imports the interpreter baseline (RssAnon, VmHWM) is read. Then, on a
:class:`ooc.ManagedArray` of ``--size`` (float64, 4 MiB blocks): fill every block, add 1
to every block in order, two threads adding 1 to random blocks, and a const scan. A
thread samples RssAnon every 5 ms; at the end VmHWM is read. The target is peak
``RssAnon`` (and ``VmHWM``) <= budget x 1.05 + the interpreter baseline; memcap's line
tells whether the OOM killer fired. The loop bodies allocate nothing themselves, so what
is above the baseline is the manager's (block buffers, the blocks' records, which
``stats()["record_bytes"]`` bounds, and the allocator's keep). ``--block 16KiB`` measures
small blocks.
Also in ``bench/out/ooc_peakmem.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np
from _ooc_common import (
    DATA,
    MiB,
    RssSampler,
    memory_line,
    proc_status,
    require_cgroup,
    save_json,
    size_arg,
    wait_idle,
)

from sphooc import ooc


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", default="4GiB")
    p.add_argument("--budget", default="1GiB")
    p.add_argument("--block", default="4MiB")
    p.add_argument("--io-threads", type=int, default=2)
    p.add_argument("--data", default=str(DATA))
    a = p.parse_args()
    a.size, a.budget, a.block = size_arg(a.size), size_arg(a.budget), size_arg(a.block)
    Path(a.data).mkdir(parents=True, exist_ok=True)
    require_cgroup(a.budget)
    base = proc_status()
    memory_line()
    cols = 512
    rows, br = a.size // (cols * 8), a.block // (cols * 8)
    m = ooc.MemoryManager(a.budget, swap_dir=a.data, io_threads=a.io_threads, trace=False)
    arr = ooc.ManagedArray((rows, cols), np.float64, block_rows=br, manager=m)
    phases = {}
    with RssSampler() as total:
        for name, body in (("fill", lambda: _fill(arr)), ("sequential +1", lambda: _rmw(arr)),
                           ("2 threads random +1", lambda: _threads(arr)),
                           ("const scan", lambda: _scan(arr))):
            with RssSampler() as s:
                t0 = time.perf_counter()
                body()
                wait_idle(m)
                dt = time.perf_counter() - t0
            phases[name] = {"wall_s": dt, "peak_rss_anon": s.peak}
            print(f"{name:22s} {dt:6.2f} s  peak RssAnon {s.peak / MiB:7.1f} MiB "
                  f"(+{(s.peak - base['RssAnon']) / MiB:.1f} MiB over the interpreter)",
                  flush=True)
    st = m.stats()
    end = memory_line(base)
    m.close()
    after_close = proc_status()
    budget_mib = a.budget / MiB
    peak_anon = total.peak - base["RssAnon"]
    hwm = end["VmHWM"] - base["VmHWM"]
    res = {"args": vars(a), "base": base, "end": end, "after_close": after_close,
           "phases": phases, "peak_rss_anon": total.peak,
           "peak_resident_bytes": st["peak_resident_bytes"],
           "record_bytes": st["record_bytes"],
           "malloc_env": {k: v for k, v in os.environ.items() if k.startswith("MALLOC_")}}
    save_json("ooc_peakmem", res)
    print(f"\nsummary (budget {budget_mib:.0f} MiB, target <= {1.05 * budget_mib:.0f} MiB "
          "above the interpreter):")
    print(f"  interpreter baseline: RssAnon {base['RssAnon'] / MiB:.1f} MiB, VmHWM "
          f"{base['VmHWM'] / MiB:.1f} MiB")
    print(f"  manager peak_resident_bytes {st['peak_resident_bytes'] / MiB:.1f} MiB, "
          f"record_bytes {st['record_bytes'] / MiB:.1f} MiB ({arr.n_blocks} blocks)")
    print(f"  peak RssAnon (sampled) {total.peak / MiB:.1f} MiB = baseline + "
          f"{peak_anon / MiB:.1f} MiB = {peak_anon / a.budget:.3f} x budget")
    print(f"  VmHWM {end['VmHWM'] / MiB:.1f} MiB = baseline + {hwm / MiB:.1f} MiB = "
          f"{hwm / a.budget:.3f} x budget")
    print(f"  RssAnon after close {after_close['RssAnon'] / MiB:.1f} MiB")


def _fill(arr) -> None:
    for lo, _, x in arr.iter_blocks(const=False):
        x[...] = lo


def _rmw(arr) -> None:
    for _, _, x in arr.iter_blocks(const=False):
        x += 1.0


def _scan(arr) -> None:
    for _, _, x in arr.iter_blocks(const=True):
        x.sum()


def _threads(arr) -> None:
    def work(seed: int) -> None:
        rng = np.random.default_rng(seed)
        for i in rng.integers(0, arr.n_blocks, arr.n_blocks // 2):
            with ooc.adhere_to(arr.block(int(i))) as x:
                x += 1.0

    ts = [threading.Thread(target=work, args=(s,)) for s in (1, 2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()


if __name__ == "__main__":
    main()
