"""Snapshot scans: every byte a map needs read once, straight from the file, ahead of use."""

from __future__ import annotations

import itertools

import h5py
import numpy as np
import pytest
from _snapfiles import bytes_read, write_one_type_header

from sphooc import analysis, ooc
from sphooc.analysis.io._sources import HDF5DatasetSource, close_hdf5

N = 600_000  # 16 bytes a particle of Coordinates and SmoothingLength: 9.6 MB
BUDGET = 1 << 20


def _write(path, n=N, **dataset_options):
    rng = np.random.default_rng(3)
    with h5py.File(path, "w") as f:
        write_one_type_header(f, 0, n, mass=0.5, box=100.0)
        gas = f.create_group("PartType0")
        gas.create_dataset("Coordinates", data=rng.uniform(0, 100, (n, 3)).astype(np.float32),
                           **dataset_options)
        gas.create_dataset("SmoothingLength", data=rng.uniform(0.5, 2, n).astype(">f4"),
                           **dataset_options)
    return path


@pytest.fixture(scope="module")
def snapshot_file(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("scan") / "snap.hdf5")


def test_a_map_scan_reads_each_byte_once_under_a_small_budget(snapshot_file) -> None:
    with h5py.File(snapshot_file) as f:
        positions = f["PartType0/Coordinates"][:]
        hsml = f["PartType0/SmoothingLength"][:].astype(np.float32)
    with ooc.MemoryManager(BUDGET) as manager:
        snap = analysis.load(snapshot_file, manager=manager)
        before = bytes_read()
        got = {"Coordinates": [], "SmoothingLength": [], "Masses": []}
        for chunk in snap.gas.iter_chunks(["Coordinates", "SmoothingLength", "Masses"]):
            for name, rows in chunk.items():
                got[name].append(rows.copy())
        read = bytes_read() - before
        stats = manager.stats()
        assert stats["peak_resident_bytes"] <= BUDGET
        assert stats["resident_bytes"] == 0  # nothing of the scan stays resident
        assert stats["bytes_written"] == 0
    field_bytes = N * (12 + 4)
    # Once: the two stored fields, and nothing else beyond a little HDF5 metadata.
    assert field_bytes <= read < field_bytes + (256 << 10)
    np.testing.assert_array_equal(np.concatenate(got["Coordinates"]), positions)
    np.testing.assert_array_equal(np.concatenate(got["SmoothingLength"]), hsml)
    assert np.all(np.concatenate(got["Masses"]) == 0.5)


def test_field_blocks_are_the_rows_in_order(snapshot_file) -> None:
    with h5py.File(snapshot_file) as f:
        positions = f["PartType0/Coordinates"][:]
    with ooc.MemoryManager(BUDGET) as manager:
        snap = analysis.load(snapshot_file, manager=manager)
        bounds, rows = [], []
        for start, stop, block in snap.gas["Coordinates"].iter_blocks():
            bounds.append((start, stop))
            rows.append(block.copy())
    assert bounds[0][0] == 0 and bounds[-1][1] == N
    assert all(a[1] == b[0] for a, b in itertools.pairwise(bounds))
    np.testing.assert_array_equal(np.concatenate(rows), positions)


@pytest.mark.parametrize("options", [{}, {"chunks": (4096, 3), "compression": "gzip"}],
                         ids=["contiguous", "chunked-gzip"])
def test_read_into_matches_h5py(tmp_path, options) -> None:
    path = _write(tmp_path / "s.hdf5", n=20_000,
                  **({} if not options else {"compression": "gzip"}))
    with h5py.File(path) as f:
        expected = f["PartType0/Coordinates"][:]
        swapped = f["PartType0/SmoothingLength"][:]
    source = HDF5DatasetSource(path, "PartType0/Coordinates", expected.shape, expected.dtype)
    out = np.empty((7000, 3), np.float32)
    source.read_into(5000, 12000, out)
    np.testing.assert_array_equal(out, expected[5000:12000])
    # Big-endian storage is read through HDF5 and converted to native order.
    source = HDF5DatasetSource(path, "PartType0/SmoothingLength", swapped.shape, swapped.dtype)
    assert source.dtype.isnative
    out = np.empty(100, source.dtype)
    source.read_into(19_900, 20_000, out)
    np.testing.assert_array_equal(out, swapped[19_900:])


def test_a_rewritten_file_is_read_anew(tmp_path) -> None:
    path = _write(tmp_path / "s.hdf5", n=1000)
    with h5py.File(path) as f:
        shape, dtype = f["PartType0/Coordinates"].shape, f["PartType0/Coordinates"].dtype
    source = HDF5DatasetSource(path, "PartType0/Coordinates", shape, dtype)
    first = source[0:1000]
    close_hdf5(path)  # h5py cannot truncate a file this process holds open
    with h5py.File(path, "w") as f:  # another layout: a leading dataset moves the data
        f.create_dataset("padding", data=np.zeros(12345, np.uint8))
        f.create_dataset("PartType0/Coordinates", data=first[::-1] + 1)
    np.testing.assert_array_equal(source[0:1000], first[::-1] + 1)
