"""Compiled cell-list walks: the inner loops behind :mod:`solver.neighbours`.

Particles are sorted by cell; a cell's particles are contiguous in ``sorted_positions``
and ``order`` maps a sorted slot back to the caller's particle index. Every walk visits
the cells that overlap the sphere of radius ``radius[q]`` around query point ``q``
(with periodic wrapping per axis when ``periodic`` is set) and acts on each particle
strictly inside that sphere. The walks are plain numba functions over arrays; the
kernel shape ``w`` is passed as a compiled function, so one specialisation exists per
SPH kernel.
"""

from __future__ import annotations

import numba
import numpy as np

# What a walk does with every particle found: count it, record it, or add its kernel
# weighted mass to the density of the query.
ACTION_COUNT = 0
ACTION_FILL = 1
ACTION_DENSITY = 2


@numba.njit(cache=True, inline="always")
def _cell_range(x: float, radius: float, low: float, cell: float, ncell: int, periodic: bool):
    first = int(np.floor((x - radius - low) / cell))
    last = int(np.floor((x + radius - low) / cell))
    if periodic:
        if last - first + 1 >= ncell:
            return 0, ncell - 1, False
        return first, last, True
    first = max(first, 0)
    last = min(last, ncell - 1)
    return first, last, False


@numba.njit(cache=True, inline="always")
def _wrap(delta: float, box: float, periodic: bool) -> float:
    if periodic:
        return delta - box * np.rint(delta / box)
    return delta


@numba.njit(parallel=True)
def walk_cells(
    action,
    w,
    query_positions,
    query_radii,
    reach,
    sorted_positions,
    sorted_radii,
    sorted_masses,
    order,
    cell_start,
    ncell,
    cell_size,
    low,
    box,
    periodic,
    include_self_index,
    offsets,
    indices,
    result,
):
    """Visit, for every query, the particles strictly within its radius.

    Parameters
    ----------
    action : int
        ``ACTION_COUNT`` writes the number found to ``result[q]``; ``ACTION_FILL`` writes
        the particle indices to ``indices[offsets[q]:offsets[q + 1]]``;
        ``ACTION_DENSITY`` writes ``sum_j m_j w(r / R) / R**3`` to ``result[q]``.
    w : numba function
        Normalised kernel shape ``w(q)`` (only used by ``ACTION_DENSITY``).
    query_positions : (m, 3) float64
    query_radii : (m,) float64
        Search radius per query (length units of the positions).
    reach : float
        When positive, the symmetric criterion: a particle ``j`` counts when it lies
        within ``max(query_radii[q], sorted_radii[j])``; the cells searched then extend
        to ``max(query_radii[q], reach)``, so ``reach`` must bound ``sorted_radii``.
    sorted_positions : (n, 3) float64
        Particle positions in cell order.
    sorted_radii : (n,) float64
        Support radii in cell order (only used when ``reach > 0``).
    sorted_masses : (n,) float64
        Masses in cell order (only used by ``ACTION_DENSITY``).
    order : (n,) int64
        Caller's index of each sorted slot.
    cell_start : (ncells + 1,) int64
        First sorted slot of each cell.
    ncell, cell_size, low, box : (3,) arrays
        Cells per axis, cell edge, grid origin and box length (periodic axes).
    periodic : bool
        Minimum-image distances and cell wrapping on every axis.
    include_self_index : (m,) int64
        For query ``q``, the particle index it coincides with (excluded when its entry
        is ``>= 0`` and self must be left out), or ``-1``.
    offsets : (m + 1,) int64
        Row starts for ``ACTION_FILL``.
    indices : (nnz,) int64
        Output of ``ACTION_FILL``.
    result : (m,) float64
        Output of ``ACTION_COUNT`` and ``ACTION_DENSITY``.
    """
    nquery = query_positions.shape[0]
    for q in numba.prange(nquery):
        xq = query_positions[q, 0]
        yq = query_positions[q, 1]
        zq = query_positions[q, 2]
        radius = query_radii[q]
        radius2 = radius * radius
        search = max(radius, reach)
        skip = include_self_index[q]
        x0, x1, xwrap = _cell_range(xq, search, low[0], cell_size[0], ncell[0], periodic)
        y0, y1, ywrap = _cell_range(yq, search, low[1], cell_size[1], ncell[1], periodic)
        z0, z1, zwrap = _cell_range(zq, search, low[2], cell_size[2], ncell[2], periodic)
        found = 0
        total = 0.0
        cursor = offsets[q] if action == ACTION_FILL else 0
        for cx in range(x0, x1 + 1):
            ix = cx % ncell[0] if xwrap else cx
            for cy in range(y0, y1 + 1):
                iy = cy % ncell[1] if ywrap else cy
                for cz in range(z0, z1 + 1):
                    iz = cz % ncell[2] if zwrap else cz
                    cell = (ix * ncell[1] + iy) * ncell[2] + iz
                    for slot in range(cell_start[cell], cell_start[cell + 1]):
                        dx = _wrap(xq - sorted_positions[slot, 0], box[0], periodic)
                        dy = _wrap(yq - sorted_positions[slot, 1], box[1], periodic)
                        dz = _wrap(zq - sorted_positions[slot, 2], box[2], periodic)
                        r2 = dx * dx + dy * dy + dz * dz
                        if r2 >= radius2:
                            if reach <= 0.0:
                                continue
                            other = sorted_radii[slot]
                            if r2 >= other * other:
                                continue
                        particle = order[slot]
                        if particle == skip:
                            continue
                        if action == ACTION_COUNT:
                            found += 1
                        elif action == ACTION_FILL:
                            indices[cursor] = particle
                            cursor += 1
                        else:
                            total += sorted_masses[slot] * w(np.sqrt(r2) / radius)
        if action == ACTION_COUNT:
            result[q] = found
        elif action == ACTION_DENSITY:
            result[q] = total / (radius2 * radius)
        else:
            # Sorted rows make the lists reproducible and the symmetric merge simple.
            indices[offsets[q] : offsets[q + 1]].sort()


