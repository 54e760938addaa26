"""Counters and the time series of a memory manager."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

__all__ = ["Counters", "TraceRecorder"]


@dataclasses.dataclass(slots=True)
class Counters:
    """Every counter of one manager, in bytes or event counts (see ``MemoryManager.stats``)."""

    resident_bytes: int = 0
    pooled_bytes: int = 0
    peak_resident_bytes: int = 0
    swapped_bytes: int = 0
    pending_in_bytes: int = 0
    pending_out_bytes: int = 0
    preemptive_bytes: int = 0
    swap_ins: int = 0
    swap_outs: int = 0
    source_reads: int = 0
    preemptive_loads: int = 0
    preemptive_hits: int = 0
    preemptive_waits: int = 0
    misses: int = 0
    decays: int = 0
    decayed_bytes: int = 0
    dropped_clean: int = 0
    const_copies_dropped: int = 0
    bytes_read: int = 0
    bytes_written: int = 0
    source_bytes_read: int = 0
    blocks: int = 0
    materialized: int = 0
    waits: int = 0
    wait_seconds: float = 0.0
    demand_load_seconds: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """Counters as a plain dict."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


_TRACE_FIELDS = (
    "resident_bytes", "swapped_bytes", "pending_in_bytes", "pending_out_bytes",
    "preemptive_bytes", "swap_ins", "swap_outs", "bytes_read", "bytes_written",
)  # fmt: skip


class TraceRecorder:
    """Samples of the counters at every swap event, for figures like Rambrain's VII.5.

    Parameters
    ----------
    clock : callable
        Returns the time in seconds.
    max_samples : int
        When reached, every second sample is dropped and the minimum spacing doubles, so
        memory stays bounded on long runs.
    """

    def __init__(self, clock: Callable[[], float], max_samples: int = 100_000) -> None:
        self._clock = clock
        self._t0 = clock()
        self._max = max_samples
        self._spacing = 0.0
        self._last = -np.inf
        self._rows: list[tuple[float, ...]] = []

    def record(self, c: Counters, force: bool = False) -> None:
        """Append one sample of ``c`` (called with the manager lock held)."""
        t = self._clock() - self._t0
        if not force and t - self._last < self._spacing:
            return
        self._last = t
        self._rows.append((t, c.resident_bytes, c.swapped_bytes, c.pending_in_bytes,
                           c.pending_out_bytes, c.preemptive_bytes, c.swap_ins, c.swap_outs,
                           c.bytes_read, c.bytes_written))
        if len(self._rows) >= self._max:
            self._rows = self._rows[::2]
            self._spacing = max(2 * self._spacing, 1e-6)

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples as a dict of 1-D arrays (``time`` in seconds, the rest in bytes/counts).

        ``pending_bytes`` is the sum of the pending-in and pending-out bytes.
        """
        rows = np.array(self._rows, dtype=np.float64).reshape(-1, 1 + len(_TRACE_FIELDS))
        out = {"time": rows[:, 0].copy()}
        for i, name in enumerate(_TRACE_FIELDS, start=1):
            out[name] = rows[:, i].astype(np.int64)
        out["pending_bytes"] = out["pending_in_bytes"] + out["pending_out_bytes"]
        return out
