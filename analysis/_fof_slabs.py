"""Out-of-core friends-of-friends: slabs along x with a ghost layer, merged across faces.

One pass over the positions sorts every particle into the records of its slab (x range)
and, within one linking length of a face, into the records of the neighbouring slab as
a "ghost" (shifted by the period where it wraps); out of core the records go to scratch
files, so each slab afterwards reads only its own. A pair closer than the linking length
always has one member in some slab's core and the other among that slab's core or
ghosts, so linking every slab finds every pair. Groups that reach a ghost keep a
provisional label; each ghost's label in its own slab gives an equivalence, and a small
union-find over the labels of such face groups merges them. Groups smaller than
``min_members`` that touch no ghost are dropped at once. Kept members are stored as
compact per-slab lists (``ooc.ManagedArray`` beyond a quarter of the budget), and the
per-particle group numbers are written block by block at the end.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from sphooc.analysis import _fof_core
from sphooc.analysis._fof_core import (
    absolute_linking_length,
    group_sums,
    link_in_core,
    rank_groups,
    row_pieces,
)
from sphooc.errors import InputError

__all__ = ["SlabGroups", "fof_slabs"]


class SlabGroups(NamedTuple):
    """The groups found by :func:`fof_slabs` (:class:`analysis.halos.FoFCatalogue` fields)."""

    group_ids: Any
    lengths: np.ndarray
    masses: np.ndarray
    centres: np.ndarray
    linking_length: float
    n_slabs: int

_HISTOGRAM_BINS = 4096


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _union_edges(parent: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    for k in range(a.shape[0]):
        ra = _find(parent, a[k])
        rb = _find(parent, b[k])
        if ra < rb:
            parent[rb] = ra
        elif rb < ra:
            parent[ra] = rb


@njit(cache=True)
def _resolve(parent: np.ndarray, start: int, stop: int) -> None:
    for i in range(start, stop):
        parent[i] = _find(parent, i)


class _Store:
    """Arrays kept between passes: numpy in memory, ``ooc.ManagedArray`` out of core."""

    def __init__(self, in_memory: bool, manager: Any, block_rows: int, n_pieces: int) -> None:
        self.in_memory = in_memory
        self.manager = manager
        self.block_rows = block_rows
        # Kept lists are read back in n_pieces slices (one per output block): blocks of
        # about that size read each byte from swap once, not once per slice.
        self.n_pieces = max(1, n_pieces)

    def keep(self, array: np.ndarray) -> Any:
        """Hand over an array; out of core it may go to swap until read again."""
        if self.in_memory or array.shape[0] == 0:
            return array
        from sphooc import ooc

        # At least 1 MiB per block: smaller ones come from the fragmenting malloc heap.
        rows = max((1 << 20) // array.dtype.itemsize, -(-array.shape[0] // self.n_pieces))
        return ooc.ManagedArray.from_numpy(array, block_rows=rows, manager=self.manager)

    def output(self, n: int) -> Any:
        """The per-particle group numbers, all -1 to start with."""
        if self.in_memory:
            return np.full(n, -1, dtype=np.int64)
        from sphooc import ooc

        return ooc.ManagedArray((n,), np.int64, fill=-1, manager=self.manager,
                                block_rows=self.block_rows)


def _whole(array: Any) -> np.ndarray:
    return array if isinstance(array, np.ndarray) else np.asarray(array[0 : array.shape[0]])


def _scan_x(positions: Any, n: int, block_rows: int, box: float | None):
    """Per-axis bounds and a histogram of x (wrapped into the box when periodic)."""
    blocks = range(0, n, block_rows)
    if box is None:
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for start in blocks:
            rows = np.asarray(positions[start : min(start + block_rows, n)], dtype=np.float64)
            if not np.all(np.isfinite(rows)):
                raise InputError(f"positions contain non-finite values in rows from {start}")
            lo = np.minimum(lo, rows.min(axis=0))
            hi = np.maximum(hi, rows.max(axis=0))
    else:
        lo, hi = np.zeros(3), np.full(3, box)
    edges = np.linspace(lo[0], hi[0], _HISTOGRAM_BINS + 1)
    counts = np.zeros(_HISTOGRAM_BINS, dtype=np.int64)
    for start in blocks:
        rows = np.asarray(positions[start : min(start + block_rows, n)], dtype=np.float64)
        if box is not None:
            if not np.all(np.isfinite(rows)):
                raise InputError(f"positions contain non-finite values in rows from {start}")
            rows = np.mod(rows, box)
        counts += np.histogram(rows[:, 0], bins=edges)[0]
    return lo, hi, edges, counts


def _slab_bounds(
    edges: np.ndarray, counts: np.ndarray, n_slabs: int, min_width: float
) -> np.ndarray:
    """Slab boundaries in x with about equal counts, each slab at least ``min_width`` wide."""
    cumulative = np.concatenate([[0], np.cumsum(counts)])
    targets = cumulative[-1] * np.arange(1, n_slabs) / n_slabs
    inner = edges[np.searchsorted(cumulative, targets)]
    bounds = [edges[0]]
    for x in inner:
        if x - bounds[-1] >= min_width and edges[-1] - x >= min_width:
            bounds.append(float(x))
    bounds.append(edges[-1])
    return np.unique(np.asarray(bounds, dtype=np.float64))


class _Buckets:
    """Per-slab particle records (position, index, core flag), in memory or in files.

    One pass over the positions sorts every particle into its slab and, within one
    linking length of a face, into the neighbouring slab as a ghost; each slab then reads
    only its own records instead of scanning all positions again.
    """

    def __init__(self, n_slabs: int, dtype: np.dtype, manager: Any = None) -> None:
        self.dtype = np.dtype([("pos", dtype, (3,)), ("index", "<i8"), ("core", "u1")])
        self.parts: list[list[np.ndarray]] = [[] for _ in range(n_slabs)]
        self.files: list[Any] = []
        if manager is not None:
            # Unlinked scratch files in the manager's private swap directory: nothing
            # of the particle data outlives the process, even one killed with SIGKILL.
            self.files = [manager.scratch_file() for _ in range(n_slabs)]

    def append(self, slab: int, records: np.ndarray) -> None:
        if self.files:
            records.tofile(self.files[slab])
        else:
            self.parts[slab].append(records)

    def flush(self) -> None:
        """Write the files out and drop them from the page cache (read back once, later).

        Dirty page cache counts against a memory cgroup; flushed after every block of the
        partition pass, the records written never pile up in memory.
        """
        for handle in self.files:
            handle.flush()
            os.fsync(handle.fileno())
            if hasattr(os, "posix_fadvise"):
                os.posix_fadvise(handle.fileno(), 0, 0, os.POSIX_FADV_DONTNEED)

    def take(self, slab: int) -> np.ndarray:
        """All records of one slab (in increasing particle index), then forgets them."""
        if self.files:
            handle = self.files[slab]
            handle.flush()
            handle.seek(0)
            records = np.fromfile(handle, dtype=self.dtype)
            if hasattr(os, "posix_fadvise"):
                os.posix_fadvise(handle.fileno(), 0, 0, os.POSIX_FADV_DONTNEED)
            handle.close()  # frees its space: the file has no name
            return records
        parts, self.parts[slab] = self.parts[slab], []
        return np.concatenate(parts) if parts else np.zeros(0, dtype=self.dtype)

    def close(self) -> None:
        for handle in self.files:
            if not handle.closed:
                handle.close()


def _partition(
    positions: Any, n: int, block_rows: int, bounds: np.ndarray, linking_length: float,
    box: float | None, buckets: _Buckets, reporter: Any,
) -> None:
    """Sort every particle into its slab, and into neighbours as a ghost near a face."""
    n_slabs = bounds.shape[0] - 1
    inner = bounds[1:-1]
    for start in range(0, n, block_rows):
        rows = np.asarray(positions[start : min(start + block_rows, n)])
        if not np.all(np.isfinite(rows)):
            raise InputError(f"positions contain non-finite values in rows from {start}")
        if box is not None:
            rows = np.mod(rows, rows.dtype.type(box))
        x = rows[:, 0].astype(np.float64)
        slab = np.searchsorted(inner, x, side="right")
        targets = [slab]
        local = [np.arange(rows.shape[0])]
        shifts = [np.zeros(rows.shape[0])]
        cores = [np.ones(rows.shape[0], dtype=np.uint8)]
        if n_slabs > 1:
            low = np.nonzero(x - bounds[slab] <= linking_length)[0]
            high = np.nonzero(bounds[slab + 1] - x <= linking_length)[0]
            for where, step in ((low, -1), (high, 1)):
                neighbour = slab[where] + step
                shift = np.zeros(where.shape[0])
                if box is not None:
                    # Across the periodic x face the ghost moves next to its new slab.
                    shift[neighbour < 0] = box
                    shift[neighbour >= n_slabs] = -box
                    neighbour %= n_slabs
                else:
                    keep = (neighbour >= 0) & (neighbour < n_slabs)
                    where, neighbour, shift = where[keep], neighbour[keep], shift[keep]
                targets.append(neighbour)
                local.append(where)
                shifts.append(shift)
                cores.append(np.zeros(where.shape[0], dtype=np.uint8))
        target = np.concatenate(targets)
        row = np.concatenate(local)
        order = np.lexsort((row, target))
        target, row = target[order], row[order]
        records = np.empty(row.shape[0], dtype=buckets.dtype)
        records["pos"] = rows[row]
        records["pos"][:, 0] += np.concatenate(shifts)[order].astype(rows.dtype)
        records["index"] = start + row
        records["core"] = np.concatenate(cores)[order]
        cuts = np.searchsorted(target, np.arange(n_slabs + 1))
        for k in range(n_slabs):
            if cuts[k + 1] > cuts[k]:
                buckets.append(k, records[cuts[k] : cuts[k + 1]])
        buckets.flush()
        reporter.update(rows.shape[0])


def fof_slabs(
    positions: Any,
    n: int,
    linking_length: float,
    relative: bool,
    min_members: int,
    box: float | None,
    masses: Any,
    n_slabs: int,
    block_rows: int,
    manager: Any,
    member_bytes: int,
    reporter: Any,
) -> SlabGroups:
    """Out-of-core friends-of-friends; arguments as :func:`analysis.halos.fof` (checked).

    ``member_bytes`` is the budget share for the member lists kept between passes
    (16 bytes per particle); beyond it they are kept out of core. ``reporter`` (an
    :class:`ooc.progress.Progress`) counts each particle twice: once sorted into its
    slab, once linked.

    Out of core, the per-slab particle records go to unlinked scratch files in the
    manager's swap directory (:meth:`ooc.MemoryManager.scratch_file`).
    """
    lo, hi, edges, counts = _scan_x(positions, n, block_rows, box)
    absolute = absolute_linking_length(linking_length, relative, hi - lo, n)
    if box is not None and absolute >= 0.5 * box:
        raise InputError(f"linking length {absolute:g} must be below half the box size {box:g}")
    bounds = _slab_bounds(edges, counts, n_slabs, 2.5 * absolute)
    # Kept members cost 16 bytes each between passes; out of core beyond their share.
    output_bounds = np.append(np.arange(0, n, block_rows, dtype=np.int64), n)
    store = _Store(16 * n <= member_bytes, manager, block_rows,
                   output_bounds.shape[0] - 1)

    n_bounds = bounds.shape[0] - 1
    dtype = np.dtype(getattr(positions, "dtype", np.float64))
    dtype = dtype if dtype in (np.float32, np.float64) else np.dtype(np.float64)
    if not store.in_memory and manager is None:
        from sphooc import ooc

        manager = ooc.get_manager()
    buckets = _Buckets(n_bounds, dtype, None if store.in_memory else manager)
    try:
        _partition(positions, n, block_rows, bounds, absolute, box, buckets, reporter)
        group_ids, n_groups = _link_slabs(buckets, bounds, absolute, box, min_members, store,
                                          output_bounds, reporter)
    finally:
        buckets.close()

    def blocks():
        for start in range(0, n, block_rows):
            stop = min(start + block_rows, n)
            yield start, stop, group_ids[start:stop], positions[start:stop]

    lengths, group_masses, centres = group_sums(blocks(), masses, n_groups, box)
    return SlabGroups(group_ids, lengths, group_masses, centres, absolute, n_bounds)


def _link_slabs(
    buckets: _Buckets, bounds: np.ndarray, absolute: float, box: float | None,
    min_members: int, store: _Store, output_bounds: np.ndarray, reporter: Any,
) -> tuple[Any, int]:
    """Link slab after slab, merge across faces; the per-particle numbers and group count."""
    n_bounds = bounds.shape[0] - 1
    periodic = np.array([False, box is not None, box is not None])
    slab_labels, slab_counts, slab_first = [], [], []
    kept_index, kept_label, kept_cuts = [], [], []
    ghost_particles, ghost_labels, ghost_owners = [], [], []
    next_label = 0
    for k in range(n_bounds):
        x0 = bounds[k]
        # With one slab in a periodic box the x axis wraps onto itself: no ghosts.
        single = box is not None and n_bounds == 1
        records = buckets.take(k)
        slab_pos = records["pos"].astype(np.float64)
        slab_index = records["index"]
        slab_core = records["core"].astype(bool)
        del records
        if slab_pos.shape[0] == 0:
            kept_index.append(np.zeros(0, np.int64))
            kept_label.append(np.zeros(0, np.int64))
            kept_cuts.append(np.zeros(output_bounds.shape[0], np.int64))
            continue
        origin = slab_pos.min(axis=0)
        extent = slab_pos.max(axis=0) - origin
        axes = periodic.copy()
        if box is not None:
            origin[1:] = 0.0
            extent[1:] = box
            if single:
                origin[0], extent[0], axes[0] = 0.0, box, True
        roots = link_in_core(slab_pos, absolute, origin, extent, axes,
                             on_piece=_core_counter(int(slab_core.sum()), reporter))
        # Slabs are at least 2.5 linking lengths wide: ghosts come from the neighbours.
        owner = np.where(slab_pos[:, 0] < x0, k - 1, k + 1) % n_bounds
        del slab_pos
        core_count = np.bincount(roots[slab_core], minlength=roots.shape[0])
        ghost_count = np.bincount(roots[~slab_core], minlength=roots.shape[0])
        keep = (core_count > 0) & ((core_count >= min_members) | (ghost_count > 0))
        kept_roots = np.nonzero(keep)[0]
        label_of_root = np.full(roots.shape[0], -1, dtype=np.int64)
        label_of_root[kept_roots] = next_label + np.arange(kept_roots.shape[0])
        particle_labels = label_of_root[roots]
        core_kept = np.nonzero(slab_core & (particle_labels >= 0))[0]
        first = np.full(roots.shape[0], np.iinfo(np.int64).max, dtype=np.int64)
        np.minimum.at(first, roots[core_kept], slab_index[core_kept])
        slab_labels.append(label_of_root[kept_roots])
        slab_counts.append(core_count[kept_roots])
        slab_first.append(first[kept_roots])
        # Gathered in increasing particle order: the kept indices are sorted.
        indices = slab_index[core_kept]
        kept_cuts.append(np.searchsorted(indices, output_bounds))
        # 32-bit where they fit: these lists are the bulk of what is kept between passes.
        index_type = np.int32 if output_bounds[-1] < 2**31 else np.int64
        kept_index.append(store.keep(indices.astype(index_type)))
        # Fewer labels than particles: the same type fits them.
        kept_label.append(store.keep(particle_labels[core_kept].astype(index_type)))
        ghosts = np.nonzero(~slab_core & (particle_labels >= 0))[0]
        ghost_particles.append(slab_index[ghosts].astype(index_type))
        ghost_labels.append(particle_labels[ghosts].astype(index_type))
        ghost_owners.append(owner[ghosts].astype(np.int32))
        next_label += kept_roots.shape[0]
        del roots, label_of_root, particle_labels, core_count, ghost_count, indices

    provisional = np.concatenate(slab_labels) if slab_labels else np.zeros(0, np.int64)
    members = np.concatenate(slab_counts) if slab_counts else np.zeros(0, np.int64)
    first_members = np.concatenate(slab_first) if slab_first else np.zeros(0, np.int64)
    # Labels are handed out as 0, 1, 2, ... slab after slab: a label is its own index.
    parent = np.arange(provisional.shape[0], dtype=np.int64)
    if ghost_particles:
        here = np.concatenate(ghost_labels).astype(np.int64)
        del ghost_labels
        there = _labels_in_owner_slabs(
            np.concatenate(ghost_particles), np.concatenate(ghost_owners), kept_index,
            kept_label,
        )
        del ghost_particles, ghost_owners
        # In pieces, so that a signal acts between two calls (_fof_core.PIECE_ROWS).
        for a, b in row_pieces(here.shape[0], _fof_core.PIECE_ROWS):
            _union_edges(parent, here[a:b], there[a:b])
    for a, b in row_pieces(parent.shape[0], _fof_core.PIECE_ROWS):
        _resolve(parent, a, b)
    sizes = np.bincount(parent, weights=members, minlength=parent.shape[0]).astype(np.int64)
    firsts = np.full(parent.shape[0], np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(firsts, parent, first_members)
    roots_only = np.nonzero(parent == np.arange(parent.shape[0]))[0]
    numbers = np.full(parent.shape[0], -1, dtype=np.int64)
    numbers[roots_only] = rank_groups(sizes[roots_only], firsts[roots_only], min_members)
    final = numbers[parent]
    n_groups = int(numbers.max()) + 1 if numbers.shape[0] else 0

    group_ids = store.output(int(output_bounds[-1]))
    _fill_output(group_ids, output_bounds, kept_index, kept_label, kept_cuts, final)
    return group_ids, n_groups


def _core_counter(n_core: int, reporter: Any) -> Any:
    """A ``link_in_core`` piece callback counting up to the slab's ``n_core`` particles.

    The pieces also hold the ghosts, which other slabs count as their own: the count
    stops at the slab's core particles, so that all slabs together count each once.
    """
    left = n_core

    def count(particles: int) -> None:
        nonlocal left
        step = min(particles, left)
        left -= step
        reporter.update(step)

    return count


def _labels_in_owner_slabs(
    ghosts: np.ndarray, owners: np.ndarray, kept_index: list[Any], kept_label: list[Any]
) -> np.ndarray:
    """Provisional label of every ghost particle in the slab where it is a core particle."""
    labels = np.full(ghosts.shape[0], -1, dtype=np.int64)
    for slab, (indices, values) in enumerate(zip(kept_index, kept_label, strict=True)):
        mine = np.nonzero(owners == slab)[0]
        if indices.shape[0] == 0 or mine.shape[0] == 0:
            continue
        indices = _whole(indices)
        wanted = ghosts[mine]
        where = np.minimum(np.searchsorted(indices, wanted), indices.shape[0] - 1)
        found = indices[where] == wanted
        labels[mine[found]] = _whole(values)[where[found]]
    if np.any(labels < 0):
        raise RuntimeError("a ghost particle linked in one slab has no label in its own")
    return labels


def _fill_output(
    group_ids: Any, bounds: np.ndarray, kept_index: list[Any], kept_label: list[Any],
    kept_cuts: list[np.ndarray], final: np.ndarray,
) -> None:
    """Write final group numbers block by block; each slab's list is read once, in order."""
    if isinstance(group_ids, np.ndarray):
        blocks = [(0, group_ids.shape[0], group_ids)]
        whole = True
    else:
        blocks = group_ids.iter_blocks(const=False)
        whole = False
    for b, (start, stop, block) in enumerate(blocks):
        for indices, values, cuts in zip(kept_index, kept_label, kept_cuts, strict=True):
            lo, hi = (cuts[0], cuts[-1]) if whole else (cuts[b], cuts[b + 1])
            if hi > lo:
                block[np.asarray(indices[lo:hi]) - start] = final[np.asarray(values[lo:hi])]
        del stop
