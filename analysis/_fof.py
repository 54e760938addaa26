"""Numba kernels of the friends-of-friends finder: cell lists, union-find, group sums.

Plain functions over arrays and scalars (no objects, no exceptions); the callers in
:mod:`analysis.halos` validate arguments and allocate every output.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "N_COLUMNS",
    "cell_keys",
    "centres_of_mass",
    "join_runs",
    "link_runs",
    "original_roots",
    "resolve_roots",
    "smallest_members",
]

# Neighbour columns of the half stencil on cells of side <= b / sqrt(3): (dx, dy) with
# the z range of each; cells within two cells can hold friends, and every pair of cells
# is visited from the lexicographically smaller one.
_COLUMNS = np.array(
    [(0, 0, 1)]
    + [(0, dy, -2) for dy in (1, 2)]
    + [(dx, dy, -2) for dx in (1, 2) for dy in (-2, -1, 0, 1, 2)],
    dtype=np.int64,
)
#: Length of the ``pointers`` argument of :func:`link_runs`.
N_COLUMNS = _COLUMNS.shape[0]


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    # Path halving: every visited node is re-pointed to its grandparent.
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def cell_keys(
    positions: np.ndarray,
    origin: np.ndarray,
    cell_size: np.ndarray,
    n_cells: np.ndarray,
    keys: np.ndarray,
) -> None:
    """Write the flat cell key ``(ix * ny + iy) * nz + iz`` of every particle (clamped)."""
    for i in range(positions.shape[0]):
        flat = 0
        for d in range(3):
            k = int((positions[i, d] - origin[d]) / cell_size[d])
            if k < 0:
                k = 0
            elif k >= n_cells[d]:
                k = n_cells[d] - 1
            flat = flat * n_cells[d] + k
        keys[i] = flat


@njit(cache=True)
def _link_runs_once(positions, run_start, r, q, ll2, periodic, box, half, parent) -> None:
    # Both runs are already single sets: one pair within the linking length merges them.
    ra = _find(parent, run_start[r])
    rb = _find(parent, run_start[q])
    if ra == rb:
        return
    for i in range(run_start[r], run_start[r + 1]):
        xi = positions[i, 0]
        yi = positions[i, 1]
        zi = positions[i, 2]
        for j in range(run_start[q], run_start[q + 1]):
            dx = xi - positions[j, 0]
            dy = yi - positions[j, 1]
            dz = zi - positions[j, 2]
            if periodic[0]:
                if dx > half[0]:
                    dx -= box[0]
                elif dx < -half[0]:
                    dx += box[0]
            if periodic[1]:
                if dy > half[1]:
                    dy -= box[1]
                elif dy < -half[1]:
                    dy += box[1]
            if periodic[2]:
                if dz > half[2]:
                    dz -= box[2]
                elif dz < -half[2]:
                    dz += box[2]
            if dx * dx + dy * dy + dz * dz <= ll2:
                if ra < rb:
                    parent[rb] = ra
                else:
                    parent[ra] = rb
                return


@njit(cache=True)
def _search(keys: np.ndarray, target: int) -> int:
    lo = 0
    hi = keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < target:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def join_runs(run_start: np.ndarray, r_first: int, r_stop: int, parent: np.ndarray) -> None:
    """Make each run ``r_first <= r < r_stop`` one set rooted at its first particle.

    Particles sharing a cell are friends by construction (cells <= b / sqrt(3)).
    """
    for r in range(r_first, r_stop):
        first = run_start[r]
        for a in range(first + 1, run_start[r + 1]):
            parent[a] = first


@njit(cache=True)
def link_runs(
    positions: np.ndarray,
    run_start: np.ndarray,
    run_keys: np.ndarray,
    n_cells: np.ndarray,
    periodic: np.ndarray,
    box: np.ndarray,
    linking_length: float,
    r_first: int,
    r_stop: int,
    pointers: np.ndarray,
    parent: np.ndarray,
) -> None:
    """Friends-of-friends union-find of runs ``r_first <= r < r_stop`` with their neighbours.

    ``positions`` are sorted by cell key; run ``r`` (particles ``run_start[r]`` to
    ``run_start[r + 1]``) is the content of the cell with key ``run_keys[r]``
    (increasing), already one set (:func:`join_runs` over all runs). Two cells are
    merged at their first pair within the linking length, and skipped when already one
    set, so dense regions cost about one test per pair of neighbouring cells. Called
    on consecutive ranges of runs from 0, it does what one call over all runs does:
    ``pointers`` (``zeros(len(_COLUMNS))`` before the first call) carries each
    neighbour column's scan position from one call to the next. ``parent`` starts as
    ``arange(n)``; roots stay the smallest index of their set. ``box`` is the period
    along periodic axes.
    """
    n_runs = run_keys.shape[0]
    nx, ny, nz = n_cells[0], n_cells[1], n_cells[2]
    ll2 = linking_length * linking_length
    half = 0.5 * box
    for r in range(r_first, r_stop):
        key = run_keys[r]
        iz = key % nz
        iy = (key // nz) % ny
        ix = key // (nz * ny)
        for c in range(_COLUMNS.shape[0]):
            tx = ix + _COLUMNS[c, 0]
            ty = iy + _COLUMNS[c, 1]
            z_lo = iz + _COLUMNS[c, 2]
            z_hi = iz + 2
            inside = True
            if tx >= nx:
                if not periodic[0]:
                    continue
                tx -= nx
                inside = False
            if ty < 0 or ty >= ny:
                if not periodic[1]:
                    continue
                ty = (ty + ny) % ny
                inside = False
            if z_lo < 0 or z_hi >= nz:
                inside = False
            column = (tx * ny + ty) * nz
            if inside:
                # Targets grow with r: each column's pointer only moves forward.
                p = pointers[c]
                target = column + z_lo
                while p < n_runs and run_keys[p] < target:
                    p += 1
                pointers[c] = p
                target = column + z_hi
                while p < n_runs and run_keys[p] <= target:
                    _link_runs_once(positions, run_start, r, p, ll2, periodic, box, half,
                                    parent)
                    p += 1
            else:
                for z in range(z_lo, z_hi + 1):
                    tz = z
                    if tz < 0 or tz >= nz:
                        if not periodic[2]:
                            continue
                        tz = (tz + nz) % nz
                    p = _search(run_keys, column + tz)
                    if p < n_runs and run_keys[p] == column + tz and p != r:
                        _link_runs_once(positions, run_start, r, p, ll2, periodic, box,
                                        half, parent)


@njit(cache=True)
def resolve_roots(parent: np.ndarray, start: int, stop: int, roots: np.ndarray) -> None:
    """Write the root (smallest member index) of particles ``start:stop`` into ``roots``."""
    for i in range(start, stop):
        roots[i] = _find(parent, i)


@njit(cache=True)
def centres_of_mass(
    group_ids: np.ndarray,
    positions: np.ndarray,
    masses: np.ndarray,
    periodic: bool,
    box: float,
    reference: np.ndarray,
    has_reference: np.ndarray,
    weighted_offsets: np.ndarray,
    mass_sums: np.ndarray,
) -> None:
    """Accumulate mass-weighted offsets from a per-group reference member.

    The first member seen of each group becomes its reference; offsets from it are
    wrapped to the nearest image, so groups straddling a periodic face do not average to
    the box centre. Callable block after block: the accumulators persist.
    ``masses`` has one entry per particle or a single entry for equal masses.
    """
    half = 0.5 * box
    for i in range(group_ids.shape[0]):
        g = group_ids[i]
        if g < 0:
            continue
        m = masses[0] if masses.shape[0] == 1 else masses[i]
        if not has_reference[g]:
            has_reference[g] = True
            for d in range(3):
                reference[g, d] = positions[i, d]
        for d in range(3):
            delta = positions[i, d] - reference[g, d]
            if periodic:
                if delta > half:
                    delta -= box
                elif delta < -half:
                    delta += box
            weighted_offsets[g, d] += m * delta
        mass_sums[g] += m


@njit(cache=True)
def smallest_members(
    sorted_roots: np.ndarray, order: np.ndarray, start: int, stop: int, smallest: np.ndarray
) -> None:
    """Lower ``smallest[r]`` to the least input index of sorted particles ``start:stop`` in ``r``.

    ``sorted_roots[a]`` is the set of sorted particle ``a`` (``order[a]`` in the input);
    ``smallest`` starts as ``n`` everywhere.
    """
    for a in range(start, stop):
        r = sorted_roots[a]
        if order[a] < smallest[r]:
            smallest[r] = order[a]


@njit(cache=True)
def original_roots(
    sorted_roots: np.ndarray, order: np.ndarray, smallest: np.ndarray, start: int, stop: int,
    roots: np.ndarray,
) -> None:
    """Map roots found on cell-sorted particles ``start:stop`` back to original indices.

    ``roots[order[a]]`` receives ``smallest[sorted_roots[a]]``, the smallest original
    index in the set (:func:`smallest_members` over all particles first).
    """
    for a in range(start, stop):
        roots[order[a]] = smallest[sorted_roots[a]]
