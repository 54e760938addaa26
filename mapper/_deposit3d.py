"""Compiled 3D SPH binning (classical and S-normed).

One compiled function per SPH kernel, made by :func:`deposit_kernel_3d` on first use,
with the kernel's number and 3D normalisation as closure constants, so that the shape
(:func:`sphooc.sph.kernels.kernel_shape`) folds to that kernel.
Same conventions as :mod:`mapper._deposit2d`: cell units with centres at ``i + 0.5``,
flat thread-private ``scratch`` of ``threads x rows x ny x nz`` for the rows
``[row_lo, row_hi)`` of the full grid, values are amount per unit volume.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from sphooc.mapper._deposit2d import (
    BUFFER,
    CHUNK,
    FASTMATH,
    MODE_SNSB,
    S_MIN,
    SIDE,
    add_line,
    cell_extent,
    line_chord,
)
from sphooc.sph.kernels import Kernel, kernel_shape, per_kernel

__all__ = ["deposit_kernel_3d"]

#: Lines along axis 2 of one particle's support kept per thread with its kernel values.
LINES = 1 << 14


def _make(kernel: Kernel) -> Callable[..., None]:
    """The compiled 3D binning function for ``kernel`` (through :func:`deposit_kernel_3d`)."""
    # Plain constants only in the closure: the function is then cached on disk per kernel.
    index = kernel.index
    norm = kernel.norm(3)

    @numba.njit(cache=True, nogil=True, fastmath=FASTMATH, error_model="numpy")
    def deposit(
        pos, hsml, amounts, s_in, s_out, scratch,
        x0, y0, z0, dx, dy, dz, nx, ny, nz, periodic,
        row_lo, row_hi, mode, have_s, do_deposit, do_s_out, t, threads,
    ):  # fmt: skip
        n = pos.shape[0]
        rows = row_hi - row_lo
        plane = ny * nz
        cell_volume = dx * dy * dz
        n_units = (n + CHUNK - 1) // CHUNK
        # This thread's buffers for one particle: its kernel values (pass 1 fills them,
        # pass 2 scatters them), the first cell, length and q^2 offset of each of
        # its lines along axis 2, and its q^2 offsets along axis 2.
        weights = np.empty(BUFFER)
        line_first = np.empty(LINES, dtype=np.int64)
        line_cells = np.empty(LINES, dtype=np.int64)
        line_q2 = np.empty(LINES)
        column_q2 = np.empty(SIDE)
        base = t * rows * plane
        for unit in range(t, n_units, threads):
            for p in range(unit * CHUNK, min(n, (unit + 1) * CHUNK)):
                H = hsml[p]
                px = (pos[p, 0] - x0) / dx
                py = (pos[p, 1] - y0) / dy
                pz = (pos[p, 2] - z0) / dz
                if periodic:
                    px = px - nx * math.floor(px / nx)
                    py = py - ny * math.floor(py / ny)
                    pz = pz - nz * math.floor(pz / nz)
                    if px >= nx:
                        px = 0.0
                    if py >= ny:
                        py = 0.0
                    if pz >= nz:
                        pz = 0.0
                hx = H / dx
                hy = H / dy
                hz = H / dz
                cut = False
                inside = True
                if not periodic:
                    cut = (
                        px - hx < 0.0 or px + hx > nx or py - hy < 0.0 or py + hy > ny
                        or pz - hz < 0.0 or pz + hz > nz
                    )  # fmt: skip
                    inside = (
                        px >= 0.0 and px <= nx and py >= 0.0 and py <= ny
                        and pz >= 0.0 and pz <= nz
                    )  # fmt: skip
                ci = min(int(px), nx - 1) if inside else -1
                cj = min(int(py), ny - 1) if inside else -1
                ck = min(int(pz), nz - 1) if inside else -1
                amount = amounts[p]
                if (
                    mode == MODE_SNSB and not cut and not do_s_out
                    and hx < 0.5 and hy < 0.5 and hz < 0.5
                ):  # fmt: skip
                    # At most the containing cell's centre lies in the support.
                    if do_deposit and ci >= row_lo and ci < row_hi:
                        cell = base + (ci - row_lo) * plane + cj * nz + ck
                        scratch[cell] += amount / cell_volume
                    continue
                inv_hx = 1.0 / hx
                inv_hy = 1.0 / hy
                inv_hz = 1.0 / hz
                ilo, ihi = cell_extent(px, hx, nx, periodic)
                jlo0, jhi0 = cell_extent(py, hy, ny, periodic)
                klo0, khi0 = cell_extent(pz, hz, nz, periodic)
                n_rows = ihi - ilo + 1
                n_columns = jhi0 - jlo0 + 1
                n_depth = khi0 - klo0 + 1
                need_s = not have_s and (mode == MODE_SNSB or do_s_out)
                s_raw = 1.0
                if have_s:
                    s_raw = s_in[p]
                count = 0
                buffered = (
                    n_rows >= 0 and n_columns >= 0 and n_depth >= 0 and n_depth <= SIDE
                    and n_rows * n_columns <= LINES
                )  # fmt: skip
                if buffered:
                    # Each line's extent along axis 2 in its own loop.
                    for a in range(n_rows):
                        du = (ilo + a + 0.5 - px) * inv_hx
                        cu = du * du
                        for b in range(n_columns):
                            line = np.uint64(a * n_columns + b)
                            dv = (jlo0 + b + 0.5 - py) * inv_hy
                            cv = cu + dv * dv
                            line_q2[line] = cv
                            count += line_chord(line_first, line_cells, line, cv, pz, hz,
                                                nz, periodic)
                    buffered = count <= BUFFER
                if buffered:
                    for c in range(n_depth):
                        dw = (klo0 + c + 0.5 - pz) * inv_hz
                        column_q2[np.uint64(c)] = dw * dw
                    # q^2 line after line into one flat buffer, then the kernel in
                    # one long loop, in place (it vectorises, square roots included).
                    filled = 0
                    for line in range(n_rows * n_columns):
                        ul = np.uint64(line)
                        cells = line_cells[ul]
                        cv = line_q2[ul]
                        first = np.uint64(line_first[ul] - klo0)
                        start = np.uint64(filled)
                        for m in range(cells):
                            um = np.uint64(m)
                            weights[start + um] = cv + column_q2[first + um]
                        filled += cells
                    for m in range(count):
                        um = np.uint64(m)
                        weights[um] = kernel_shape(index, 3, math.sqrt(weights[um]))
                    if need_s:
                        total = 0.0
                        for m in range(count):
                            total += weights[np.uint64(m)]
                        s_raw = total * norm * cell_volume / (H * H * H)
                elif need_s:
                    # Too large to buffer: the kernel sum on the fly.
                    total = 0.0
                    for i in range(ilo, ihi + 1):
                        du = (i + 0.5 - px) * inv_hx
                        cu = du * du
                        if cu >= 1.0:
                            continue
                        jlo, jhi = cell_extent(py, math.sqrt(1.0 - cu) * hy, ny, periodic)
                        for j in range(jlo, jhi + 1):
                            dv = (j + 0.5 - py) * inv_hy
                            cv = cu + dv * dv
                            if cv >= 1.0:
                                continue
                            klo, khi = cell_extent(pz, math.sqrt(1.0 - cv) * hz, nz,
                                                   periodic)
                            offset = klo + 0.5 - pz
                            for m in range(khi - klo + 1):
                                dw = (offset + m) * inv_hz
                                total += kernel_shape(index, 3, math.sqrt(cv + dw * dw))
                    s_raw = total * norm * cell_volume / (H * H * H)
                if do_s_out:
                    s_out[p] = s_raw
                if not do_deposit:
                    continue
                coef = norm * amount / (H * H * H)
                if mode == MODE_SNSB:
                    if s_raw < S_MIN and inside:
                        if ci >= row_lo and ci < row_hi:
                            cell = base + (ci - row_lo) * plane + cj * nz + ck
                            scratch[cell] += amount / cell_volume
                        continue
                    if not cut:
                        coef = coef / s_raw
                if buffered:
                    source = 0
                    for a in range(n_rows):
                        i = ilo + a
                        r = i % nx if periodic else i
                        if r < row_lo or r >= row_hi:
                            for b in range(n_columns):
                                source += line_cells[np.uint64(a * n_columns + b)]
                            continue
                        slab_row = base + (r - row_lo) * plane
                        for b in range(n_columns):
                            ul = np.uint64(a * n_columns + b)
                            cells = line_cells[ul]
                            if cells == 0:
                                continue
                            first = source
                            source += cells
                            j = jlo0 + b
                            jj = j % ny if periodic else j
                            add_line(scratch, slab_row + jj * nz, nz, periodic,
                                     line_first[ul], cells, weights, first, coef)
                    continue
                for i in range(ilo, ihi + 1):
                    r = i % nx if periodic else i
                    if r < row_lo or r >= row_hi:
                        continue
                    du = (i + 0.5 - px) * inv_hx
                    cu = du * du
                    if cu >= 1.0:
                        continue
                    jlo, jhi = cell_extent(py, math.sqrt(1.0 - cu) * hy, ny, periodic)
                    slab_row = base + (r - row_lo) * plane
                    for j in range(jlo, jhi + 1):
                        dv = (j + 0.5 - py) * inv_hy
                        cv = cu + dv * dv
                        if cv >= 1.0:
                            continue
                        klo, khi = cell_extent(pz, math.sqrt(1.0 - cv) * hz, nz, periodic)
                        jj = j % ny if periodic else j
                        line = slab_row + jj * nz
                        k = klo
                        while k <= khi:
                            kk0 = k % nz if periodic else k
                            run = min(khi - k + 1, nz - kk0)
                            start = np.uint64(line + kk0)
                            offset = k + 0.5 - pz
                            for m in range(run):
                                dw = (offset + m) * inv_hz
                                w = kernel_shape(index, 3, math.sqrt(cv + dw * dw))
                                scratch[start + np.uint64(m)] += coef * w
                            k += run

    return deposit


#: ``deposit_kernel_3d(name)``: the compiled 3D binning function for a kernel name (built
#: once per kernel, then kept).
deposit_kernel_3d = per_kernel(_make)

