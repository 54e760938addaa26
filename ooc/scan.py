"""One-pass column scans: rows of several sources read ahead of use, then let go.

A scan (a map, a selection, a sum) reads every row once and never comes back. Read as
:class:`ooc.ManagedArray` blocks, the used blocks stay resident until the budget is
full and must be evicted for every new one, and blocks of several columns interleave
in the cyclic ring; :func:`scan` skips both: it reads each chunk of rows of all the
columns straight into a few budgeted buffers (blocks pinned for the purpose, recycled
through the manager's buffer pool), on the manager's I/O threads while the caller
works on the chunk before, and gives each buffer back as soon as the caller moves on.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from sphooc.errors import InputError

from ._handles import ManagedPtr
from .config import get_manager
from .managed import MemoryManager

__all__ = ["read_rows_into", "scan", "scan_chunk_rows"]

#: Named share of the budget that sizes the chunks in flight of a scan.
SCAN_SHARE = ("ooc.scan", 1.0 / 16.0)
#: Chunks beyond this many bytes (all columns) gain nothing: reads reach disk speed
#: from 4 MiB per column, and larger chunks only cost memory.
MAX_CHUNK_BYTES = 64 << 20


def _row_bytes(source: Any) -> int:
    return max(1, int(np.prod(source.shape[1:], dtype=np.int64)) * np.dtype(source.dtype).itemsize)


def scan_chunk_rows(sources: Sequence[Any], budget: int, depth: int = 2) -> int:
    """Rows per chunk of a :func:`scan`: ``depth`` chunks of all columns within ``budget``.

    Parameters
    ----------
    sources : sequence
        The columns (``.shape``, ``.dtype``).
    budget : int
        Bytes that the chunks in flight may take together.
    depth : int
        Chunks in flight (the one in use and those read ahead); one more is held
        until the caller has moved past it.

    Returns
    -------
    int
        At least 1; chunks of at most :data:`MAX_CHUNK_BYTES`.
    """
    row_bytes = sum(_row_bytes(s) for s in sources)
    # The chunks in flight and the one the caller may still hold (see _scan).
    per_chunk = min(MAX_CHUNK_BYTES, int(budget) // (max(1, depth) + 1))
    return max(1, per_chunk // max(1, row_bytes))


def read_rows_into(source: Any, start: int, stop: int, out: np.ndarray) -> None:
    """Fill ``out`` with rows ``[start, stop)`` of ``source``.

    Sources with a ``read_into(start, stop, out)`` method fill the buffer themselves
    (file sources read straight into it); others are sliced and copied.

    Raises
    ------
    ooc.BadSourceError
        When the source returns rows of another shape.
    """
    if hasattr(source, "read_into"):
        source.read_into(start, stop, out)
        return
    rows = np.asarray(source[start:stop])
    if rows.shape != out.shape:
        from ._errors import BadSourceError

        name = getattr(source, "name", None) or type(source).__name__
        raise BadSourceError(f"source {name!r} gave shape {rows.shape} for rows "
                             f"{start}:{stop}; expected {out.shape}")
    out[...] = rows


class _Chunk:
    """Rows ``[start, stop)`` of every column: pinned buffers and the read filling them."""

    __slots__ = ("arrays", "done", "error", "handles", "start", "stop")

    def __init__(self, start: int, stop: int) -> None:
        self.start = start
        self.stop = stop
        self.handles: list[ManagedPtr] = []
        self.arrays: list[np.ndarray] = []
        self.done = threading.Event()
        self.error: BaseException | None = None


def scan(
    sources: Sequence[Any],
    *,
    start: int = 0,
    stop: int | None = None,
    chunk_rows: int | None = None,
    manager: MemoryManager | None = None,
    depth: int = 2,
) -> Iterator[tuple[int, int, list[np.ndarray]]]:
    """Read rows of several equally long sources chunk by chunk, ahead of use, once.

    While the caller works on one chunk, the manager's I/O threads read the next
    ``depth - 1``. Every buffer is a block of ``manager`` (so the scan counts in its
    budget, and evicts other blocks to make room), taken from and given back to its
    buffer pool: a scan keeps only its chunks in flight resident, whatever the length.

    Parameters
    ----------
    sources : sequence
        Row sources (``.shape``, ``.dtype``, ``source[a:b]`` or ``read_into(a, b,
        out)``) with the same number of rows; :meth:`ooc.ManagedArray.from_source`
        takes the same objects.
    start, stop : int
        The rows to scan (default all).
    chunk_rows : int, optional
        Rows per chunk; by default :func:`scan_chunk_rows` within the ``"ooc.scan"``
        share of the budget (1/16, at most 64 MiB a chunk).
    manager : MemoryManager, optional
        The budget; :func:`ooc.get_manager` when omitted.
    depth : int
        Chunks in flight, the one in use included (>= 1; 1 reads without overlap).

    Yields
    ------
    (int, int, list of numpy.ndarray)
        ``start, stop`` and one array per source (rows ``start:stop``, native byte
        order), the caller's to read or change until the generator advances or is
        closed (its buffer is then reused: copy what must be kept).

    Raises
    ------
    sphooc.errors.InputError
        When the sources differ in length, or ``start``/``stop``/``depth`` are out of
        range.
    OSError, ooc.BadSourceError
        From a failed read, raised when its chunk is reached.
    """
    if not sources:
        raise InputError("scan needs at least one source")
    n = int(sources[0].shape[0])
    for source in sources[1:]:
        if int(source.shape[0]) != n:
            raise InputError(f"scan: sources differ in length ({n} and {source.shape[0]} rows)")
    stop = n if stop is None else int(stop)
    if not 0 <= start <= stop <= n:
        raise InputError(f"scan: rows {start}:{stop} out of range for {n} rows")
    if int(depth) < 1:
        raise InputError(f"scan: depth must be >= 1, got {depth}")
    m = manager if manager is not None else get_manager()
    if chunk_rows is None:
        with m.share(*SCAN_SHARE) as share:
            chunk_rows = scan_chunk_rows(sources, share.nbytes, depth)
    elif int(chunk_rows) < 1:
        raise InputError(f"scan: chunk_rows must be >= 1, got {chunk_rows}")
    return _scan(list(sources), start, stop, int(chunk_rows), m, int(depth))


def _scan(sources: list[Any], start: int, stop: int, chunk_rows: int, m: MemoryManager,
          depth: int) -> Iterator[tuple[int, int, list[np.ndarray]]]:
    bounds = deque((a, min(a + chunk_rows, stop)) for a in range(start, stop, chunk_rows))
    in_flight: deque[_Chunk] = deque()
    # The chunk yielded last, and the one before: the caller may still hold the arrays
    # of the latest while it asks for the next (a loop variable), so a chunk is given
    # back one step later, when nothing refers to it and its buffers can be reused.
    held: deque[_Chunk] = deque()
    try:
        while bounds or in_flight:
            while len(held) > 1:
                _release(held.popleft(), m)
            while bounds and len(in_flight) < depth:
                in_flight.append(_start_read(sources, *bounds.popleft(), m))
            chunk = in_flight.popleft()
            held.append(chunk)
            chunk.done.wait()
            if chunk.error is not None:
                raise chunk.error
            yield chunk.start, chunk.stop, list(chunk.arrays)
    finally:
        # Reads still running write into pinned buffers: wait for them before giving the
        # buffers back, so that no other block is handed memory still being written.
        for chunk in (*held, *in_flight):
            chunk.done.wait()
            _release(chunk, m)


def _start_read(sources: list[Any], a: int, b: int, m: MemoryManager) -> _Chunk:
    """Pin buffers for rows ``[a, b)`` of every source and queue their read."""
    chunk = _Chunk(a, b)
    try:
        for source in sources:
            dtype = np.dtype(source.dtype).newbyteorder("=")
            handle = ManagedPtr((b - a, *source.shape[1:]), dtype, manager=m)
            array = m.pin_block(handle.block, const=False, discard=True)
            chunk.handles.append(handle)
            chunk.arrays.append(array)
    except BaseException:
        chunk.done.set()
        _release(chunk, m)
        raise

    def read() -> None:
        try:
            for source, out in zip(sources, chunk.arrays, strict=True):
                read_rows_into(source, a, b, out)
            m.count_source_read(sum(out.nbytes for out in chunk.arrays), len(sources))
        except BaseException as error:  # raised in the scanning thread
            chunk.error = error
        finally:
            chunk.done.set()

    m.submit_io(read)
    return chunk


def _release(chunk: _Chunk, m: MemoryManager) -> None:
    """Unpin and free a chunk's buffers (their memory goes back to the buffer pool)."""
    chunk.arrays.clear()
    for handle in chunk.handles:
        m.unpin_block(handle.block)
        handle.free()
    chunk.handles.clear()
