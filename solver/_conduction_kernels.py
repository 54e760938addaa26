"""Compiled pair loops of the implicit conduction operator (eq. VIII-47/48 of the seed).

The pair coefficient, symmetric in i and j,

    K_ij = -dt V_i V_j (x^T (A_i + A_j) x / |x|^2) F_ij,   V = m / rho,
    F_ij = (dw(r / H_i) / H_i^4 + dw(r / H_j) / H_j^4) / (2 r),

(``x = x_i - x_j``, ``grad_i W_ij = F_ij x`` with the kernel gradient averaged over both
supports so that K_ij = K_ji exactly) is recomputed from positions on every use: the
matrix is never stored. ``A`` holds the six independent components of each particle's
(tilde) conduction tensor divided by c_v, in the order xx, yy, zz, xy, xz, yz.

The loops work on one block of the neighbour index array at a time (entries
``[block_start, block_start + block.size)``), so the index array may live in
out-of-core blocks whose boundaries split rows. The kernel comes in as its number
(``Kernel.index``), never as a compiled function, so that these loops compile once for
every kernel and are cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np

from sphooc.sph.kernels import kernel_dw
from sphooc.sph.threads import thread_share, threaded

ACTION_APPLY = 0  # out[i] += sum_j K_ij (x_i - x_j)
ACTION_DIAGONAL = 1  # out[i] += sum_j K_ij
ACTION_BACKWARD = 2  # out[i] += sum_j min(K_ij, 0) |x_i - x_j|: flux from cold to hot
ACTION_MAGNITUDE = 3  # out[i] += sum_j |K_ij| |x_i - x_j|
ACTION_COEFFICIENTS = 4  # coefficients[k - block_start] = K_ij of entry k


@numba.njit(cache=True, inline="always")
def _nearest(delta, box):
    if delta > 0.5 * box:
        return delta - box
    if delta < -0.5 * box:
        return delta + box
    return delta


@numba.njit(cache=True, inline="always")
def _pair_coefficient(kernel, i, j, positions, box, periodic, inverse_hsml, volume, tensors, dt):
    dx = positions[i, 0] - positions[j, 0]
    dy = positions[i, 1] - positions[j, 1]
    dz = positions[i, 2] - positions[j, 2]
    if periodic:
        # Positions lie in [0, box): one compare per axis finds the nearest image,
        # cheaper than a division and rounding, and exactly antisymmetric in i and j.
        dx = _nearest(dx, box[0])
        dy = _nearest(dy, box[1])
        dz = _nearest(dz, box[2])
    r2 = dx * dx + dy * dy + dz * dz
    if r2 == 0.0:
        return 0.0
    r = np.sqrt(r2)
    # Inverse supports: multiplications instead of four divisions per pair.
    inverse_i = inverse_hsml[i]
    inverse_j = inverse_hsml[j]
    qi = r * inverse_i
    qj = r * inverse_j
    gradient = 0.0
    if qi < 1.0:
        inverse2 = inverse_i * inverse_i
        gradient += kernel_dw(kernel, 3, qi) * (inverse2 * inverse2)
    if qj < 1.0:
        inverse2 = inverse_j * inverse_j
        gradient += kernel_dw(kernel, 3, qj) * (inverse2 * inverse2)
    if gradient == 0.0:
        return 0.0
    axx = tensors[i, 0] + tensors[j, 0]
    ayy = tensors[i, 1] + tensors[j, 1]
    azz = tensors[i, 2] + tensors[j, 2]
    axy = tensors[i, 3] + tensors[j, 3]
    axz = tensors[i, 4] + tensors[j, 4]
    ayz = tensors[i, 5] + tensors[j, 5]
    projection = (
        axx * dx * dx
        + ayy * dy * dy
        + azz * dz * dz
        + 2.0 * (axy * dx * dy + axz * dx * dz + ayz * dy * dz)
    )
    # x^T A x / r^2 times the mean gradient factor / (2 r); products grouped so that
    # K_ij and K_ji round identically.
    return -dt * (volume[i] * volume[j]) * (projection * gradient * 0.5 / (r2 * r))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pair_sums_share(
    action,
    kernel,
    x,
    out,
    coefficients,
    block,
    block_start,
    offsets,
    row_first,
    row_stop,
    positions,
    box,
    periodic,
    inverse_hsml,
    volume,
    tensors,
    dt,
    thread,
    threads,
):
    """Accumulate pair sums of rows ``[row_first, row_stop)`` over one index block.

    Parameters
    ----------
    action : int
        One of the ``ACTION_*`` constants of this module.
    kernel : int
        Kernel number (:attr:`sphooc.sph.kernels.Kernel.index`) of ``dw/dq``.
    x : (n,) float64
        Vector the operator acts on (specific energies for ``ACTION_BACKWARD``).
    out : (n,) float64
        Accumulator, added to.
    coefficients : (k,) float64
        Output of ``ACTION_COEFFICIENTS``, one per entry of the block.
    block : (k,) int64
        Neighbour indices ``indices[block_start : block_start + k]``.
    offsets : (n + 1,) int64
        CSR row starts of the full index array.
    positions : (n, 3) float64; box : (3,) float64; periodic : bool
    inverse_hsml, volume : (n,) float64
        Inverse support radii 1 / H and particle volumes m / rho.
    tensors : (n, 6) float64
        Conduction tensors over c_v (xx, yy, zz, xy, xz, yz).
    dt : float
        Time step.
    """
    block_stop = block_start + block.size
    share_lo, share_hi = thread_share(row_first, row_stop, thread, threads)
    for i in range(share_lo, share_hi):
        first = max(offsets[i], block_start)
        last = min(offsets[i + 1], block_stop)
        total = 0.0
        xi = x[i]
        for k in range(first, last):
            j = block[k - block_start]
            coefficient = _pair_coefficient(
                kernel, i, j, positions, box, periodic, inverse_hsml, volume, tensors, dt
            )
            if action == ACTION_APPLY:
                total += coefficient * (xi - x[j])
            elif action == ACTION_DIAGONAL:
                total += coefficient
            elif action == ACTION_BACKWARD:
                if coefficient < 0.0:
                    total += coefficient * abs(xi - x[j])
            elif action == ACTION_MAGNITUDE:
                total += abs(coefficient) * abs(xi - x[j])
            else:
                coefficients[k - block_start] = coefficient
        out[i] += total


pair_sums = threaded(pair_sums_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def gather_gradient_share(
    kernel,
    values,
    out,
    block,
    block_start,
    offsets,
    row_first,
    row_stop,
    positions,
    box,
    periodic,
    hsml,
    volume,
    thread,
    threads,
):
    """Accumulate the SPH gradient ``sum_j V_j (f_j - f_i) grad_i W(r_ij, H_i)`` (n, 3)."""
    block_stop = block_start + block.size
    share_lo, share_hi = thread_share(row_first, row_stop, thread, threads)
    for i in range(share_lo, share_hi):
        first = max(offsets[i], block_start)
        last = min(offsets[i + 1], block_stop)
        hi = hsml[i]
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for k in range(first, last):
            j = block[k - block_start]
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            if periodic:
                dx -= box[0] * np.rint(dx / box[0])
                dy -= box[1] * np.rint(dy / box[1])
                dz -= box[2] * np.rint(dz / box[2])
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r == 0.0 or r >= hi:
                continue
            h2 = hi * hi
            gradient = kernel_dw(kernel, 3, r / hi) / (h2 * h2 * r)
            weight = volume[j] * (values[j] - values[i]) * gradient
            gx += weight * dx
            gy += weight * dy
            gz += weight * dz
        out[i, 0] += gx
        out[i, 1] += gy
        out[i, 2] += gz


gather_gradient = threaded(gather_gradient_share)