@numba.njit(cache=True)
def transpose_count(offsets, indices, n):
    """Number of entries per column of a CSR pattern with ``n`` columns."""
    counts = np.zeros(n, dtype=np.int64)
    for k in range(indices.size):
        counts[indices[k]] += 1
    return counts


@numba.njit(cache=True)
def transpose_fill(offsets, indices, transposed_offsets, transposed_indices):
    """Fill the transpose of a CSR pattern; its rows come out sorted."""
    cursor = transposed_offsets[:-1].copy()
    for row in range(offsets.size - 1):
        for k in range(offsets[row], offsets[row + 1]):
            column = indices[k]
            transposed_indices[cursor[column]] = row
            cursor[column] += 1


@numba.njit(parallel=True, cache=True)
def union_count(a_offsets, a_indices, b_offsets, b_indices, counts):
    """Size of the union of row ``i`` of two sorted CSR patterns, per row."""
    for row in numba.prange(a_offsets.size - 1):
        ia = a_offsets[row]
        ib = b_offsets[row]
        ea = a_offsets[row + 1]
        eb = b_offsets[row + 1]
        found = 0
        while ia < ea or ib < eb:
            if ib >= eb or (ia < ea and a_indices[ia] < b_indices[ib]):
                ia += 1
            elif ia >= ea or b_indices[ib] < a_indices[ia]:
                ib += 1
            else:
                ia += 1
                ib += 1
            found += 1
        counts[row] = found


@numba.njit(parallel=True, cache=True)
def union_fill(a_offsets, a_indices, b_offsets, b_indices, offsets, indices):
    """Write the sorted union of row ``i`` of two sorted CSR patterns."""
    for row in numba.prange(a_offsets.size - 1):
        ia = a_offsets[row]
        ib = b_offsets[row]
        ea = a_offsets[row + 1]
        eb = b_offsets[row + 1]
        cursor = offsets[row]
        while ia < ea or ib < eb:
            if ib >= eb or (ia < ea and a_indices[ia] < b_indices[ib]):
                indices[cursor] = a_indices[ia]
                ia += 1
            elif ia >= ea or b_indices[ib] < a_indices[ia]:
                indices[cursor] = b_indices[ib]
                ib += 1
            else:
                indices[cursor] = a_indices[ia]
                ia += 1
                ib += 1
            cursor += 1
