"""Lazy loading: a large file under a small budget reads only what is used."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from _snapfiles import bytes_read, write_one_type_header

from sphooc import analysis, ooc

N = 9_600_000  # 28 bytes per particle: about 256 MiB of particle data
BUDGET = 32 << 20
# The scale, run on demand (pytest -m bigdata): 4 GiB of particles, 256 MiB budget.
N_BIG = 16 * N
BUDGET_BIG = 256 << 20


def _write(path, N):
    step = 1_200_000
    with h5py.File(path, "w") as f:
        write_one_type_header(f, 1, N, mass=1.0, box=1000.0)
        group = f.create_group("PartType1")
        coordinates = group.create_dataset("Coordinates", (N, 3), dtype="f4")
        velocities = group.create_dataset("Velocities", (N, 3), dtype="f4")
        ids = group.create_dataset("ParticleIDs", (N,), dtype="u4")
        for start in range(0, N, step):
            stop = min(N, start + step)
            # Integer arithmetic: float32 cannot count past 2**24 exactly.
            rows = np.arange(start, stop, dtype=np.int64)
            coordinates[start:stop] = np.stack(
                [rows % 1000, rows % 7, rows % 13], axis=1
            ).astype(np.float32)
            velocities[start:stop] = np.ones((stop - start, 3), dtype=np.float32)
            ids[start:stop] = np.arange(start, stop, dtype=np.uint32)
    return path


@pytest.fixture(scope="module")
def bigfile(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("big") / "big.hdf5", N)


@pytest.mark.slow
def test_lazy_load_touches_only_what_is_used(bigfile):
    assert bigfile.stat().st_size >= 250 << 20
    _check_lazy(bigfile, N, BUDGET)


@pytest.mark.bigdata
def test_lazy_load_of_4gib_under_256mib(tmp_path):
    path = _write(tmp_path / "huge.hdf5", N_BIG)
    assert path.stat().st_size >= 4 << 30
    _check_lazy(path, N_BIG, BUDGET_BIG)


def _check_lazy(bigfile, N, BUDGET):
    with ooc.MemoryManager(BUDGET) as manager:
        before = bytes_read()
        snap = analysis.load(bigfile, manager=manager)
        assert len(snap.dm) == N
        field = snap.dm["Coordinates"]
        assert field.shape == (N, 3)
        assert bytes_read() - before < 1 << 20  # headers only
        assert manager.stats()["source_bytes_read"] == 0

        # A few rows read one block, not the field.
        middle = N // 2
        rows = field[middle : middle + 10]
        np.testing.assert_array_equal(rows[:, 0], np.arange(middle, middle + 10) % 1000)
        stats = manager.stats()
        assert 0 < stats["source_bytes_read"] <= 8 << 20

        # A const scan of one field reads that field once, writes no swap, stays in budget.
        before = bytes_read()
        total = 0.0
        for _, _, block in snap.dm["Velocities"].iter_blocks():
            total += float(block.sum(dtype=np.float64))
        assert total == 3 * N
        stats = manager.stats()
        velocity_bytes = N * 3 * 4
        assert stats["bytes_written"] == 0 and stats["swap_outs"] == 0
        assert stats["peak_resident_bytes"] <= BUDGET
        read = bytes_read() - before
        # Once, up to a few blocks re-read after a preloaded block decayed (<= 2 %).
        slack = max(16 << 20, velocity_bytes // 50)
        assert velocity_bytes <= read < velocity_bytes + slack
        assert stats["source_bytes_read"] <= velocity_bytes + (8 << 20) + slack

        # A region selection scans Coordinates only; ParticleIDs of the few selected.
        part = snap.dm.select(analysis.Slab("x", 10, 11))
        before = bytes_read()
        ids = np.asarray(part["ParticleIDs"])
        assert len(ids) == N // 1000 and np.all(ids % 1000 == 10)
        assert bytes_read() - before >= N * 12  # the coordinates, once
        assert manager.stats()["bytes_written"] == 0
