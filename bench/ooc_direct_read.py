"""Raw cold reads of 4 MiB blocks: page cache against direct I/O, and buffer alignment.

The measurement behind ``ooc``'s swap I/O choices (direct I/O of large blocks, buffers
of 2 MiB multiples on 2 MiB boundaries). Run as root (it drops the page cache)::

    python bench/ooc_direct_read.py --size 4GiB --repeat 2

A file of ``--size`` random float64 values is written once, then read cold in 4 MiB
blocks by: one thread through the page cache (``preadv``); two threads through the page
cache, 24 blocks queued ahead; two threads with ``O_DIRECT`` into buffers on 4 KiB
boundaries; the same into buffers on 2 MiB boundaries. Numpy asks for transparent huge
pages on allocations of 4 MiB and more; ``AnonHugePages`` tells how much of the buffers
got them. Each line: bandwidth, process CPU time (user, system) of the pass.
"""

from __future__ import annotations

import argparse
import os
import queue
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np
from _ooc_common import DATA, MiB, drop_caches, size_arg

BLOCK = 4 * MiB
N_BUFFERS = 32
DEPTH = 24


def _buffers(alignment: int) -> list[np.ndarray]:
    out = []
    for _ in range(N_BUFFERS):
        raw = np.empty(BLOCK + alignment, np.uint8)
        start = -raw.__array_interface__["data"][0] % alignment
        view = raw[start:start + BLOCK]
        view[:] = 0  # fault the pages in before timing
        out.append(view)
    return out


def _huge_kib() -> int:
    with open("/proc/self/smaps_rollup") as f:
        for line in f:
            if line.startswith("AnonHugePages"):
                return int(line.split()[1])
    return 0


def _read_pass(path: str, n_blocks: int, threads: int, direct: bool,
               buffers: list[np.ndarray]) -> tuple[float, float, float]:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECT if direct else 0))
    drop_caches()
    c0, t0 = os.times(), time.perf_counter()
    if threads == 0:  # the calling thread reads, as demand loading does
        for i in range(n_blocks):
            b = buffers[i % N_BUFFERS]
            os.preadv(fd, [b], i * BLOCK)
            b.view(np.float64).sum()
    else:
        jobs: queue.SimpleQueue = queue.SimpleQueue()
        done = [threading.Event() for _ in range(n_blocks)]

        def work() -> None:
            while (i := jobs.get()) is not None:
                os.preadv(fd, [buffers[i % N_BUFFERS]], i * BLOCK)
                done[i].set()

        pool = [threading.Thread(target=work, daemon=True) for _ in range(threads)]
        for t in pool:
            t.start()
        for i in range(min(DEPTH, n_blocks)):
            jobs.put(i)
        for i in range(n_blocks):
            done[i].wait()
            buffers[i % N_BUFFERS].view(np.float64).sum()
            if i + DEPTH < n_blocks:
                jobs.put(i + DEPTH)
        for _ in pool:
            jobs.put(None)
        for t in pool:
            t.join()
    wall = time.perf_counter() - t0
    c1 = os.times()
    os.close(fd)
    return wall, c1.user - c0.user, c1.system - c0.system


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", default="4GiB")
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--data", default=str(DATA))
    a = p.parse_args()
    size = size_arg(a.size) // BLOCK * BLOCK
    Path(a.data).mkdir(parents=True, exist_ok=True)
    path = os.path.join(a.data, "direct_read.bin")
    rng = np.random.default_rng(5)
    with open(path, "wb") as f:
        for _ in range(size // BLOCK):
            f.write(rng.random(BLOCK // 8).tobytes())
        f.flush()
        os.fsync(f.fileno())
    n_blocks = size // BLOCK
    page, huge = 4096, 2 * MiB
    cases = [
        ("page cache, 1 thread (demand)", 0, False, page),
        ("page cache, 2 threads ahead", 2, False, page),
        ("O_DIRECT, 2 threads, 4 KiB-aligned buffers", 2, True, page),
        ("O_DIRECT, 2 threads, 2 MiB-aligned buffers", 2, True, huge),
    ]
    try:
        for r in range(a.repeat):
            for name, threads, direct, alignment in cases:
                buffers = _buffers(alignment)
                hp = _huge_kib() // 1024
                wall, user, system = _read_pass(path, n_blocks, threads, direct, buffers)
                print(f"[{r}] {name:46s} {size / wall / 1e9:5.2f} GB/s  cpu user {user:.2f} s "
                      f"sys {system:.2f} s  huge pages {hp} of {N_BUFFERS * BLOCK // MiB} MiB",
                      flush=True)
                del buffers
    finally:
        os.unlink(path)


if __name__ == "__main__":
    main()
