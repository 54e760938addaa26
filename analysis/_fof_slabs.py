"""Out-of-core friends-of-friends: slabs along x with a ghost layer, merged across faces.

Each slab holds its own ("core") particles plus every particle within one linking length
of its x range ("ghosts", shifted by the period where they wrap). A pair closer than the
linking length always has one member in some slab's core and the other in that slab's
core or ghosts, so linking every slab finds every pair. Groups that reach a ghost get a
provisional label and an equivalence (label, ghost particle); the ghost's own slab gives
that particle its provisional label, and a small union-find over the labels of such
face groups merges them. Only groups smaller than ``min_members`` that touch no ghost
are dropped early, so memory stays at one slab plus the per-particle labels, which live
in an ``ooc.ManagedArray`` when they exceed the budget.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from analysis._fof_core import link_in_core, rank_groups

__all__ = ["fof_slabs"]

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
def _resolve(parent: np.ndarray) -> None:
    for i in range(parent.shape[0]):
        parent[i] = _find(parent, i)


class _Labels:
    """Per-particle int64 labels in memory or as an ``ooc.ManagedArray``."""

    def __init__(self, n: int, in_memory: bool, manager: Any, block_rows: int) -> None:
        self.n = n
        if in_memory:
            self.array: Any = np.full(n, -1, dtype=np.int64)
        else:
            import ooc

            self.array = ooc.ManagedArray(
                (n,), np.int64, fill=-1, manager=manager, block_rows=block_rows
            )

    def _blocks(self, const: bool):
        if isinstance(self.array, np.ndarray):
            yield 0, self.n, self.array
        else:
            yield from self.array.iter_blocks(const=const)

    def scatter(self, indices: np.ndarray, values: np.ndarray) -> None:
        """Write ``values`` at increasing ``indices``."""
        for start, stop, block in self._blocks(const=False):
            lo, hi = np.searchsorted(indices, [start, stop])
            if hi > lo:
                block[indices[lo:hi] - start] = values[lo:hi]

    def gather(self, indices: np.ndarray) -> np.ndarray:
        """Labels at ``indices`` (any order)."""
        order = np.argsort(indices, kind="stable")
        sorted_indices = indices[order]
        out = np.empty(indices.shape[0], dtype=np.int64)
        for start, stop, block in self._blocks(const=True):
            lo, hi = np.searchsorted(sorted_indices, [start, stop])
            if hi > lo:
                out[order[lo:hi]] = block[sorted_indices[lo:hi] - start]
        return out

    def remap(self, old: np.ndarray, new: np.ndarray) -> None:
        """Replace every non-negative label ``old[k]`` (sorted) by ``new[k]``."""
        for _start, _stop, block in self._blocks(const=False):
            valid = block >= 0
            block[valid] = new[np.searchsorted(old, block[valid])]


def _scan_x(positions: Any, n: int, block_rows: int, box: float | None):
    """Per-axis bounds and a histogram of x (wrapped into the box when periodic)."""
    blocks = range(0, n, block_rows)
    if box is None:
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for start in blocks:
            rows = np.asarray(positions[start : min(start + block_rows, n)], dtype=np.float64)
            if not np.all(np.isfinite(rows)):
                raise ValueError(f"positions contain non-finite values in rows from {start}")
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
                raise ValueError(f"positions contain non-finite values in rows from {start}")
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


def _gather_slab(
    positions: Any, n: int, block_rows: int, x0: float, x1: float, last: bool,
    linking_length: float, box: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (x shifted next to the slab), global indices and core flags of one slab."""
    parts_pos, parts_index, parts_core = [], [], []
    for start in range(0, n, block_rows):
        rows = np.array(positions[start : min(start + block_rows, n)], dtype=np.float64)
        if box is not None:
            rows = np.mod(rows, box)
        x = rows[:, 0]
        core = (x >= x0) & ((x < x1) | (last & (x <= x1)))
        near = (x >= x0 - linking_length) & (x <= x1 + linking_length)
        if box is not None:
            # Ghosts across the periodic x face, moved next to the slab.
            low = x + box <= x1 + linking_length
            high = x - box >= x0 - linking_length
            rows[low & ~near, 0] += box
            rows[high & ~near & ~low, 0] -= box
            near = near | low | high
        take = np.nonzero(near)[0]
        parts_pos.append(rows[take])
        parts_index.append(start + take)
        parts_core.append(core[take])
    return (
        np.concatenate(parts_pos),
        np.concatenate(parts_index).astype(np.int64),
        np.concatenate(parts_core),
    )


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
):
    """Out-of-core friends-of-friends; arguments as :func:`analysis.halos.fof` (checked)."""
    from analysis.halos import (
        FoFCatalogue,
        _absolute_linking_length,
        _group_sums,
        _memory_budget,
    )

    lo, hi, edges, counts = _scan_x(positions, n, block_rows, box)
    absolute = _absolute_linking_length(linking_length, relative, hi - lo, n)
    if box is not None and absolute >= 0.5 * box:
        raise ValueError(f"linking length {absolute:g} must be below half the box size {box:g}")
    bounds = _slab_bounds(edges, counts, n_slabs, 2.5 * absolute)
    budget = _memory_budget(manager)
    labels = _Labels(n, budget is None or 8 * n <= 0.25 * budget, manager, block_rows)

    periodic = np.array([False, box is not None, box is not None])
    slab_labels, slab_counts, slab_first = [], [], []
    ghost_particles, ghost_labels = [], []
    next_label = 0
    n_bounds = bounds.shape[0] - 1
    for k in range(n_bounds):
        x0, x1 = bounds[k], bounds[k + 1]
        # With one slab in a periodic box the x axis wraps onto itself: no ghosts.
        single = box is not None and n_bounds == 1
        slab_pos, slab_index, slab_core = _gather_slab(
            positions, n, block_rows, x0, x1, k == n_bounds - 1,
            0.0 if single else absolute, box,
        )
        if slab_pos.shape[0] == 0:
            continue
        origin = slab_pos.min(axis=0)
        extent = slab_pos.max(axis=0) - origin
        axes = periodic.copy()
        if box is not None:
            origin[1:] = 0.0
            extent[1:] = box
            if single:
                origin[0], extent[0], axes[0] = 0.0, box, True
        roots = link_in_core(slab_pos, absolute, origin, extent, axes)
        del slab_pos
        core_count = np.bincount(roots[slab_core], minlength=roots.shape[0])
        ghost_count = np.bincount(roots[~slab_core], minlength=roots.shape[0])
        keep = (core_count > 0) & ((core_count >= min_members) | (ghost_count > 0))
        kept_roots = np.nonzero(keep)[0]
        label_of_root = np.full(roots.shape[0], -1, dtype=np.int64)
        label_of_root[kept_roots] = next_label + np.arange(kept_roots.shape[0])
        particle_labels = label_of_root[roots]
        core_where = np.nonzero(slab_core)[0]
        labels.scatter(slab_index[core_where], particle_labels[core_where])
        first = np.full(roots.shape[0], np.iinfo(np.int64).max, dtype=np.int64)
        np.minimum.at(first, roots[core_where], slab_index[core_where])
        slab_labels.append(label_of_root[kept_roots])
        slab_counts.append(core_count[kept_roots])
        slab_first.append(first[kept_roots])
        ghosts = np.nonzero(~slab_core & (particle_labels >= 0))[0]
        ghost_particles.append(slab_index[ghosts])
        ghost_labels.append(particle_labels[ghosts])
        next_label += kept_roots.shape[0]
        del roots, label_of_root, particle_labels, core_count, ghost_count

    provisional = np.concatenate(slab_labels) if slab_labels else np.zeros(0, np.int64)
    members = np.concatenate(slab_counts) if slab_counts else np.zeros(0, np.int64)
    first_members = np.concatenate(slab_first) if slab_first else np.zeros(0, np.int64)
    # Labels are handed out in increasing order, slab after slab: provisional is sorted.
    parent = np.arange(provisional.shape[0], dtype=np.int64)
    if ghost_particles:
        here = np.concatenate(ghost_labels)
        there = labels.gather(np.concatenate(ghost_particles))
        if np.any(there < 0):
            raise RuntimeError("a ghost particle has no label in its own slab")
        _union_edges(parent, here, there)
    _resolve(parent)
    sizes = np.bincount(parent, weights=members, minlength=parent.shape[0]).astype(np.int64)
    firsts = np.full(parent.shape[0], np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(firsts, parent, first_members)
    roots_only = np.nonzero(parent == np.arange(parent.shape[0]))[0]
    numbers = np.full(parent.shape[0], -1, dtype=np.int64)
    numbers[roots_only] = rank_groups(sizes[roots_only], firsts[roots_only], min_members)
    labels.remap(provisional, numbers[parent])
    n_groups = int(numbers.max()) + 1 if numbers.shape[0] else 0

    def blocks():
        for start in range(0, n, block_rows):
            stop = min(start + block_rows, n)
            yield start, stop, labels.array[start:stop], positions[start:stop]

    lengths, group_masses, centres = _group_sums(blocks(), masses, n_groups, box)
    return FoFCatalogue(
        labels.array, lengths, group_masses, centres, absolute, min_members, box,
        n_bounds,
    )
