"""Compiled kernels of the multi-level deposit: cell-average corrections and prolongation.

Fields are float64 arrays of 3 dimensions (a 2D field is passed as ``(n0, n1, 1)``),
values per unit area or volume. All operations conserve the sum of the field exactly
(to rounding):

* :func:`smooth_axis` adds ``coef`` times the discrete second difference along one
  axis in flux form (zero flux through the ends unless periodic). With ``coef = 1/24``
  it turns point samples of a smooth field into cell averages to fourth order, with
  ``-1/24`` cell averages into point samples; such a sharpening flux takes at most
  half of the value of the cell it draws from (of the pair's sign), so no cell
  changes sign.
* :func:`prolong_2d` / :func:`prolong_3d` refine cell averages by a factor ``2^l`` per
  axis with a conservative tensor-product polynomial reconstruction (``width`` cells
  per axis, cross terms included; :func:`child_weights`): the children of a cell
  average exactly to it. Where a reconstruction would change the sign of the
  parent's value (the steep edge of a kernel), the children are blended towards the
  parent just enough to keep the sign (Zhang-Shu positivity limiter), which keeps the
  parent's sum.

Indices: a parent's lattice row ``I`` is unwrapped; the coarse array holds lattice rows
``[r0, r0 + rows)`` (or the whole periodic lattice when ``wrap0``); its children are the
fine rows ``origin0 + I * f + a``, written into buffer row ``origin0 + I * f + a - b0``
when that lies in the buffer. Columns (and planes) span the whole lattice.
"""

from __future__ import annotations

import numba
import numpy as np

from sphooc.sph.threads import thread_share, threaded

__all__ = ["child_weights", "prolong_2d", "prolong_3d", "smooth_axis"]


