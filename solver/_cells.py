"""Compiled operations on CSR neighbour patterns behind :mod:`solver.neighbours`.

Transposing a pattern and merging two sorted patterns row by row are what turns gather
lists (``|x_ij| < H_i``) into symmetric ones (``|x_ij| < max(H_i, H_j)``). The searches
themselves live in :mod:`solver._tree`.
"""

from __future__ import annotations

import numba
import numpy as np

from sphooc.sph.threads import thread_share, threaded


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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def union_count_share(a_offsets, a_indices, b_offsets, b_indices, counts, thread, threads):
    """Size of the union of row ``i`` of two sorted CSR patterns, per row."""
    share_lo, share_hi = thread_share(0, a_offsets.size - 1, thread, threads)
    for row in range(share_lo, share_hi):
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


union_count = threaded(union_count_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def union_fill_share(
    a_offsets, a_indices, b_offsets, b_indices, offsets, indices, thread, threads
):
    """Write the sorted union of row ``i`` of two sorted CSR patterns."""
    share_lo, share_hi = thread_share(0, a_offsets.size - 1, thread, threads)
    for row in range(share_lo, share_hi):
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


union_fill = threaded(union_fill_share)
