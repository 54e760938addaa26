"""Pinning, const access, budgets, overcommit, ingredients, counters and traces."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from sphooc import ooc

KIB = 1024


def test_pin_write_and_read_back_through_swap(make_manager):
    m = make_manager(16 * KIB, preemptive_fraction=0)
    ptrs = [ooc.ManagedPtr((64, 8), np.float64, manager=m) for _ in range(10)]  # 40 KiB
    for i, p in enumerate(ptrs):
        assert (p.shape, p.dtype, p.nbytes) == ((64, 8), np.float64, 4 * KIB)
        with ooc.adhere_to(p) as a:
            assert (a == 0).all()  # zeros by default
            a[...] = np.arange(512).reshape(64, 8) + i
    s = m.stats()
    assert s["swap_outs"] >= 6 and s["peak_resident_bytes"] <= m.limit
    for i, p in enumerate(ptrs):
        with ooc.adhere_to(p, const=True) as a:
            np.testing.assert_array_equal(a, np.arange(512).reshape(64, 8) + i)


def test_fill_value_and_bad_arguments(make_manager):
    m = make_manager()
    p = ooc.ManagedPtr(5, np.int32, fill=7, manager=m)
    with ooc.adhere_to(p, const=True) as a:
        assert a.tolist() == [7] * 5
    with pytest.raises(TypeError, match="fill"):
        ooc.ManagedPtr(5, np.int32, fill="x", manager=m)
    with pytest.raises(TypeError, match="objects"):
        ooc.ManagedPtr(5, object, manager=m)
    with pytest.raises(ValueError, match="negative"):
        ooc.ManagedPtr((3, -1), manager=m)
    with pytest.raises(ValueError, match="limit"):
        ooc.MemoryManager(0)
    with pytest.raises(ValueError, match="overcommit"):
        ooc.MemoryManager("1MiB", overcommit="maybe")


def test_const_view_is_read_only(make_manager):
    m = make_manager()
    p = ooc.ManagedPtr(8, np.float32, manager=m)
    with ooc.adhere_to(p, const=True) as a:
        assert not a.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1
    with ooc.adhere_to(p) as a:
        assert a.flags.writeable
        a[0] = 1


def test_const_reread_of_swapped_block_writes_nothing_on_eviction(make_manager, wait_until):
    m = make_manager(8 * KIB, preemptive_fraction=0)
    data = ooc.ManagedPtr(4 * KIB, np.uint8, manager=m)
    dummy = [ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(2)]
    with ooc.adhere_to(data) as a:
        a[:] = 42
    for d in dummy:  # push data out to swap
        with ooc.adhere_to(d) as a:
            a[:] = 1
    assert not data.resident
    for rounds in range(3):
        if rounds == 1:  # from now on every block has an unchanged swap copy
            written = m.stats()["bytes_written"]
            dropped = m.stats()["dropped_clean"]
        with ooc.adhere_to(data, const=True) as a:
            assert (a == 42).all()
        for d in dummy:  # evict data again
            with ooc.adhere_to(d, const=True):
                pass
        assert not data.resident
    s = m.stats()
    assert s["bytes_written"] == written  # nothing written: the swap copies were reused
    assert s["dropped_clean"] - dropped == 6
    # A writable pin makes the next eviction write the block again.
    before = m.stats()["bytes_written"]
    with ooc.adhere_to(data) as a:
        a[0] = 0
    for d in dummy:
        with ooc.adhere_to(d, const=True):
            pass
    wait_until(lambda: m.stats()["pending_out_bytes"] == 0, "the write of the evicted block")
    assert m.stats()["bytes_written"] - before == 4 * KIB


def test_load_false_delays_the_swap_in(make_manager):
    m = make_manager(8 * KIB, preemptive_fraction=0)
    p, q, r = (ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(3))
    for x in (p, q, r):
        with ooc.adhere_to(x) as a:
            a[:] = 3
    assert not p.resident
    with ooc.adhere_to(p, load=False) as handle:
        assert not p.resident
        a = handle.get()
        assert p.resident and (a == 3).all()
        assert handle.get() is a


def test_out_of_memory_budget_message(make_manager):
    m = make_manager(8 * KIB)
    p, q, r = (ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(3))
    with ooc.adhere_to(p), ooc.adhere_to(q), pytest.raises(ooc.OutOfMemoryBudget) as info, \
            ooc.adhere_to(r):
        pass
    err = info.value
    assert (err.needed, err.pinned, err.limit) == (4 * KIB, 8 * KIB, 8 * KIB)
    assert "4.0 KiB" in str(err) and "8.0 KiB" in str(err) and "budget" in str(err)
    assert isinstance(err, MemoryError)
    with pytest.raises(ooc.OutOfMemoryBudget, match="shape"):
        ooc.ManagedPtr(9 * KIB, np.uint8, manager=m)
    with pytest.raises(ooc.OutOfMemoryBudget, match="ingredients"), ooc.ingredients(p, q, r):
        pass
    with ooc.adhere_to(r):  # everything was unpinned after the errors
        pass


def test_overcommit_block_waits_for_another_thread(make_manager, wait_until):
    m = make_manager(8 * KIB, overcommit="block")
    p, q, r = (ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(3))
    got = threading.Event()

    def third():
        with ooc.adhere_to(r) as a:
            a[:] = 9
            got.set()

    with ooc.adhere_to(p), ooc.adhere_to(q):
        waits = m.stats()["waits"]
        t = threading.Thread(target=third)
        t.start()
        wait_until(lambda: m.stats()["waits"] > waits, "the third pin to wait for memory")
        assert not got.is_set()  # blocked while p and q are pinned
    assert got.wait(120)
    t.join(120)
    assert not t.is_alive()


def test_ingredients_four_threads_two_blocks_each_three_fit(make_manager):
    m = make_manager(12 * KIB, overcommit="block")
    ptrs = [ooc.ManagedPtr(512, np.int64, manager=m) for _ in range(8)]  # 4 KiB each
    errors: list[BaseException] = []

    def work(k):
        try:
            mine = (ptrs[2 * k], ptrs[2 * k + 1])
            for step in range(20):
                with ooc.ingredients(*mine) as (a, b):
                    a += 1
                    b += 2
                    if step % 5 == 0:
                        time.sleep(0.001)  # hold the pins a while: the others must wait
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not any(t.is_alive() for t in threads), "ingredients deadlocked"
    assert not errors
    for i, p in enumerate(ptrs):
        with ooc.adhere_to(p, const=True) as a:
            assert (a == (20 if i % 2 == 0 else 40)).all()
    assert m.stats()["peak_resident_bytes"] <= m.limit


def test_ingredients_with_duplicates_and_const(make_manager):
    m = make_manager(8 * KIB)
    p = ooc.ManagedPtr(4, manager=m, fill=2.0)
    with ooc.ingredients(p, p, const=True) as (a, b):
        assert a is b and not a.flags.writeable
    with pytest.raises(ValueError, match="at least one"):
        ooc.ingredients()


def test_free_and_collection_release_memory(make_manager):
    m = make_manager(8 * KIB)
    p = ooc.ManagedPtr(4 * KIB, np.uint8, manager=m)
    with ooc.adhere_to(p), pytest.raises(ooc.OOCError, match="pinned"):
        p.free()
    p.free()
    p.free()  # twice is harmless
    with pytest.raises(ooc.OOCError, match="freed"), ooc.adhere_to(p):
        pass
    q = ooc.ManagedPtr(4 * KIB, np.uint8, manager=m)
    with ooc.adhere_to(q):
        pass
    assert m.stats()["resident_bytes"] == 4 * KIB
    del q
    s = m.stats()
    assert s["resident_bytes"] == 0 and s["blocks"] == 0


def test_closed_manager_refuses(make_manager):
    m = make_manager()
    p = ooc.ManagedPtr(4, manager=m)
    m.close()
    with pytest.raises(ooc.OOCError, match="closed"), ooc.adhere_to(p):
        pass
    with pytest.raises(ooc.OOCError, match="closed"):
        ooc.ManagedPtr(4, manager=m)


def test_stats_and_trace(make_manager):
    m = make_manager(8 * KIB)
    ptrs = [ooc.ManagedPtr(2 * KIB, np.uint8, manager=m) for _ in range(8)]
    for _ in range(2):
        for p in ptrs:
            with ooc.adhere_to(p) as a:
                a += 1
    s = m.stats()
    for key in ("resident_bytes", "swapped_bytes", "pending_bytes", "preemptive_bytes",
                "swap_ins", "swap_outs", "preemptive_hits", "decays", "bytes_read",
                "bytes_written", "misses", "hit_ratio", "limit"):
        assert key in s
    assert s["bytes_written"] == 2 * KIB * s["swap_outs"]
    assert s["bytes_read"] == 2 * KIB * s["swap_ins"]
    tr = m.trace()
    n = len(tr["time"])
    assert n >= 2 and np.all(np.diff(tr["time"]) >= 0)
    for key in ("resident_bytes", "swapped_bytes", "pending_bytes", "preemptive_bytes"):
        assert tr[key].shape == (n,)
    assert tr["resident_bytes"].max() <= m.limit
    assert tr["swap_outs"][-1] == s["swap_outs"]
    m.reset_counters()
    assert m.stats()["swap_outs"] == 0


def test_injected_executor_and_clock(make_manager):
    from concurrent.futures import ThreadPoolExecutor

    ticks = iter(range(10**6))
    with ThreadPoolExecutor(1) as pool:
        m = make_manager(8 * KIB, executor=pool, clock=lambda: float(next(ticks)))
        ptrs = [ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(4)]
        for i, p in enumerate(ptrs):
            with ooc.adhere_to(p) as a:
                a[:] = i
        for i, p in enumerate(ptrs):
            with ooc.adhere_to(p, const=True) as a:
                assert (a == i).all()
        tr = m.trace()
        assert np.all(tr["time"] == np.round(tr["time"]))  # our integer clock
        m.close()


def test_write_error_is_reported_and_data_kept(make_manager, wait_until):
    m = make_manager(8 * KIB, preemptive_fraction=0)
    ptrs = [ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(2)]
    for i, p in enumerate(ptrs):
        with ooc.adhere_to(p) as a:
            a[:] = i + 1
    m._get_swap()

    def broken(extents, data):
        raise OSError(5, "simulated I/O error")

    m.swap.write = broken
    extra = ooc.ManagedPtr(4 * KIB, np.uint8, manager=m)
    # The pin evicts a block, whose write fails; the pin (or, had it not waited for
    # the write, the next one) reports the error.
    with pytest.raises(OSError, match="simulated"):
        for _ in range(2):
            with ooc.adhere_to(extra):
                pass
            wait_until(lambda: m.stats()["pending_out_bytes"] == 0, "the failing write")
    del m.swap.write
    for i, p in enumerate(ptrs):
        with ooc.adhere_to(p, const=True) as a:
            assert (a == i + 1).all()


def test_evicted_buffers_are_reused_unless_still_referenced(make_manager):
    import weakref

    from sphooc.ooc._pool import POOL_MIN_BYTES

    size = POOL_MIN_BYTES
    m = make_manager(4 * size, preemptive_fraction=0)
    ptrs = [ooc.ManagedPtr(size, np.uint8, manager=m) for _ in range(8)]
    for i, p in enumerate(ptrs):
        with ooc.adhere_to(p) as a:
            a[:] = i
    for p in ptrs:  # every block gets a swap copy, so evictions below are clean drops
        with ooc.adhere_to(p, const=True):
            pass
    resident = [p for p in ptrs if p.resident]
    first = weakref.ref(resident[0]._b.data.base)
    with ooc.adhere_to(resident[1], const=True) as kept:  # a view kept past its pin
        pass
    kept_value = int(kept[0])
    kept_raw = weakref.ref(kept.base)
    for p in ptrs:
        with ooc.adhere_to(p, const=True) as a:
            assert (a == ptrs.index(p)).all()
    s = m.stats()
    assert s["resident_bytes"] + s["pooled_bytes"] <= m.limit
    held = [p._b.data.base for p in ptrs if p.resident]
    # The first buffer went back to the pool and now holds another block.
    assert first() is not None and any(raw is first() for raw in held)
    # The buffer under the kept view was not reused: the view still shows its block.
    assert (kept == kept_value).all()
    assert kept_raw() is kept.base
    assert not any(raw is kept.base for raw, p in zip(held, [p for p in ptrs if p.resident],
                                                        strict=True) if p is not resident[1])
    small = ooc.ManagedPtr(1000, np.uint8, manager=m)
    with ooc.adhere_to(small) as a:
        # Small blocks are pooled too, in unpadded buffers of their own size.
        assert a.base is not None and a.base.nbytes == 1000


def test_small_block_buffers_are_reused_across_threads(make_manager):
    """Buffers of blocks below the padded size go back to the pool when evicted and
    serve the next load, whichever thread loads it (no new allocation per load)."""
    m = make_manager(8 * 4 * KIB, preemptive_fraction=0, io_threads=2)
    ptrs = [ooc.ManagedPtr(4 * KIB, np.uint8, manager=m) for _ in range(32)]
    for i, p in enumerate(ptrs):
        with ooc.adhere_to(p) as a:
            a[:] = i
    seen = set()
    for _ in range(3):
        for i, p in enumerate(ptrs):
            with ooc.adhere_to(p, const=True) as a:
                assert (a == i).all()
                raw = p._b.data.base
                assert raw is not None and raw.nbytes == 4 * KIB
                seen.add(id(raw))
    s = m.stats()
    assert s["resident_bytes"] + s["pooled_bytes"] <= m.limit
    assert s["record_bytes"] == 32 * 1024
    # Only as many buffers as fit the budget were ever made: none was freed (its id
    # could then come back on another object), the same ones served every load.
    assert len(seen) <= 8
