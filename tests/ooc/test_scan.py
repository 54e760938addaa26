"""ooc.scan: one-pass column scans read ahead on the I/O threads, within the budget."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sphooc import ooc
from sphooc.errors import InputError
from sphooc.ooc.scan import scan, scan_chunk_rows


class _Recording:
    """A numpy-backed source that records which thread read which rows."""

    def __init__(self, array: np.ndarray, fail_at: int | None = None) -> None:
        self.array = array
        self.shape = array.shape
        self.dtype = array.dtype
        self.fail_at = fail_at
        self.reads: list[tuple[int, int, str]] = []
        self.lock = threading.Lock()

    def __getitem__(self, key: slice) -> np.ndarray:
        with self.lock:
            self.reads.append((key.start, key.stop, threading.current_thread().name))
        if self.fail_at is not None and key.start <= self.fail_at < key.stop:
            raise OSError(f"disk error at row {self.fail_at}")
        return self.array[key]


@settings(max_examples=40, deadline=None)
@given(n=st.integers(0, 3000), chunk=st.integers(1, 700), depth=st.integers(1, 4),
       start=st.integers(0, 3000), length=st.integers(0, 3000))
def test_scan_yields_every_row_once_in_order(n: int, chunk: int, depth: int, start: int,
                                             length: int) -> None:
    rng = np.random.default_rng(n)
    positions = rng.random((n, 3)).astype(np.float32)
    ids = np.arange(n, dtype=np.uint64)
    start = min(start, n)
    stop = min(n, start + length)
    with ooc.MemoryManager("4MiB") as m:
        sources = [_Recording(positions), _Recording(ids)]
        got_pos, got_ids, bounds = [], [], []
        for a, b, (p, i) in scan(sources, start=start, stop=stop, chunk_rows=chunk,
                                 manager=m, depth=depth):
            bounds.append((a, b))
            got_pos.append(p.copy())
            got_ids.append(i.copy())
        assert m.stats()["resident_bytes"] == 0  # every buffer given back
        assert m.stats()["source_bytes_read"] == (stop - start) * (12 + 8)
    expected = [(a, min(a + chunk, stop)) for a in range(start, stop, chunk)]
    assert bounds == expected
    if expected:
        np.testing.assert_array_equal(np.concatenate(got_pos), positions[start:stop])
        np.testing.assert_array_equal(np.concatenate(got_ids), ids[start:stop])
    for source in sources:  # each row read exactly once
        assert sorted((a, b) for a, b, _ in source.reads) == expected


def test_scan_reads_ahead_on_the_io_threads_and_stays_in_budget() -> None:
    n = 1 << 20  # 8 MiB of float64, eight times the budget
    source = _Recording(np.arange(n, dtype=np.float64))
    with ooc.MemoryManager("1MiB") as m:
        total = 0.0
        peak = 0
        for _, _, (a,) in scan([source], manager=m):
            total += float(a.sum())
            peak = max(peak, m.stats()["resident_bytes"])
        assert peak <= m.limit
        assert m.stats()["peak_resident_bytes"] <= m.limit
    assert total == float(np.arange(n, dtype=np.float64).sum())
    assert {name for _, _, name in source.reads} <= {"ooc-io-0", "ooc-io-1"}


def test_scan_reuses_its_buffers() -> None:
    """Buffers go back to the pool a step after use, and later chunks take them."""
    source = _Recording(np.zeros(64 << 10))
    with ooc.MemoryManager("4MiB") as m:
        seen = set()
        for _, _, (a,) in scan([source], chunk_rows=4096, manager=m):
            seen.add(a.__array_interface__["data"][0])
        # 16 chunks through at most depth + 1 = 3 buffers (a fresh one only when the
        # pool had none of the size).
        assert len(seen) <= 4


def test_scan_stopped_early_frees_everything() -> None:
    source = _Recording(np.ones(100_000))
    with ooc.MemoryManager("4MiB") as m:
        generator = scan([source], chunk_rows=1000, manager=m, depth=3)
        for i, _ in enumerate(generator):
            if i == 2:
                break
        generator.close()
        assert m.stats()["resident_bytes"] == 0
        assert m.stats()["pinned_bytes"] == 0 if "pinned_bytes" in m.stats() else True


def test_scan_raises_a_failed_read_when_its_chunk_is_reached() -> None:
    source = _Recording(np.ones(10_000), fail_at=5500)
    with ooc.MemoryManager("4MiB") as m:
        reached = []
        with pytest.raises(OSError, match="disk error at row 5500"):
            for a, _, _ in scan([source], chunk_rows=1000, manager=m):
                reached.append(a)
        assert reached == [0, 1000, 2000, 3000, 4000]
        assert m.stats()["resident_bytes"] == 0


def test_scan_checks_its_arguments() -> None:
    with ooc.MemoryManager("4MiB") as m:
        with pytest.raises(InputError, match="differ in length"):
            scan([np.zeros(10), np.zeros(11)], manager=m)
        with pytest.raises(InputError, match="out of range"):
            scan([np.zeros(10)], start=5, stop=11, manager=m)
        with pytest.raises(InputError, match="depth"):
            scan([np.zeros(10)], depth=0, manager=m)
        with pytest.raises(InputError, match="at least one source"):
            scan([], manager=m)


def test_chunk_rows_fit_the_budget() -> None:
    sources = [np.zeros((10, 3), np.float32), np.zeros(10, np.float32)]
    rows = scan_chunk_rows(sources, budget=3 << 20, depth=2)
    assert rows * 16 * 3 <= 3 << 20  # two in flight and one held
    assert scan_chunk_rows(sources, budget=1, depth=2) == 1
    assert scan_chunk_rows(sources, budget=1 << 40, depth=2) * 16 <= 64 << 20
