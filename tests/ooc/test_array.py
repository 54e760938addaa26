"""ManagedArray: blocks, indexing against numpy, sources that are never written to swap."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import zarr
from hypothesis import given, settings
from hypothesis import strategies as st

from sphooc import ooc

KIB = 1024


@pytest.fixture
def manager(make_manager):
    return make_manager(64 * KIB)


@pytest.fixture(scope="module")
def shared_manager(tmp_path_factory):
    """One small manager for the hypothesis tests (examples free their arrays)."""
    with ooc.MemoryManager(8 * KIB, swap_dir=str(tmp_path_factory.mktemp("swap"))) as m:
        yield m


def test_blocks_and_bounds(manager):
    a = ooc.ManagedArray((1000, 3), np.float32, block_rows=64, manager=manager)
    assert (a.shape, a.dtype, a.nbytes, len(a), a.ndim) == ((1000, 3), np.float32, 12000, 1000,
                                                              2)
    assert a.n_blocks == 16
    assert a.block_bounds(0) == (0, 64) and a.block_bounds(15) == (960, 1000)
    assert a.block_bounds(-1) == (960, 1000)
    assert a.block(15).shape == (40, 3)
    with pytest.raises(IndexError):
        a.block_bounds(16)
    b = ooc.ManagedArray(10_000_000, np.float64, manager=make_big_manager(manager))
    assert b.block(0).nbytes == 4 << 20  # default block size
    c = ooc.ManagedArray((10, 1000), np.float64, block_bytes="16KiB", manager=manager)
    assert c.block_rows == 2
    with pytest.raises(ValueError, match="not both"):
        ooc.ManagedArray(10, block_rows=2, block_bytes=100, manager=manager)
    with pytest.raises(ValueError, match="dimension"):
        ooc.ManagedArray((), manager=manager)


def make_big_manager(m):
    return ooc.MemoryManager("64MiB", swap_dir=m.swap.directory if m.swap else None)


def test_from_numpy_round_trip_through_swap(manager):
    x = np.random.default_rng(0).normal(size=(20_000, 4))  # 640 KiB, 10x the budget
    a = ooc.ManagedArray.from_numpy(x, block_bytes="8KiB", manager=manager)
    assert manager.stats()["swap_outs"] > 0
    np.testing.assert_array_equal(a.to_numpy(), x)
    np.testing.assert_array_equal(np.asarray(a), x)
    assert manager.stats()["peak_resident_bytes"] <= manager.limit


def _index(draw, n):
    kind = draw(st.sampled_from(["int", "slice", "ints", "bool"]))
    if kind == "int":
        return draw(st.integers(-n, n - 1))
    if kind == "slice":
        bound = st.none() | st.integers(-n - 3, n + 3)
        step = draw(st.none() | st.integers(-7, 7).filter(lambda s: s != 0))
        return slice(draw(bound), draw(bound), step)
    if kind == "ints":
        return np.array(draw(st.lists(st.integers(-n, n - 1), max_size=30)), dtype=np.int64)
    return np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))


@st.composite
def keys(draw, n):
    k0 = _index(draw, n)
    rest = draw(st.sampled_from([(), (1,), (slice(None, None, 2),), (Ellipsis, -1),
                                 (slice(1, 3), 0)]))
    return (k0, *rest) if rest else k0


@settings(max_examples=80, deadline=None)
@given(key=keys(97), block_rows=st.integers(1, 40))
def test_getitem_matches_numpy(key, block_rows, shared_manager):
    m = shared_manager
    x = np.arange(97 * 4 * 3, dtype=np.int32).reshape(97, 4, 3)
    a = ooc.ManagedArray.from_numpy(x, block_rows=block_rows, manager=m)
    expected = x[key]
    got = a[key]
    assert np.shape(got) == np.shape(expected)
    np.testing.assert_array_equal(got, expected)
    a.free()


@settings(max_examples=60, deadline=None)
@given(key=keys(53), block_rows=st.integers(1, 20), scalar=st.booleans())
def test_setitem_matches_numpy(key, block_rows, scalar, shared_manager):
    m = shared_manager
    x = np.zeros((53, 4, 3), np.int32)
    a = ooc.ManagedArray.from_numpy(x, block_rows=block_rows, manager=m)
    shape = x[key].shape
    value = 7 if scalar else np.arange(int(np.prod(shape)), dtype=np.int32).reshape(shape)
    if isinstance(key, np.ndarray) and key.dtype != bool and len(np.unique(key % 53)) < len(key):
        value = 7  # numpy leaves the winner of duplicate indices unspecified
    x[key] = value
    a[key] = value
    np.testing.assert_array_equal(a.to_numpy(), x)
    a.free()


def test_getitem_pins_only_touched_blocks(make_manager):
    m = make_manager(64 * KIB, preemptive_fraction=0)
    x = np.arange(10_000, dtype=np.float64)
    a = ooc.ManagedArray.from_numpy(x, block_rows=1000, manager=m)  # 10 blocks of 8 KiB
    m.reset_counters()
    before = [a.block(i).resident for i in range(10)]
    assert a[[1500, 1700]].tolist() == [1500.0, 1700.0]
    after = [a.block(i).resident for i in range(10)]
    assert {i for i in range(10) if after[i] and not before[i]} <= {1}
    assert m.stats()["misses"] <= 1


def test_bad_indices(manager):
    a = ooc.ManagedArray((10, 2), block_rows=3, manager=manager)
    with pytest.raises(IndexError, match="out of bounds"):
        a[10]
    with pytest.raises(IndexError, match="out of bounds"):
        a[[0, 11]]
    with pytest.raises(IndexError, match="boolean"):
        a[np.ones(3, bool)]
    with pytest.raises(IndexError, match="trailing"):
        a[[0, 1], [0, 1]]
    with pytest.raises(IndexError, match="new axis"):
        a[None]
    with pytest.raises(IndexError):
        a[np.array([0.5])]
    assert a[2:5, [1, 0]].shape == (3, 2)  # advanced trailing index after a slice


def test_iter_blocks_pins_while_held(manager):
    a = ooc.ManagedArray.from_numpy(np.arange(100.0), block_rows=30, manager=manager)
    it = a.iter_blocks(const=False)
    start, stop, blk = next(it)
    assert (start, stop) == (0, 30) and a.block(0)._b.pins == 1
    blk[:] = -1
    start, stop, blk = next(it)
    assert a.block(0)._b.pins == 0 and a.block(1)._b.pins == 1
    it.close()
    assert a.block(1)._b.pins == 0
    assert a[:30].tolist() == [-1.0] * 30
    bounds = [(s, e) for s, e, _ in a.iter_blocks()]
    assert bounds == [(0, 30), (30, 60), (60, 90), (90, 100)]
    for _, _, blk in a.iter_blocks():
        assert not blk.flags.writeable
        break


def test_free_releases_everything(manager):
    a = ooc.ManagedArray.from_numpy(np.ones(100_000), block_bytes="8KiB", manager=manager)
    assert manager.stats()["blocks"] == a.n_blocks
    a.free()
    s = manager.stats()
    assert s["blocks"] == 0 and s["resident_bytes"] == 0 and s["swapped_bytes"] == 0


def test_take_hands_one_block_over_without_a_copy(make_manager):
    m = make_manager(1 << 20)
    x = np.random.default_rng(1).normal(size=(300, 200))  # 480 KiB: one pooled buffer
    a = ooc.ManagedArray.from_numpy(x, block_rows=300, manager=m)
    with ooc.adhere_to(a.block(0), const=True) as view:
        address = view.__array_interface__["data"][0]
    taken = a.take()
    assert taken.__array_interface__["data"][0] == address  # the block's own buffer
    np.testing.assert_array_equal(taken, x)
    assert taken.flags.writeable and taken.flags.c_contiguous
    s = m.stats()
    # It left the manager: neither in use nor kept for reuse by the next block.
    assert s["blocks"] == 0 and s["resident_bytes"] == 0 and s["pooled_bytes"] == 0
    b = ooc.ManagedArray((300, 200), np.float64, block_rows=300, fill=7.0, manager=m)
    with ooc.adhere_to(b.block(0)) as other:
        other[...] = -1.0
    np.testing.assert_array_equal(taken, x)


def test_take_copies_several_blocks_through_swap(manager):
    x = np.random.default_rng(2).normal(size=(20_000, 4))  # 10x the budget
    a = ooc.ManagedArray.from_numpy(x, block_bytes="8KiB", manager=manager)
    np.testing.assert_array_equal(a.take(), x)
    s = manager.stats()
    assert s["blocks"] == 0 and s["resident_bytes"] == 0 and s["swapped_bytes"] == 0


# -- sources -------------------------------------------------------------------------------
def _sources(tmp_path, x):
    f = h5py.File(tmp_path / "a.h5", "w", driver="core", backing_store=False)
    f["x"] = x
    z = zarr.create_array(store={}, shape=x.shape, chunks=(1000, x.shape[1]), dtype=x.dtype)
    z[:] = x
    mm = np.memmap(tmp_path / "x.dat", dtype=x.dtype, mode="w+", shape=x.shape)
    mm[:] = x
    mm.flush()
    ro = np.memmap(tmp_path / "x.dat", dtype=x.dtype, mode="r", shape=x.shape)
    return {"hdf5": f["x"], "zarr": z, "memmap": ro}, f


@pytest.mark.parametrize("kind", ["hdf5", "zarr", "memmap"])
def test_source_blocks_are_read_on_use_and_never_written(kind, tmp_path, make_manager):
    x = np.random.default_rng(3).random((20_000, 3)).astype(np.float32)  # 240 KiB
    sources, f = _sources(tmp_path, x)
    m = make_manager(48 * KIB)
    ctor = {"hdf5": ooc.ManagedArray.from_hdf5, "zarr": ooc.ManagedArray.from_zarr,
            "memmap": ooc.ManagedArray.from_source}[kind]
    a = ctor(sources[kind], block_rows=1000, manager=m)
    assert m.stats()["resident_bytes"] == 0  # nothing read yet
    for _ in range(2):
        total = sum(float(blk.sum(dtype=np.float64)) for _, _, blk in a.iter_blocks())
        assert total == pytest.approx(float(x.sum(dtype=np.float64)), rel=1e-12)
    s = m.stats()
    assert s["bytes_written"] == 0 and s["swap_outs"] == 0  # unmodified: dropped, not written
    assert s["source_reads"] >= 2 * a.n_blocks - 48 // 12
    np.testing.assert_array_equal(a[::7], x[::7])
    # A modified block is written to swap on eviction and read back from there.
    a[5] = -1
    for _ in a.iter_blocks():
        pass
    assert m.stats()["bytes_written"] == 1000 * 3 * 4  # one block
    assert a[5].tolist() == [-1.0] * 3
    assert a[6].tolist() == x[6].tolist()
    assert float(sources[kind][5][0]) == float(x[5][0])  # the source is untouched
    f.close()


def test_virtual_source(make_manager):
    class Concat:
        """Rows of several arrays, one after the other (like a multi-file snapshot)."""

        def __init__(self, parts):
            self.parts = parts
            self.shape = (sum(len(p) for p in parts),)
            self.dtype = parts[0].dtype

        def __getitem__(self, s):
            return np.concatenate(self.parts)[s]

    parts = [np.arange(0, 500), np.arange(500, 1200), np.arange(1200, 1250)]
    a = ooc.ManagedArray.from_source(Concat(parts), block_rows=128, manager=make_manager())
    np.testing.assert_array_equal(a.to_numpy(), np.arange(1250))

    class Bad:
        shape = (10,)
        dtype = np.dtype(np.int64)

        def __getitem__(self, s):
            return np.zeros(3)

    b = ooc.ManagedArray.from_source(Bad(), block_rows=5, manager=make_manager())
    with pytest.raises(ooc.OOCError, match="shape"):
        b[0]
    with pytest.raises(TypeError, match="shape"):
        ooc.ManagedArray.from_source(object())


def test_whole_block_assignment_reads_nothing(make_manager):
    m = make_manager(32 * KIB, preemptive_fraction=0)
    x = np.arange(16_000, dtype=np.float64)  # 128 KiB in blocks of 8 KiB
    a = ooc.ManagedArray.from_numpy(x, block_rows=1000, manager=m)
    m.reset_counters()
    a[1000:9000] = -x[1000:9000]  # eight whole blocks, most of them in swap
    assert m.stats()["bytes_read"] == 0
    a[500:1500] = 7  # partial blocks are read first
    assert m.stats()["bytes_read"] > 0
    y = x.copy()
    y[1000:9000] *= -1
    y[500:1500] = 7
    np.testing.assert_array_equal(a.to_numpy(), y)


def test_empty_and_one_dimensional_edges(manager):
    e = ooc.ManagedArray((0, 3), np.float32, manager=manager)
    assert e.n_blocks == 0 and len(e) == 0
    assert e.to_numpy().shape == (0, 3)
    assert e[:].shape == (0, 3) and e[[]].shape == (0, 3)
    assert list(e.iter_blocks()) == []
    one = ooc.ManagedArray.from_numpy(np.arange(10), block_rows=4, manager=manager)
    assert one[-1] == 9 and one[..., 3] == 3
    assert one[3:3].shape == (0,)
    one[...] = 5
    assert one.to_numpy().tolist() == [5] * 10
