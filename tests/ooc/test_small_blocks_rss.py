"""Small blocks keep the process within the budget: RSS growth over the run, measured in a
fresh interpreter, stays within 1.2 x the budget plus the blocks' records."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

# A 64 MiB array of 16 KiB blocks under a 16 MiB budget, two I/O threads loading while
# the main thread evicts: fill, read-modify-write, two threads on random blocks, a const
# scan. The growth is that of VmHWM (peak resident set) from after the imports and the
# array's records to the end, less that of RssFile (library pages first touched during
# the run, not the manager's memory).
_RUN = r"""
import json, sys, threading
import numpy as np
from sphooc import ooc

def status():
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            key, _, rest = line.partition(":")
            if key in ("VmHWM", "RssFile"):
                out[key] = int(rest.split()[0]) * 1024
    return out

budget, block, size = (int(v) for v in sys.argv[2:5])
m = ooc.MemoryManager(budget, swap_dir=sys.argv[1], io_threads=2, trace=False)
cols = 512
arr = ooc.ManagedArray((size // (cols * 8), cols), np.float64,
                       block_rows=block // (cols * 8), manager=m)
base = status()
for lo, _, x in arr.iter_blocks(const=False):
    x[...] = lo
for _, _, x in arr.iter_blocks(const=False):
    x += 1.0

def work(seed):
    rng = np.random.default_rng(seed)
    for i in rng.integers(0, arr.n_blocks, arr.n_blocks // 2):
        with ooc.adhere_to(arr.block(int(i))) as x:
            x += 1.0

threads = [threading.Thread(target=work, args=(s,)) for s in (1, 2)]
for t in threads:
    t.start()
for t in threads:
    t.join()
total = 0.0
for _, _, x in arr.iter_blocks(const=True):
    total += float(x.sum())
stats = m.stats()
end = status()
m.close()
print(json.dumps({"base": base, "end": end, "records": stats["record_bytes"],
                  "peak": stats["peak_resident_bytes"], "blocks": arr.n_blocks}))
"""

MIB = 1 << 20


@pytest.mark.slow
def test_rss_of_16_kib_blocks_stays_near_the_budget(tmp_path):
    budget = 16 * MIB
    done = subprocess.run(
        [sys.executable, "-c", _RUN, str(tmp_path), str(budget), str(16 << 10), str(64 * MIB)],
        capture_output=True, text=True, timeout=600, check=False,
        env={**os.environ, "SPHOOC_MALLOC_TUNING": "1"},
    )
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout.splitlines()[-1])
    growth = (r["end"]["VmHWM"] - r["base"]["VmHWM"]) - (r["end"]["RssFile"]
                                                         - r["base"]["RssFile"])
    assert r["peak"] <= budget
    assert r["records"] == r["blocks"] * 1024
    assert growth <= 1.2 * budget + r["records"], (
        f"RSS grew by {growth / MIB:.1f} MiB under a {budget / MIB:.0f} MiB budget "
        f"(records {r['records'] / MIB:.1f} MiB)"
    )
