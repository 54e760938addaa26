"""The memory manager, managed blocks and pinning (Rambrain's managedPtr and adhereTo).

A :class:`ManagedPtr` is one block of bytes shaped as a numpy array. Its data may be in
memory or in swap; :class:`adhere_to` pins it and gives the array, valid only inside the
``with`` block. The :class:`MemoryManager` keeps the bytes in memory under its limit by
swapping out unpinned blocks from the cold end of the cyclic ring, and loads the blocks
predicted to come next ahead of use.

Budget accounting is double-booked (VII-4.4): a block being written stays in
``resident_bytes`` until its write completes and is also counted in
``pending_out_bytes``; a block being read is counted in ``resident_bytes`` (its buffer
exists) and in ``pending_in_bytes``. Buffers of evicted blocks are kept for the next
load (``pooled_bytes``, see :mod:`ooc._pool`); ``resident_bytes + pooled_bytes`` never
exceeds the limit.

Buffers of every size are pooled, small ones too, so the C allocator's per-thread
arenas never hold freed block buffers (see :mod:`ooc._pool`). Outside the limit are the
blocks' records (state, handle, swap extents, views): about 450 bytes per block while
absent and up to about 1 KiB once swapped and pinned read-only, which ``stats()``
reports as ``record_bytes`` (:data:`BLOCK_RECORD_BYTES` per block); they grow with the
number of blocks, not with the budget: 6 % of the array's bytes at 16 KiB blocks, 0.02 %
at the default 4 MiB.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from typing import Any, BinaryIO

import numpy as np

from sphooc.errors import InputError

from ._block import ABSENT, FREED, LOADING, RESIDENT, WRITING, ZEROS, Block, FillOrigin, Origin
from ._errors import BadSourceError, ManagerClosedError, OOCError, OutOfMemoryBudget, SwapFullError
from ._malloc import tune_allocator
from ._pool import BufferPool, is_buffer_of, read_only_view, shaped
from ._shares import BudgetShare, BudgetShares
from ._sizes import parse_size
from ._stats import Counters, TraceRecorder
from .prefetch import CyclicStrategy, IOPool, PreemptiveBudget
from .swap import FileSwap, SwapPolicy

BLOCK_RECORD_BYTES = 1024
"""A bound of the memory of one block's record, in bytes: what tracemalloc measures for a
block of an :class:`ooc.ManagedArray` is about 450 bytes absent and 700 to 1000 bytes once
it has swap extents and a read-only view."""

__all__ = ["MemoryManager"]

_AHEAD_WALK = 64  # how far past the active block the prefetcher looks for absent blocks
_SMALL_COPY = 256 << 10  # new blocks up to this size are copied in under the lock
_WAIT_S = 0.5  # waits re-check their condition at least this often (no lost wake-ups)


class MemoryManager:
    """Keeps managed blocks within a memory budget, swapping the excess to disk.

    Parameters
    ----------
    limit : int or str
        Memory budget for block data, bytes or a size string (``"2GiB"``).
    swap_dir : str, optional
        Directory in which the private swap directory is made (default: system temp).
    swap_limit : int or str, optional
        Hard cap of the swap size; default the free disk space.
    preemptive_fraction : float
        Share of ``limit`` that blocks loaded ahead of use may hold (VII-4.2).
    io_threads : int
        Threads of the asynchronous I/O pool.
    swap_policy : {"fail", "extend"} or callable
        What to do when the swap is full (see :class:`ooc.swap.FileSwap`).
    overcommit : {"raise", "block"}
        When a pin cannot get memory because everything else is pinned: raise
        :class:`ooc.OutOfMemoryBudget`, or wait until another thread unpins. As in
        Rambrain, waiting threads that each hold part of what they need can deadlock;
        take several blocks at once with :class:`ooc.ingredients`, and a thread must
        never need more than the limit itself (it would wait forever).
    swap_size : int or str, optional
        Initial swap capacity; default ``swap_limit`` or the free disk space.
    clock : callable, optional
        Time source of :meth:`trace`, in seconds.
    executor : object, optional
        Anything with ``submit(fn)`` that runs ``fn`` in another thread; default an
        :class:`ooc.prefetch.IOPool` of ``io_threads`` threads.
    trace : bool
        Record the time series returned by :meth:`trace`.
    swap : FileSwap, optional
        Swap storage to use instead of a new :class:`ooc.swap.FileSwap` (for instance a
        subclass that injects latency in benchmarks); closed with the manager.
    direct_io : bool
        Move blocks of 128 KiB and more between memory and swap with direct I/O where
        the file system supports it (no copy through the page cache, which leaves the
        CPU to the computation); ``False`` sends all swap I/O through the page cache.
    """

    def __init__(self, limit: int | str, swap_dir: str | None = None,
                 swap_limit: int | str | None = None, preemptive_fraction: float = 0.1,
                 io_threads: int = 2, swap_policy: SwapPolicy = "fail",
                 overcommit: str = "raise", *, swap_size: int | str | None = None,
                 clock: Callable[[], float] = time.perf_counter, executor: Any = None,
                 trace: bool = True, swap: FileSwap | None = None,
                 direct_io: bool = True) -> None:
        self.limit = parse_size(limit, "limit")
        if self.limit <= 0:
            raise InputError("limit must be > 0 bytes")
        if overcommit not in ("raise", "block"):
            raise InputError(f'overcommit must be "raise" or "block", got {overcommit!r}')
        if not (swap_policy in ("fail", "extend") or callable(swap_policy)):
            raise InputError(
                f'swap_policy must be "fail", "extend" or a callable, got {swap_policy!r}')
        if swap_dir is not None and not os.path.isdir(swap_dir):
            raise FileNotFoundError(f"swap_dir {swap_dir!r} is not a directory")
        self.overcommit = overcommit
        # Keep the process's memory as honest as the budget: large freed buffers go back
        # to the system instead of piling up in the C allocator's heaps.
        tune_allocator()
        self._swap_args = (
            swap_dir,
            None if swap_limit is None else parse_size(swap_limit, "swap_limit"),
            None if swap_size is None else parse_size(swap_size, "swap_size"),
            swap_policy,
            bool(direct_io),
        )
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        #: Taken by :class:`ooc.ingredients` around its pins, so that two lists of
        #: blocks are never pinned interleaved (no deadlock between them).
        self.ingredients_lock = threading.Lock()
        self._ring = CyclicStrategy()
        self._pre = PreemptiveBudget(self.limit, preemptive_fraction)
        self._preemptive: dict[Block, None] = {}  # load order: oldest first
        self._c = Counters()
        self._clock = clock
        self._trace = TraceRecorder(clock) if trace else None
        self._io = executor if executor is not None else IOPool(io_threads)
        self._own_io = executor is None
        self._swap: FileSwap | None = swap
        if swap is not None:
            swap._reclaim = self._reclaim
        self._waiters = 0
        self._reserving = 0  # bytes that pins wait for
        self._pool = BufferPool()  # evicted block buffers, counted in pooled_bytes
        self._graveyard: deque[Block] = deque()  # blocks whose handle was collected
        self._io_error: BaseException | None = None
        self._shares = BudgetShares(self.limit)
        self.closed = False

    # -- public ------------------------------------------------------------------------------
    @property
    def preemptive_fraction(self) -> float:
        """Share of the budget that blocks loaded ahead of use may hold (0 switches
        preemptive loading off). Settable; blocks already loaded ahead stay resident."""
        return self._pre.fraction

    @preemptive_fraction.setter
    def preemptive_fraction(self, fraction: float) -> None:
        budget = PreemptiveBudget(self.limit, fraction)  # validates before any change
        with self._lock:
            budget.hits_since_miss = self._pre.hits_since_miss
            budget.following = self._pre.following
            self._pre = budget

    @property
    def direct_io(self) -> bool:
        """Whether large blocks move to and from swap with direct I/O (False until the
        swap file exists, and where the file system refuses direct I/O)."""
        return self._swap is not None and self._swap.direct_io

    def share(self, name: str, fraction: float) -> BudgetShare:
        """Claim a named share of the budget, to size a client's data by.

        Clients that size what they keep from the limit (the gridder's in-core grid
        and slabs, its bucket tails, a snapshot's field blocks) ask for their share
        here instead of taking a fraction of :attr:`limit` on their own: the shares
        held at one time add up to at most the limit, and :meth:`stats` lists them.
        Holders of one name share one entry until the last releases it.

        Parameters
        ----------
        name : str
            Who holds the share, e.g. ``"mapper.grid"``.
        fraction : float
            Fraction of the limit, in (0, 1].

        Returns
        -------
        BudgetShare
            ``.nbytes`` (``int(fraction * limit)``) and ``.release()``; a context
            manager that releases on exit.

        Raises
        ------
        sphooc.errors.InputError
            When the shares held would exceed the limit, or ``name`` is held with
            another fraction.
        """
        return self._shares.acquire(name, fraction)

    def submit_io(self, job: Callable[[], None]) -> None:
        """Run ``job`` on the manager's I/O threads (reads ahead of :func:`ooc.scan.scan`).

        Parameters
        ----------
        job : callable
            Called with no arguments in an I/O thread; it must catch its own errors.
        """
        self._io.submit(job)

    def count_source_read(self, nbytes: int, reads: int = 1) -> None:
        """Count bytes read from sources outside blocks (``source_bytes_read`` in stats).

        Parameters
        ----------
        nbytes : int
            Bytes read.
        reads : int
            Reads they took (``source_reads``).
        """
        with self._lock:
            self._c.source_reads += int(reads)
            self._c.source_bytes_read += int(nbytes)

    def stats(self) -> dict[str, Any]:
        """Counters of this manager.

        Returns
        -------
        dict
            Bytes: ``resident_bytes`` (block buffers in use), ``pooled_bytes`` (buffers of
            evicted blocks kept for reuse), ``peak_resident_bytes`` (peak of the two
            together, the block buffers the manager held), ``record_bytes`` (a bound
            of the blocks' records, :data:`BLOCK_RECORD_BYTES` each, outside the limit),
            ``pinned_bytes``, ``swapped_bytes`` (stored in swap), ``pending_bytes``
            (``pending_in_bytes`` being read + ``pending_out_bytes`` being written),
            ``preemptive_bytes`` (loaded ahead and not used yet), ``bytes_read`` /
            ``bytes_written`` (swap I/O), ``source_bytes_read``; events: ``swap_ins``,
            ``swap_outs``, ``source_reads``, ``misses`` (demand loads),
            ``preemptive_loads``, ``preemptive_hits``, ``preemptive_waits`` (hits on a
            block still loading), ``decays`` (preemptive blocks decayed),
            ``dropped_clean`` (evictions without a write), ``const_copies_dropped``,
            ``materialized`` (blocks filled or copied in without I/O), ``waits``; seconds:
            ``wait_seconds`` (threads blocked on I/O or memory), ``demand_load_seconds``
            (reads done by pinning threads themselves); and ``limit``,
            ``preemptive_limit``, ``hit_ratio`` (preemptive hits over hits plus misses),
            ``blocks``, ``swap_capacity``, ``swap_free_bytes``, ``swap_dir``; ``shares``:
            the budget shares held now (:meth:`share`), bytes by name.
        """
        with self._lock:
            self._reap()
            out: dict[str, Any] = self._c.as_dict()
            out["pinned_bytes"] = self._pinned_bytes()
            out["record_bytes"] = self._c.blocks * BLOCK_RECORD_BYTES
        out["pending_bytes"] = out["pending_in_bytes"] + out["pending_out_bytes"]
        out["limit"] = self.limit
        out["preemptive_limit"] = self._pre.limit
        tries = out["preemptive_hits"] + out["misses"]
        out["hit_ratio"] = out["preemptive_hits"] / tries if tries else 0.0
        swap = self._swap
        out["swap_capacity"] = swap.capacity if swap else 0
        out["swap_free_bytes"] = swap.free_bytes if swap else 0
        out["swap_dir"] = swap.directory if swap else None
        out["shares"] = self._shares.as_dict()
        return out

    def trace(self) -> dict[str, np.ndarray]:
        """Time series of the counters, one sample per swap event (see Rambrain's VII.5).

        Returns
        -------
        dict of numpy.ndarray
            ``time`` (seconds since the manager was made), ``resident_bytes``,
            ``swapped_bytes``, ``pending_bytes``, ``pending_in_bytes``,
            ``pending_out_bytes``, ``preemptive_bytes``, ``swap_ins``, ``swap_outs``,
            ``bytes_read``, ``bytes_written``; all 1-D of equal length.
        """
        with self._lock:
            if self._trace is None:
                raise OOCError("this manager was made with trace=False")
            self._trace.record(self._c, force=True)
            return self._trace.arrays()

    def reset_counters(self) -> None:
        """Zero the event counters (not the byte levels), e.g. between benchmark phases."""
        with self._lock:
            c = self._c
            for name in ("swap_ins", "swap_outs", "source_reads", "preemptive_loads",
                         "preemptive_hits", "preemptive_waits", "misses", "decays",
                         "decayed_bytes", "dropped_clean", "const_copies_dropped",
                         "bytes_read", "bytes_written", "source_bytes_read", "waits",
                         "materialized", "wait_seconds", "demand_load_seconds"):
                setattr(c, name, type(getattr(c, name))())
            c.peak_resident_bytes = c.resident_bytes

    def close(self) -> None:
        """Wait for pending I/O, drop every block and remove the swap files."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            while self._c.pending_in_bytes or self._c.pending_out_bytes:
                self._wait()
            for b in list(self._ring):
                b.data = b.ro = None
                b.state = FREED
            self._pool.clear()
            self._c.resident_bytes = self._c.swapped_bytes = self._c.preemptive_bytes = 0
            self._c.pooled_bytes = 0
            self._preemptive.clear()
            self._cond.notify_all()
        if self._swap is not None:
            self._swap.close()
        if self._own_io:
            self._io.shutdown()

    def __enter__(self) -> MemoryManager:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        c = self._c
        return (f"MemoryManager(limit={self.limit}, resident={c.resident_bytes}, "
                f"swapped={c.swapped_bytes}, blocks={c.blocks})")

    @property
    def swap(self) -> FileSwap | None:
        """The swap storage, made on the first swap-out (None before)."""
        return self._swap

    def scratch_file(self) -> BinaryIO:
        """A private scratch file in this manager's swap directory, already unlinked.

        For out-of-core data that lives outside managed blocks (records sorted into
        buckets, ...): the file is created 0600 in the private swap directory and its
        name removed at once, so only the returned handle reaches it and its space is
        freed when the handle is closed or the process ends, even by SIGKILL.

        Returns
        -------
        BinaryIO
            A buffered binary file open for reading and writing, at offset 0.
        """
        with self._lock:
            directory = self._get_swap().directory
        path = os.path.join(directory, f"scratch.{uuid.uuid4().hex}")
        descriptor = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.unlink(path)
        except BaseException:
            os.close(descriptor)
            raise
        return os.fdopen(descriptor, "w+b")

    # -- the block interface of the handles ---------------------------------------------
    # ManagedPtr, adhere_to, ingredients and ManagedArray (ooc._handles, ooc.array) work
    # on blocks through these methods only; they are not meant for user code.

    def new_block(self, shape: tuple[int, ...], dtype: np.dtype, origin: Origin,
                  okey: Any = None) -> Block:
        """A new absent block whose content comes from ``origin`` (key ``okey``)."""
        b = Block(shape, dtype, origin, okey)
        if b.nbytes > self.limit:
            raise OutOfMemoryBudget(b.nbytes, 0, self.limit, f"a block of shape {shape}")
        with self._lock:
            if self.closed:
                raise ManagerClosedError("the memory manager is closed")
            if self._graveyard:
                self._reap()
            self._ring.add_absent(b)
            self._c.blocks += 1
        return b

    def new_resident_block(self, array: np.ndarray) -> Block:
        """A new block whose content is a copy of ``array``; the copy runs unlocked."""
        b = Block(array.shape, array.dtype, None)
        n = b.nbytes
        if n > self.limit:
            raise OutOfMemoryBudget(n, 0, self.limit, f"a block of shape {array.shape}")
        lock = self._lock
        with lock:
            if self.closed:
                raise ManagerClosedError("the memory manager is closed")
            raw = self._reserve(n)
            if n <= _SMALL_COPY:  # copying is cheaper than taking the lock twice more
                try:
                    data = shaped(raw, n, b.shape, b.dtype)
                    data[...] = array
                except BaseException:
                    self._unreserve(n, raw)
                    raise
                self._finish_resident(b, data)
                return b
        try:
            data = shaped(raw, n, b.shape, b.dtype)
            data[...] = array
        except BaseException:
            with lock:
                self._unreserve(n, raw)
            raise
        with lock:
            self._finish_resident(b, data)
        return b

    def _finish_resident(self, b: Block, data: np.ndarray) -> None:
        b.data = data
        b.state = RESIDENT
        b.dirty = True
        self._ring.add_resident(b)
        c = self._c
        c.blocks += 1
        c.materialized += 1

    def adopt_block(self, b: Block, array: np.ndarray) -> None:
        """Give a new block a copy of ``array`` as its resident content."""
        with self._lock:
            raw = self._reserve(b.nbytes)
            try:
                data = shaped(raw, b.nbytes, b.shape, b.dtype)
                data[...] = array
            except BaseException:
                self._unreserve(b.nbytes, raw)
                raise
            b.data = data
            b.state = RESIDENT
            b.dirty = True
            b.origin = None
            self._ring.access(b)
            self._c.materialized += 1

    def free_block(self, b: Block) -> None:
        """Free a block now (it must not be pinned)."""
        with self._lock:
            self._free(b)

    def bury_block(self, b: Block) -> None:
        """Free a block whose handle was collected, at the next occasion.

        Takes no lock: a garbage collection may run while this thread holds it.
        """
        self._graveyard.append(b)

    def set_readahead(self, b: Block, value: bool) -> None:
        """Let the manager load ``b`` ahead of use (True) or only on demand (False)."""
        with self._lock:
            b.ahead = bool(value)

    def pin_block(self, b: Block, const: bool, discard: bool = False) -> np.ndarray:
        """Pin ``b`` and return its array; :meth:`unpin_block` undoes it.

        The one pin path of every handle. With ``discard`` the caller overwrites the
        whole block: an absent block gets an uninitialised buffer instead of being read.
        """
        # The one fast path: a resident block that is already the ring's active block
        # (``hot``) only counts the pin. acquire/release rather than ``with``: measurably
        # cheaper, and nothing between them can raise. Everything else (a ring move,
        # the first read-only view, a load) goes through the slow path.
        lock = self._lock
        lock.acquire()
        if b.state == RESIDENT and b.hot:
            a = b.ro if const else b.data
            if a is not None:
                me = threading.get_ident()
                b.pinner = me if not b.pins or b.pinner == me else 0
                b.pins += 1
                if not const:
                    b.dirty = True
                lock.release()
                return a
        lock.release()
        return self._pin_slow(b, const, discard)

    def unpin_block(self, b: Block) -> None:
        """Release one pin of ``b``, waking threads that wait for memory."""
        lock = self._lock
        lock.acquire()
        b.pins -= 1
        if not b.pins and self._waiters:
            self._cond.notify_all()
        lock.release()

    def _free(self, b: Block, wait: bool = True) -> bool:
        """Forget a block (lock held by caller). Returns False if it must be retried later."""
        while b.state in (LOADING, WRITING):
            if not wait:
                return False
            self._wait()
        if b.state == FREED:
            return True
        if b.pins:
            if not wait:
                return False
            raise OOCError("cannot free a block while it is pinned")
        c = self._c
        if b.state == RESIDENT:
            self._release_data(b)
        if b.preemptive:
            self._unmark_preemptive(b)
        if b.extents is not None:
            self._swap.release(b.extents)  # type: ignore[union-attr]
            c.swapped_bytes -= b.nbytes
            b.extents = None
        self._ring.remove(b)
        b.data = b.ro = None
        b.origin = None
        b.state = FREED
        c.blocks -= 1
        if self._waiters:
            self._cond.notify_all()
        return True

    def _reap(self) -> None:
        """Free blocks whose handles were garbage collected (lock held)."""
        grave = self._graveyard
        for _ in range(len(grave)):
            b = grave.popleft()
            if not self._free(b, wait=False):
                grave.append(b)

    def _pinned_bytes(self) -> int:
        return sum(b.nbytes for b in self._ring if b.pins)

    def _only_this_thread_can_unpin(self) -> bool:
        """Whether every pinned block is pinned by the calling thread alone (lock held).

        Then waiting (``overcommit="block"``) would never end: the thread would wait for
        itself. Blocks pinned by several threads count as another's, so this never
        raises where another thread could still unpin.
        """
        me = threading.get_ident()
        return all(b.pinner == me for b in self._ring if b.pins)

    # -- pinning -----------------------------------------------------------------------------
    def _touch(self, b: Block) -> None:
        """Register an access to a resident block (lock held)."""
        if b.preemptive:
            self._unmark_preemptive(b)
            self._c.preemptive_hits += 1
            follow = self._pre.on_hit()
            self._ring.access(b)
            if follow:
                self._pump()
        else:
            self._ring.access(b)

    def _pin_slow(self, b: Block, const: bool, discard: bool = False) -> np.ndarray:
        c = self._c
        counted = follow = False
        with self._lock:
            while True:
                st = b.state
                if self.closed:
                    raise ManagerClosedError("the memory manager is closed")
                if st == RESIDENT:
                    return self._pin_resident(b, const)
                if st == FREED:
                    raise OOCError("the block was freed")
                if st != ABSENT:  # LOADING or WRITING: wait for the I/O to finish
                    if st == LOADING and b.preemptive and not counted:
                        c.preemptive_waits += 1
                        counted = True
                    self._wait()
                    continue
                n = b.nbytes
                if discard or not _stored(b):
                    # Never written and no source, or about to be overwritten: materialise
                    # the fill (or an empty buffer) here, without I/O.
                    self._ring.access(b)
                    raw = self._reserve(n)
                    if b.state != ABSENT:
                        self._unreserve(n, raw)
                        continue
                    try:
                        data = shaped(raw, n, b.shape, b.dtype)
                        if not discard:
                            data = (b.origin or ZEROS).load(b.okey, b.shape, b.dtype, data)
                    except BaseException:
                        self._unreserve(n, raw)
                        raise
                    b.data = data
                    b.ro = None
                    b.state = RESIDENT
                    c.materialized += 1
                    return self._pin_resident(b, const)
                if not counted:
                    counted = True
                    c.misses += 1
                    if b.ahead:
                        in_order = b is self._ring.active.next
                        follow = in_order
                        decay = self._pre.on_miss(self.limit, c.swapped_bytes,
                                                  c.preemptive_bytes, n, in_order)
                        if decay:
                            self._decay(decay)
                    self._ring.access(b)
                raw = self._reserve(n)
                if b.state != ABSENT:  # someone else started loading it while we waited
                    self._unreserve(n, raw)
                    continue
                if not b.seg:
                    self._ring.access(b)
                b.state = LOADING
                c.pending_in_bytes += n
                if follow:
                    # The stream follows the ring: load the blocks predicted next while
                    # we read. After a jump the prediction has just failed; loading
                    # ahead of it would mostly read blocks that random access never uses.
                    self._pump()
                break
        t0 = self._clock()
        try:
            data = self._load(b, raw)
        except BaseException:
            with self._lock:
                c.pending_in_bytes -= n
                self._unreserve(n, raw)
                b.state = ABSENT
                self._ring.leave_segment(b)
                self._cond.notify_all()
            raise
        with self._lock:
            c.demand_load_seconds += self._clock() - t0
            c.pending_in_bytes -= n
            b.data = data
            b.ro = None
            b.state = RESIDENT
            self._record()
            self._cond.notify_all()
            return self._pin_resident(b, const)

    def _pin_resident(self, b: Block, const: bool) -> np.ndarray:
        """Pin a resident block (lock held): the pin of :meth:`pin_block`."""
        me = threading.get_ident()
        b.pinner = me if not b.pins or b.pinner == me else 0
        b.pins += 1
        if not b.hot or b.preemptive:  # ``hot``: the ring's active block
            self._touch(b)
        if const:
            if b.ro is None:
                b.ro = read_only_view(b.data)  # type: ignore[arg-type]
            return b.ro
        b.dirty = True
        return b.data  # type: ignore[return-value]

    def _load(self, b: Block, raw: np.ndarray | None) -> np.ndarray:
        """Read a block's content into ``raw`` or a new buffer (no lock; b is LOADING)."""
        out = shaped(raw, b.nbytes, b.shape, b.dtype)
        if b.extents is not None:
            self._swap.read(b.extents, out)  # type: ignore[union-attr]
            with self._lock:
                self._c.swap_ins += 1
                self._c.bytes_read += b.nbytes
            return out
        origin = b.origin if b.origin is not None else ZEROS
        out = origin.load(b.okey, b.shape, b.dtype, out)
        if out.shape != b.shape or out.dtype != b.dtype or not out.flags.c_contiguous:
            raise BadSourceError(
                f"the source of a block gave shape {out.shape}, dtype {out.dtype}; "
                f"expected C-contiguous {b.shape}, {b.dtype}"
            )
        if not isinstance(origin, FillOrigin):
            with self._lock:
                self._c.source_reads += 1
                self._c.source_bytes_read += b.nbytes
        return out

    # -- memory ------------------------------------------------------------------------------
    def _wait(self) -> None:
        self._waiters += 1
        self._c.waits += 1
        t0 = self._clock()
        try:
            self._cond.wait(_WAIT_S)
        finally:
            self._waiters -= 1
            self._c.wait_seconds += self._clock() - t0

    def _unreserve(self, n: int, raw: np.ndarray | None = None) -> None:
        c = self._c
        c.resident_bytes -= n
        if is_buffer_of(raw, n):
            self._pool.put(raw, n)
            c.pooled_bytes += n
        if self._waiters:
            self._cond.notify_all()

    def _book(self, n: int) -> np.ndarray | None:
        """Book ``n`` bytes that fit (``resident + n <= limit``): a pooled buffer of that
        size if there is one (returned), else room made by releasing pooled buffers."""
        c = self._c
        raw = self._pool.take(n)
        if raw is not None:
            c.pooled_bytes -= n
        else:
            over = c.resident_bytes + c.pooled_bytes + n - self.limit
            if over > 0:
                c.pooled_bytes -= self._pool.drop(over)
        c.resident_bytes += n
        held = c.resident_bytes + c.pooled_bytes
        if held > c.peak_resident_bytes:
            c.peak_resident_bytes = held
        return raw

    def _release_data(self, b: Block) -> None:
        """Take a block's buffer out of use; keep it for reuse unless something else
        still refers to it (a view the user kept beyond its pin)."""
        data = b.data
        b.data = b.ro = None
        c = self._c
        c.resident_bytes -= b.nbytes
        raw = data.base if data is not None else None
        # References: ``data`` here and the argument; ``raw`` here, data.base, argument.
        if is_buffer_of(raw, b.nbytes) and sys.getrefcount(data) == 2 \
                and sys.getrefcount(raw) == 3:
            del data
            self._pool.put(raw, b.nbytes)
            c.pooled_bytes += b.nbytes

    def _reserve(self, n: int) -> np.ndarray | None:
        """Book ``n`` bytes of memory, evicting and waiting as needed (lock held).

        Returns a pooled buffer of ``n`` bytes to load into, or None (allocate one).
        """
        c = self._c
        limit = self.limit
        while True:
            if self._graveyard:
                self._reap()
            if self._io_error is not None:
                error, self._io_error = self._io_error, None
                raise error
            if c.resident_bytes + n <= limit:
                return self._book(n)
            need = c.resident_bytes + n - limit - c.pending_out_bytes
            if need > 0:
                self._evict(need, preemptive_too=True)
                if c.resident_bytes + n <= limit:
                    continue
                need = c.resident_bytes + n - limit - c.pending_out_bytes
            if not (need <= 0 or c.pending_in_bytes):
                if self.overcommit == "raise":
                    raise OutOfMemoryBudget(n, self._pinned_bytes(), limit)
                if self._only_this_thread_can_unpin():
                    raise OutOfMemoryBudget(
                        n, self._pinned_bytes(), limit,
                        "a pin by the thread that itself holds every pinned block (waiting "
                        'with overcommit="block" would never end)',
                    )
            # Writes in flight will free enough, loads in flight may become evictable,
            # or (overcommit="block") another thread unpins. Meanwhile memory freed goes
            # to this request, not to loads ahead of use.
            self._reserving += n
            try:
                self._wait()
            finally:
                self._reserving -= n

    def _evict(self, need: int, preemptive_too: bool) -> int:
        """Start swapping out unpinned blocks from the cold end (lock held)."""
        freed = 0
        for b in self._ring.cold():
            if freed >= need:
                return freed
            if b.state == RESIDENT and not b.pins:
                freed += self._swap_out(b)
        if preemptive_too:
            for b in list(self._preemptive):
                if freed >= need:
                    break
                if b.state == RESIDENT and not b.pins:
                    self._c.decays += 1
                    self._c.decayed_bytes += b.nbytes
                    freed += self._swap_out(b)
        return freed

    def _swap_out(self, b: Block) -> int:
        """Drop a clean block or start writing a dirty one; returns the bytes leaving."""
        c = self._c
        n = b.nbytes
        clean = not b.dirty and (b.extents is not None or b.origin is not None)
        if not clean and b.extents is None:
            b.extents = self._get_swap().allocate(n)  # may raise SwapFullError
            c.swapped_bytes += n
        self._ring.leave_segment(b)
        if b.preemptive:
            self._unmark_preemptive(b)
        if clean:
            self._release_data(b)
            b.state = ABSENT
            c.dropped_clean += 1
            if self._waiters:
                self._cond.notify_all()
            return n
        b.state = WRITING
        c.pending_out_bytes += n
        self._io.submit(lambda b=b: self._write_job(b))
        return n

    def _write_job(self, b: Block) -> None:
        # The buffer is reached through b only, so that it can be reused afterwards.
        try:
            self._swap.write(b.extents, b.data)  # type: ignore[union-attr, arg-type]
            error = None
        except BaseException as exc:  # reported to the next request for memory
            error = exc
        with self._lock:
            c = self._c
            c.pending_out_bytes -= b.nbytes
            if error is None:
                self._release_data(b)
                b.state = ABSENT
                b.dirty = False
                b.origin = None  # the swap copy is the content now
                c.swap_outs += 1
                c.bytes_written += b.nbytes
            else:
                b.state = RESIDENT
                self._ring.access(b)
                self._io_error = error
            self._record()
            self._cond.notify_all()
            if error is None and self._pre.following:
                self._pump()

    def _get_swap(self) -> FileSwap:
        if self._swap is None:
            d, limit, size, policy, direct = self._swap_args
            self._swap = FileSwap(d, limit, size, policy, reclaim=self._reclaim,
                                  direct_io=direct)
        return self._swap

    def _reclaim(self, nbytes: int) -> int:
        """Drop swap copies of resident blocks to make swap room (lock held)."""
        freed = 0
        for b in self._ring:
            if freed >= nbytes:
                break
            if b.state == RESIDENT and b.extents is not None:
                self._swap.release(b.extents)  # type: ignore[union-attr]
                b.extents = None
                b.dirty = True  # memory holds the only copy now
                self._c.swapped_bytes -= b.nbytes
                self._c.const_copies_dropped += 1
                freed += b.nbytes
        return freed

    # -- preemptive loading --------------------------------------------------------------
    def _unmark_preemptive(self, b: Block) -> None:
        b.preemptive = False
        del self._preemptive[b]
        self._c.preemptive_bytes -= b.nbytes

    def _decay(self, nbytes: int) -> None:
        """Swap out preemptive blocks, stalest first, until ``nbytes`` have gone."""
        gone = 0
        for b in list(self._preemptive):
            if gone >= nbytes:
                break
            self._c.decays += 1
            self._c.decayed_bytes += b.nbytes
            if b.state == RESIDENT:
                gone += self._swap_out(b)
            else:  # still loading: dropped when its read completes
                self._unmark_preemptive(b)
                gone += b.nbytes
        self._record()

    def _pump(self) -> None:
        """Load absent blocks predicted next, within the preemptive budget (lock held)."""
        pre = self._pre
        if pre.limit <= 0 or self.closed:
            return
        c = self._c
        for b in self._ring.ahead(_AHEAD_WALK):
            if b.state != ABSENT or not b.ahead or not _stored(b):
                continue
            n = b.nbytes
            if not pre.room(c.preemptive_bytes, n):
                return
            # Memory that pins are waiting for is theirs, not for loads ahead of use.
            want = n + self._reserving
            if c.resident_bytes + want > self.limit:
                need = c.resident_bytes + want - self.limit - c.pending_out_bytes
                if need > 0:
                    try:
                        self._evict(need, preemptive_too=False)
                    except SwapFullError:
                        return
                if c.resident_bytes + want > self.limit:
                    return  # a write completion will pump again
            raw = self._book(n)
            b.state = LOADING
            b.preemptive = True
            self._preemptive[b] = None
            c.preemptive_bytes += n
            c.pending_in_bytes += n
            c.preemptive_loads += 1
            self._io.submit(lambda b=b, raw=raw: self._preload_job(b, raw))

    def _preload_job(self, b: Block, raw: np.ndarray | None) -> None:
        data = None
        try:
            data = self._load(b, raw)
            error = False
        except BaseException:  # the demand load will meet and raise the same error
            error = True
        with self._lock:
            c = self._c
            c.pending_in_bytes -= b.nbytes
            if error or self.closed or not b.preemptive:  # failed, closed or decayed
                b.state = ABSENT if not self.closed else FREED
                if b.preemptive:
                    self._unmark_preemptive(b)
                if not self.closed:
                    self._unreserve(b.nbytes, data.base if data is not None else raw)
            else:
                b.data = data
                b.ro = None
                b.state = RESIDENT
            self._record()
            self._cond.notify_all()

    def _record(self) -> None:
        if self._trace is not None:
            self._trace.record(self._c)


def _stored(b: Block) -> bool:
    """Whether loading ``b`` means I/O (a swap copy or a source), not just a fill."""
    return b.extents is not None or (b.origin is not None
                                     and not isinstance(b.origin, FillOrigin))
