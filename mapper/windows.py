"""Mass-assignment window functions NGP, CIC and TSC (Hockney & Eastwood 1981).

Standard names (the seed's eq. VI-10 and VI-11 swap the last two):

* NGP, nearest grid point: the whole amount into the containing cell;
* CIC, cloud in cell: the linear window ``1 - |x|`` (2 cells per axis);
* TSC, triangular shaped cloud: the quadratic window ``3/4 - x^2`` for ``|x| < 1/2``,
  ``(3/2 - |x|)^2 / 2`` for ``1/2 <= |x| < 3/2`` (3 cells per axis),

with ``x`` the distance from a cell centre in cells. The weights of each particle sum to
one, so every window conserves the amounts exactly when the particle's window lies
inside the grid or the box is periodic; weight falling outside a non-periodic grid is
dropped. The smoothing lengths play no part.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sphooc.sph.threads import threaded

__all__ = ["WINDOW_DEGREES", "window_weights"]

#: Window name to the degree of its piecewise polynomial (cells per axis minus one).
#: Its Fourier transform falls as sinc^(degree + 1) per axis (analysis.power's orders).
WINDOW_DEGREES: dict[str, int] = {"ngp": 0, "cic": 1, "tsc": 2}

_CHUNK = 2048


@numba.njit(cache=True, inline="always")
def _axis_weights(u: float, order: int) -> tuple[int, float, float, float]:
    """First cell index and up to three weights of one particle along one axis."""
    if order == 0:
        return math.floor(u), 1.0, 0.0, 0.0
    if order == 1:
        i = math.floor(u - 0.5)
        d = u - 0.5 - i
        return i, 1.0 - d, d, 0.0
    i = math.floor(u)
    d = u - (i + 0.5)
    return i - 1, 0.5 * (0.5 - d) * (0.5 - d), 0.75 - d * d, 0.5 * (0.5 + d) * (0.5 + d)


def window_weights(name: str, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cell indices and weights of a window along one axis (for tests and diagnostics).

    Parameters
    ----------
    name : str
        ``"ngp"``, ``"cic"`` or ``"tsc"``.
    u : numpy.ndarray, shape (N,)
        Positions in cell units (cell ``i`` spans ``[i, i + 1)``).

    Returns
    -------
    first : numpy.ndarray of int64, shape (N,)
        Index of the first cell touched.
    weights : numpy.ndarray, shape (N, order + 1)
        Weights of the cells ``first, first + 1, ...``; each row sums to one.
    """
    order = WINDOW_DEGREES[name]
    first = np.empty(u.size, dtype=np.int64)
    weights = np.empty((u.size, 3))
    _weights_loop(np.ascontiguousarray(u, dtype=np.float64), order, first, weights)
    return first, weights[:, : order + 1]


@numba.njit(cache=True)
def _weights_loop(u, order, first, weights):  # pragma: no cover - compiled
    for p in range(u.size):
        i, a, b, c = _axis_weights(u[p], order)
        first[p] = i
        weights[p, 0] = a
        weights[p, 1] = b
        weights[p, 2] = c


@numba.njit(cache=True, nogil=True, error_model="numpy")
def deposit_window_2d_share(
    pos, amounts, scratch, order,
    ax0, ax1, x0, y0, dx, dy, nx, ny, periodic,
    use_los, los_axis, los_lo, los_hi, row_lo, row_hi, t, threads,
):  # fmt: skip
    """Add window-assigned amounts per unit area into ``scratch`` (threads, rows, ny)."""
    n = pos.shape[0]
    rows = row_hi - row_lo
    inv_area = 1.0 / (dx * dy)
    n_units = (n + _CHUNK - 1) // _CHUNK
    base = t * rows * ny
    for unit in range(t, n_units, threads):
        for p in range(unit * _CHUNK, min(n, (unit + 1) * _CHUNK)):
            if use_los and not periodic:
                z = pos[p, los_axis]
                if not (z >= los_lo and z < los_hi):
                    continue
            px = (pos[p, ax0] - x0) / dx
            py = (pos[p, ax1] - y0) / dy
            if not periodic and order == 0:
                # The upper box face belongs to the last cell, as in SNSB.
                if px == nx:
                    px = nx - 0.5
                if py == ny:
                    py = ny - 0.5
            i0, a0, a1, a2 = _axis_weights(px, order)
            j0, b0, b1, b2 = _axis_weights(py, order)
            value = amounts[p] * inv_area
            for a in range(order + 1):
                i = i0 + a
                if periodic:
                    i = i % nx
                if i < row_lo or i >= row_hi:
                    continue
                wa = a0 if a == 0 else (a1 if a == 1 else a2)
                for b in range(order + 1):
                    j = j0 + b
                    if periodic:
                        j = j % ny
                    elif j < 0 or j >= ny:
                        continue
                    wb = b0 if b == 0 else (b1 if b == 1 else b2)
                    scratch[base + (i - row_lo) * ny + j] += value * wa * wb


deposit_window_2d = threaded(deposit_window_2d_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def deposit_window_3d_share(
    pos, amounts, scratch, order,
    x0, y0, z0, dx, dy, dz, nx, ny, nz, periodic, row_lo, row_hi, t, threads,
):  # fmt: skip
    """Add window-assigned amounts per unit volume into ``scratch`` (threads, rows, ny, nz)."""
    n = pos.shape[0]
    rows = row_hi - row_lo
    plane = ny * nz
    inv_volume = 1.0 / (dx * dy * dz)
    n_units = (n + _CHUNK - 1) // _CHUNK
    base = t * rows * plane
    for unit in range(t, n_units, threads):
        for p in range(unit * _CHUNK, min(n, (unit + 1) * _CHUNK)):
            px = (pos[p, 0] - x0) / dx
            py = (pos[p, 1] - y0) / dy
            pz = (pos[p, 2] - z0) / dz
            if not periodic and order == 0:
                if px == nx:
                    px = nx - 0.5
                if py == ny:
                    py = ny - 0.5
                if pz == nz:
                    pz = nz - 0.5
            i0, a0, a1, a2 = _axis_weights(px, order)
            j0, b0, b1, b2 = _axis_weights(py, order)
            k0, c0, c1, c2 = _axis_weights(pz, order)
            value = amounts[p] * inv_volume
            for a in range(order + 1):
                i = i0 + a
                if periodic:
                    i = i % nx
                if i < row_lo or i >= row_hi:
                    continue
                wa = a0 if a == 0 else (a1 if a == 1 else a2)
                for b in range(order + 1):
                    j = j0 + b
                    if periodic:
                        j = j % ny
                    elif j < 0 or j >= ny:
                        continue
                    wab = wa * (b0 if b == 0 else (b1 if b == 1 else b2))
                    for c in range(order + 1):
                        k = k0 + c
                        if periodic:
                            k = k % nz
                        elif k < 0 or k >= nz:
                            continue
                        wc = c0 if c == 0 else (c1 if c == 1 else c2)
                        cell = base + (i - row_lo) * plane + j * nz + k
                        scratch[cell] += value * wab * wc


deposit_window_3d = threaded(deposit_window_3d_share)
