"""Numba kernels of the friends-of-friends finder: cell lists, union-find, group sums.

Plain functions over arrays and scalars (no objects, no exceptions); the callers in
:mod:`analysis.halos` validate arguments and allocate every output.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "assign_cells",
    "centres_of_mass",
    "counting_sort",
    "link_pairs",
    "resolve_roots",
]

# Half stencil: the cell itself and the 13 neighbours lexicographically after it, so
# that every pair of adjacent cells is visited from exactly one side.
_HALF_STENCIL = np.array(
    [(0, 0, 0)]
    + [
        (dx, dy, dz)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
        if (dx, dy, dz) > (0, 0, 0)
    ],
    dtype=np.int64,
)


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    # Path halving: every visited node is re-pointed to its grandparent.
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def assign_cells(
    positions: np.ndarray,
    origin: np.ndarray,
    cell_size: np.ndarray,
    n_cells: np.ndarray,
    cell_of: np.ndarray,
) -> None:
    """Write the flat cell index of every particle into ``cell_of`` (clamped to the grid)."""
    for i in range(positions.shape[0]):
        flat = 0
        for d in range(3):
            k = int((positions[i, d] - origin[d]) / cell_size[d])
            if k < 0:
                k = 0
            elif k >= n_cells[d]:
                k = n_cells[d] - 1
            flat = flat * n_cells[d] + k
        cell_of[i] = flat


@njit(cache=True)
def counting_sort(cell_of: np.ndarray, cell_start: np.ndarray, order: np.ndarray) -> None:
    """Fill ``cell_start`` (n_cells + 1 offsets) and ``order`` (particles by cell)."""
    cell_start[:] = 0
    for i in range(cell_of.shape[0]):
        cell_start[cell_of[i] + 1] += 1
    for c in range(cell_start.shape[0] - 1):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for i in range(cell_of.shape[0]):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1


@njit(cache=True)
def link_pairs(
    positions: np.ndarray,
    order: np.ndarray,
    cell_start: np.ndarray,
    n_cells: np.ndarray,
    periodic: np.ndarray,
    box: np.ndarray,
    linking_length: float,
    parent: np.ndarray,
) -> None:
    """Union every pair closer than ``linking_length`` into ``parent`` (a union-find forest).

    The cell size must be at least the linking length along every axis. ``parent`` must
    start as ``arange(n)``; roots stay the smallest index of their set.
    """
    nx, ny, nz = n_cells[0], n_cells[1], n_cells[2]
    ll2 = linking_length * linking_length
    half = box * 0.5
    visited = np.empty(_HALF_STENCIL.shape[0], dtype=np.int64)
    for cx in range(nx):
        for cy in range(ny):
            for cz in range(nz):
                cell = (cx * ny + cy) * nz + cz
                s0 = cell_start[cell]
                s1 = cell_start[cell + 1]
                if s0 == s1:
                    continue
                n_visited = 0
                for s in range(_HALF_STENCIL.shape[0]):
                    ix = cx + _HALF_STENCIL[s, 0]
                    iy = cy + _HALF_STENCIL[s, 1]
                    iz = cz + _HALF_STENCIL[s, 2]
                    if ix < 0 or ix >= nx:
                        if not periodic[0]:
                            continue
                        ix = (ix + nx) % nx
                    if iy < 0 or iy >= ny:
                        if not periodic[1]:
                            continue
                        iy = (iy + ny) % ny
                    if iz < 0 or iz >= nz:
                        if not periodic[2]:
                            continue
                        iz = (iz + nz) % nz
                    other = (ix * ny + iy) * nz + iz
                    # Grids of one or two cells per axis wrap onto the same neighbour.
                    seen = False
                    for v in range(n_visited):
                        if visited[v] == other:
                            seen = True
                    if seen:
                        continue
                    visited[n_visited] = other
                    n_visited += 1
                    t0 = cell_start[other]
                    t1 = cell_start[other + 1]
                    for a in range(s0, s1):
                        i = order[a]
                        xi = positions[i, 0]
                        yi = positions[i, 1]
                        zi = positions[i, 2]
                        start = a + 1 if other == cell else t0
                        for b in range(start, t1):
                            j = order[b]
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
                                ri = _find(parent, i)
                                rj = _find(parent, j)
                                if ri < rj:
                                    parent[rj] = ri
                                elif rj < ri:
                                    parent[ri] = rj


@njit(cache=True)
def resolve_roots(parent: np.ndarray, roots: np.ndarray) -> None:
    """Write the root (smallest member index) of every particle's set into ``roots``."""
    for i in range(parent.shape[0]):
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