def child_weights(factor: int, width: int = 3) -> np.ndarray:
    """Weights of the 1D conservative polynomial reconstruction, shape ``(factor, width)``.

    Child ``a`` of a cell (sub-interval ``[a, a + 1] / factor`` of the parent, centred on
    0 with width 1) has the average ``sum_s w[a, s] * mean[s - width // 2]`` of the
    polynomial of degree ``width - 1`` whose averages over the ``width`` cells centred on
    the parent are the given ones. Each row sums to 1; the children's mean of column
    ``s`` is 1 for the parent and 0 for the others (conservation).
    """
    radius = width // 2
    cells = np.arange(-radius, radius + 1, dtype=np.float64)
    powers = np.arange(width)

    def moments(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        # Mean of x^p over [lo, hi] for every power p: shape (len(lo), width).
        return (hi[:, None] ** (powers + 1) - lo[:, None] ** (powers + 1)) / (
            (powers + 1) * (hi - lo)[:, None]
        )

    cell_moments = moments(cells - 0.5, cells + 0.5)  # (width cells, width powers)
    edges = np.arange(factor + 1) / factor - 0.5
    child_moments = moments(edges[:-1], edges[1:])  # (factor, width powers)
    weights = child_moments @ np.linalg.inv(cell_moments)
    # Make the children's column means exactly 1 (parent) and 0 (the others).
    target = np.zeros(width)
    target[radius] = factor
    weights -= (weights.sum(axis=0) - target) / factor
    return weights


# The fields are finite (checked inputs), so NaN/inf semantics are not needed; with them
# off, LLVM turns the limiter's min/max into selects. No reassociation: the sums keep
# their order, so the result is the same to the bit.
@numba.njit(cache=True, nogil=True, fastmath={"nnan", "ninf"}, error_model="numpy")
def smooth_axis_share(src, dst, axis, periodic, coef, thread, threads):  # pragma: no cover
    """``dst = src + coef * (second difference of src along axis)``, conservative."""
    n0, n1, n2 = src.shape
    # One loop nest per axis, the neighbours' indices found once per row or column
    # (no modulo per cell), so that the innermost loop runs over contiguous cells.
    if axis == 0:
        share_lo, share_hi = thread_share(0, n0, thread, threads)
        for i in range(share_lo, share_hi):
            below = _neighbour(np.int64(i), -1, n0, periodic)
            above = _neighbour(np.int64(i), 1, n0, periodic)
            for j in range(n1):
                for k in range(n2):
                    c = src[i, j, k]
                    lo = src[below, j, k] if below >= 0 else c
                    hi = src[above, j, k] if above >= 0 else c
                    dst[i, j, k] = _smoothed(c, lo, hi, coef)
    elif axis == 1:
        share_lo, share_hi = thread_share(0, n0, thread, threads)
        for i in range(share_lo, share_hi):
            for j in range(n1):
                below = _neighbour(np.int64(j), -1, n1, periodic)
                above = _neighbour(np.int64(j), 1, n1, periodic)
                for k in range(n2):
                    c = src[i, j, k]
                    lo = src[i, below, k] if below >= 0 else c
                    hi = src[i, above, k] if above >= 0 else c
                    dst[i, j, k] = _smoothed(c, lo, hi, coef)
    else:
        share_lo, share_hi = thread_share(0, n0, thread, threads)
        for i in range(share_lo, share_hi):
            for j in range(n1):
                for k in range(n2):
                    below = _neighbour(np.int64(k), -1, n2, periodic)
                    above = _neighbour(np.int64(k), 1, n2, periodic)
                    c = src[i, j, k]
                    lo = src[i, j, below] if below >= 0 else c
                    hi = src[i, j, above] if above >= 0 else c
                    dst[i, j, k] = _smoothed(c, lo, hi, coef)


smooth_axis = threaded(smooth_axis_share)


@numba.njit(cache=True, inline="always")
def _neighbour(m, step, n, periodic):  # pragma: no cover - compiled
    # Index of the neighbour of m at m + step (step = +-1) along an axis of n cells;
    # -1 where there is none (an end of a non-periodic axis).
    q = m + step
    if q < 0:
        return n - 1 if periodic else -1
    if q >= n:
        return 0 if periodic else -1
    return q


@numba.njit(cache=True, inline="always")
def _smoothed(c, lo, hi, coef):  # pragma: no cover - compiled
    # A cell plus what flows in through its two faces (hi first: the order of the sum
    # is part of the result, to the bit).
    return c + _flux(c, hi, coef) + _flux(c, lo, coef)


@numba.njit(cache=True, inline="always")
def _flux(a, b, coef):  # pragma: no cover - compiled
    # What cell a receives through its face with cell b; antisymmetric, so the sum is
    # kept. Sharpening (coef < 0) is limited so that no cell changes sign: between cells
    # of one sign (that of a + b) a flux takes at most half of the donor's value. Written
    # without branches on the data (a sign factor and a clamp), so that it vectorises.
    f = coef * (b - a)
    if coef < 0.0:
        sign = 1.0 if a + b >= 0.0 else -1.0
        donor = 0.5 * max(sign * a, 0.0)
        receiver = 0.5 * max(sign * b, 0.0)
        return sign * min(max(sign * f, -donor), receiver)
    return f


@numba.njit(cache=True, inline="always")
def _coarse_row(ii, r0, rows, wrap0, m0):  # pragma: no cover - compiled
    # Array row of unwrapped lattice row ii, or -1 when the array does not hold it.
    if wrap0:
        return ii % m0
    r = ii - r0
    if r < 0 or r >= rows:
        return -1
    return r


@numba.njit(cache=True, inline="always")
def _limit(parent, lo, hi):  # pragma: no cover - compiled
    # Blend factor towards the parent that keeps every child of the parent's sign.
    if parent > 0.0:
        if lo < 0.0:
            return parent / (parent - lo)
    elif parent < 0.0:
        if hi > 0.0:
            return parent / (parent - hi)
    else:
        return 0.0
    return 1.0


@numba.njit(cache=True)
def _stencil_columns(m, width, periodic):  # pragma: no cover - compiled
    # Lattice column of entry d of the stencil centred on column J, for every J: found
    # once per call instead of a modulo (or two bounds tests) per entry per cell; -1
    # outside a non-periodic lattice (the entry is then zero).
    radius = width // 2
    columns = np.empty((m, width), dtype=np.int64)
    for big in range(m):
        for d in range(width):
            q = big + d - radius
            if periodic:
                columns[big, d] = q % m
            elif q >= 0 and q < m:
                columns[big, d] = q
            else:
                columns[big, d] = -1
    return columns


@numba.njit(cache=True, nogil=True, error_model="numpy")
def prolong_2d_share(
    coarse, r0, wrap0, m0, periodic1, factor, origin0, origin1, lo0, hi0, wx, buf, b0, n1,
    thread,
    threads,
):  # pragma: no cover - compiled  # fmt: skip
    """Add the refined children of lattice rows ``[lo0, hi0]`` into ``buf`` (2D)."""
    rows, m1 = coarse.shape[0], coarse.shape[1]
    nb = buf.shape[0]
    f = factor
    width = wx.shape[1]
    radius = width // 2
    columns = _stencil_columns(m1, width, periodic1)
    share_lo, share_hi = thread_share(0, hi0 - lo0 + 1, thread, threads)
    for idx in range(share_lo, share_hi):
        big_i = lo0 + np.int64(idx)
        stencil = np.zeros((width, width))
        t = np.empty((width, f))
        child = np.empty((f, f))
        rr = np.empty(width, dtype=np.int64)
        for di in range(width):
            rr[di] = _coarse_row(big_i + di - radius, r0, rows, wrap0, m0)
        fine_row0 = origin0 + big_i * f - b0
        if fine_row0 + f <= 0 or fine_row0 >= nb or rr[radius] < 0:
            continue
        for big_j in range(m1):
            nonzero = False
            for di in range(width):
                for dj in range(width):
                    jj = columns[big_j, dj]
                    v = 0.0
                    if rr[di] >= 0 and jj >= 0:
                        v = coarse[rr[di], jj, 0]
                    stencil[di, dj] = v
                    if v != 0.0:
                        nonzero = True
            if not nonzero:
                continue
            for di in range(width):
                for b in range(f):
                    acc = 0.0
                    for dj in range(width):
                        acc += wx[b, dj] * stencil[di, dj]
                    t[di, b] = acc
            lo = np.inf
            hi = -np.inf
            for a in range(f):
                for b in range(f):
                    v = 0.0
                    for di in range(width):
                        v += wx[a, di] * t[di, b]
                    child[a, b] = v
                    lo = min(lo, v)
                    hi = max(hi, v)
            parent = stencil[radius, radius]
            theta = _limit(parent, lo, hi)
            col0 = origin1 + big_j * f
            for a in range(f):
                br = fine_row0 + a
                if br < 0 or br >= nb:
                    continue
                for b in range(f):
                    col = col0 + b
                    if col >= 0 and col < n1:
                        buf[br, col, 0] += parent + theta * (child[a, b] - parent)


prolong_2d = threaded(prolong_2d_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def prolong_3d_share(
    coarse, r0, wrap0, m0, periodic12, factor, origin0, origin1, origin2, lo0, hi0, wx, buf,
    b0, n1, n2,
    thread,
    threads,
):  # pragma: no cover - compiled  # fmt: skip
    """Add the refined children of lattice rows ``[lo0, hi0]`` into ``buf`` (3D)."""
    rows, m1, m2 = coarse.shape
    nb = buf.shape[0]
    f = factor
    width = wx.shape[1]
    radius = width // 2
    columns = _stencil_columns(m1, width, periodic12)
    depths = _stencil_columns(m2, width, periodic12)
    share_lo, share_hi = thread_share(0, hi0 - lo0 + 1, thread, threads)
    for idx in range(share_lo, share_hi):
        big_i = lo0 + np.int64(idx)
        stencil = np.zeros((width, width, width))
        t1 = np.empty((width, width, f))
        t2 = np.empty((width, f, f))
        child = np.empty((f, f, f))
        rr = np.empty(width, dtype=np.int64)
        for di in range(width):
            rr[di] = _coarse_row(big_i + di - radius, r0, rows, wrap0, m0)
        fine_row0 = origin0 + big_i * f - b0
        if fine_row0 + f <= 0 or fine_row0 >= nb or rr[radius] < 0:
            continue
        for big_j in range(m1):
            for big_k in range(m2):
                nonzero = False
                for di in range(width):
                    for dj in range(width):
                        jj = columns[big_j, dj]
                        for dk in range(width):
                            kk = depths[big_k, dk]
                            v = 0.0
                            if rr[di] >= 0 and jj >= 0 and kk >= 0:
                                v = coarse[rr[di], jj, kk]
                            stencil[di, dj, dk] = v
                            if v != 0.0:
                                nonzero = True
                if not nonzero:
                    continue
                for di in range(width):
                    for dj in range(width):
                        for c in range(f):
                            acc = 0.0
                            for dk in range(width):
                                acc += wx[c, dk] * stencil[di, dj, dk]
                            t1[di, dj, c] = acc
                for di in range(width):
                    for b in range(f):
                        for c in range(f):
                            acc = 0.0
                            for dj in range(width):
                                acc += wx[b, dj] * t1[di, dj, c]
                            t2[di, b, c] = acc
                lo = np.inf
                hi = -np.inf
                for a in range(f):
                    for b in range(f):
                        for c in range(f):
                            v = 0.0
                            for di in range(width):
                                v += wx[a, di] * t2[di, b, c]
                            child[a, b, c] = v
                            lo = min(lo, v)
                            hi = max(hi, v)
                parent = stencil[radius, radius, radius]
                theta = _limit(parent, lo, hi)
                col0 = origin1 + big_j * f
                dep0 = origin2 + big_k * f
                for a in range(f):
                    br = fine_row0 + a
                    if br < 0 or br >= nb:
                        continue
                    for b in range(f):
                        col = col0 + b
                        if col < 0 or col >= n1:
                            continue
                        for c in range(f):
                            dep = dep0 + c
                            if dep >= 0 and dep < n2:
                                buf[br, col, dep] += parent + theta * (child[a, b, c] - parent)


prolong_3d = threaded(prolong_3d_share)
