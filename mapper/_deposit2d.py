"""Compiled native-2D SPH binning (classical and S-normed) with projected kernels.

One compiled function per SPH kernel, made by :func:`deposit_kernel_2d` on first use: the
projected-kernel table is a closure constant of that function, which numba freezes into
the machine code (so LLVM knows it cannot alias the image and vectorises the gathers),
and which the on-disk cache keys on. Never build these per call.

Conventions inside the kernels: positions are turned into cell units ``p = (x - x0) / dx``
so that cell ``i`` has its centre at ``i + 0.5``; ``h = H / dx`` per axis; the image
accumulated is amount per unit area; ``scratch`` is flat, ``threads x rows x ny``, one
private image per thread for the rows ``[row_lo, row_hi)`` of the full grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from sphooc.mapper.kernels2d import TABLE_SIZE, projected_kernel_table
from sphooc.sph.kernels import Kernel, per_kernel
from sphooc.sph.threads import run_per_thread

__all__ = [
    "MODE_SNSB", "MODE_SPH", "S_MIN", "add_line", "call_kernel", "cell_extent",
    "deposit_kernel_2d", "line_chord",
]

#: Classical SPH binning (eq. VI-12): kernel values at cell centres, no S-normalisation.
MODE_SPH = 0
#: S-normed SPH binning (eq. VI-17, VI-21).
MODE_SNSB = 1
#: Particles whose discrete kernel sum S is below this go to their nearest cell.
S_MIN = 1e-4
#: Particles per work unit; units are dealt to threads round-robin to balance load.
CHUNK = 512
#: Kernel values of one particle kept per thread between the two passes (512 KiB); a
#: larger footprint is looked up twice instead.
BUFFER = 1 << 16
#: Rows and columns of a particle's support kept per thread with the buffer.
SIDE = 1 << 12
#: Unsigned one: index arithmetic stays unsigned, so numba adds no wrap-around test.
ONE = np.uint64(1)
#: Let LLVM reassociate and fuse floating-point operations so that the gathers and the S
#: sums vectorise; inputs are checked finite, so no NaN/inf semantics are needed.
FASTMATH = {"reassoc", "contract", "nsz", "arcp"}

@numba.njit(cache=True, inline="always")
def cell_extent(centre: float, half: float, n: int, periodic: bool) -> tuple[int, int]:
    """First and last cell whose centre ``i + 0.5`` lies within ``half`` of ``centre``.

    Clipped to ``[0, n - 1]`` unless periodic (then unwrapped indices are returned).
    """
    lo = math.ceil(centre - half - 0.5)
    hi = math.floor(centre + half - 0.5)
    if not periodic:
        lo = max(lo, 0)
        hi = min(hi, n - 1)
    return lo, hi


@numba.njit(cache=True, inline="always")
def line_chord(first, cells, line, q2, centre, half, n, periodic):  # pragma: no cover - compiled
    """Record the cells of a line of the support in ``first[line]`` and ``cells[line]``.

    The line lies at squared distance ``q2`` (in units of H^2) from the particle; its
    cells are those whose centres lie within the chord ``sqrt(1 - q2) * half`` of
    ``centre`` (:func:`cell_extent`). Returns how many there are (0 off the support).
    """
    first[line] = 0
    cells[line] = 0
    if q2 >= 1.0:
        return 0
    lo, hi = cell_extent(centre, math.sqrt(1.0 - q2) * half, n, periodic)
    count = max(hi - lo + 1, 0)
    first[line] = lo
    cells[line] = count
    return count


@numba.njit(cache=True, inline="always")
def add_line(scratch, line, n, periodic, lo, cells, weights, first, coef):  # pragma: no cover
    """``scratch[line + k] += coef * weights[first + k - lo]`` for the cells ``k`` of a line.

    The line's ``cells`` cells start at the unwrapped index ``lo`` of a line of ``n``
    cells at flat index ``line``; periodic indices wrap, in runs contiguous after wrapping.
    """
    k = lo
    while k < lo + cells:
        kk0 = k % n if periodic else k
        run = min(lo + cells - k, n - kk0)
        start = np.uint64(line + kk0)
        src = np.uint64(first + k - lo)
        for m in range(run):
            um = np.uint64(m)
            scratch[start + um] += coef * weights[src + um]
        k += run


def _make(kernel: Kernel) -> Callable[..., None]:
    """The compiled 2D binning function for ``kernel`` (through :func:`deposit_kernel_2d`)."""
    table = projected_kernel_table(kernel.name)
    scale = float(TABLE_SIZE)
    # sqrt(TABLE_SIZE): a column's (dv * root)^2 is dv^2 in table units, exactly (powers of 2).
    root = math.sqrt(scale)

    @numba.njit(cache=True, nogil=True, fastmath=FASTMATH, error_model="numpy")
    def deposit(
        pos, hsml, amounts, s_in, s_out, scratch,
        ax0, ax1, x0, y0, dx, dy, nx, ny, periodic,
        use_los, los_axis, los_lo, los_hi,
        row_lo, row_hi, mode, have_s, do_deposit, do_s_out, t, threads,
    ):  # fmt: skip
        n = pos.shape[0]
        rows = row_hi - row_lo
        cell_area = dx * dy
        n_units = (n + CHUNK - 1) // CHUNK
        # This thread's buffers for one particle: its kernel values (pass 1 fills them,
        # pass 2 scatters them, so each value is looked up once), the first column
        # and length of each of its rows, and its columns' offsets from the centre.
        weights = np.empty(BUFFER)
        row_first = np.empty(SIDE, dtype=np.int64)
        row_cells = np.empty(SIDE, dtype=np.int64)
        row_u = np.empty(SIDE)
        column_v = np.empty(SIDE)
        base = t * rows * ny
        for unit in range(t, n_units, threads):
            for p in range(unit * CHUNK, min(n, (unit + 1) * CHUNK)):
                if use_los and not periodic:
                    z = pos[p, los_axis]
                    if not (z >= los_lo and z < los_hi):
                        if do_s_out:
                            s_out[p] = 0.0
                        continue
                H = hsml[p]
                px = (pos[p, ax0] - x0) / dx
                py = (pos[p, ax1] - y0) / dy
                if periodic:
                    px = px - nx * math.floor(px / nx)
                    py = py - ny * math.floor(py / ny)
                    if px >= nx:
                        px = 0.0
                    if py >= ny:
                        py = 0.0
                hx = H / dx
                hy = H / dy
                cut = False
                inside = True
                if not periodic:
                    cut = px - hx < 0.0 or px + hx > nx or py - hy < 0.0 or py + hy > ny
                    inside = px >= 0.0 and px <= nx and py >= 0.0 and py <= ny
                ci = min(int(px), nx - 1) if inside else -1
                cj = min(int(py), ny - 1) if inside else -1
                amount = amounts[p]
                # SNSB with H < half a cell: at most the containing cell's centre lies
                # in the support, so the whole amount goes there; exact, not a shortcut.
                if mode == MODE_SNSB and not cut and not do_s_out and hx < 0.5 and hy < 0.5:
                    if do_deposit and ci >= row_lo and ci < row_hi:
                        scratch[base + (ci - row_lo) * ny + cj] += amount / cell_area
                    continue
                inv_hx = 1.0 / hx
                inv_hy = 1.0 / hy
                ilo, ihi = cell_extent(px, hx, nx, periodic)
                jlo0, jhi0 = cell_extent(py, hy, ny, periodic)
                need_s = not have_s and (mode == MODE_SNSB or do_s_out)
                s_raw = 1.0
                if have_s:
                    s_raw = s_in[p]
                n_rows = ihi - ilo + 1
                n_columns = jhi0 - jlo0 + 1
                count = 0
                buffered = n_rows <= SIDE and n_columns <= SIDE
                if buffered:
                    # The rows' extents in their own loop: the support's chord per row.
                    for a in range(max(n_rows, 0)):
                        ua = np.uint64(a)
                        du = (ilo + a + 0.5 - px) * inv_hx
                        cu = du * du
                        row_u[ua] = cu * scale
                        count += line_chord(row_first, row_cells, ua, cu, py, hy, ny,
                                            periodic)
                    buffered = count <= BUFFER
                if buffered:
                    for b in range(max(n_columns, 0)):
                        column_v[np.uint64(b)] = (jlo0 + b + 0.5 - py) * inv_hy * root
                    # q^2 in table units, row after row into one flat buffer ...
                    filled = 0
                    for a in range(n_rows):
                        ua = np.uint64(a)
                        cells = row_cells[ua]
                        cu = row_u[ua]
                        first = np.uint64(row_first[ua] - jlo0)
                        start = np.uint64(filled)
                        for m in range(cells):
                            um = np.uint64(m)
                            v = column_v[first + um]
                            weights[start + um] = min(cu + v * v, scale)
                        filled += cells
                    # ... then the look-ups in one long loop, in place.
                    for m in range(count):
                        um = np.uint64(m)
                        x = weights[um]
                        ki = np.int64(x)
                        k = np.uint64(ki)
                        weights[um] = table[k] + (x - ki) * (table[k + ONE] - table[k])
                    if need_s:
                        total = 0.0
                        for m in range(count):  # apart from the look-ups: vectorises
                            total += weights[np.uint64(m)]
                        s_raw = total * cell_area / (H * H)
                elif need_s:
                    # Too large to buffer: pass 1 sums the kernel on the fly.
                    total = 0.0
                    for i in range(ilo, ihi + 1):
                        du = (i + 0.5 - px) * inv_hx
                        cu = du * du
                        if cu >= 1.0:
                            continue
                        jlo, jhi = cell_extent(py, math.sqrt(1.0 - cu) * hy, ny, periodic)
                        offset = jlo + 0.5 - py
                        for m in range(jhi - jlo + 1):
                            dv = (offset + m) * inv_hy
                            x = min(cu + dv * dv, 1.0) * scale
                            ki = np.int64(x)
                            k = np.uint64(ki)
                            total += table[k] + (x - ki) * (table[k + ONE] - table[k])
                    s_raw = total * cell_area / (H * H)
                if do_s_out:
                    s_out[p] = s_raw
                if not do_deposit:
                    continue
                coef = amount / (H * H)
                if mode == MODE_SNSB:
                    if s_raw < S_MIN and inside:
                        if ci >= row_lo and ci < row_hi:
                            scratch[base + (ci - row_lo) * ny + cj] += amount / cell_area
                        continue
                    if not cut:
                        coef = amount / (s_raw * H * H)
                # Pass 2: deposit onto the rows this call holds.
                if buffered:
                    source = 0
                    for a in range(n_rows):
                        ua = np.uint64(a)
                        cells = row_cells[ua]
                        first = source
                        source += cells
                        i = ilo + a
                        r = i % nx if periodic else i
                        if cells == 0 or r < row_lo or r >= row_hi:
                            continue
                        add_line(scratch, base + (r - row_lo) * ny, ny, periodic,
                                 row_first[ua], cells, weights, first, coef)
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
                    row = base + (r - row_lo) * ny
                    j = jlo
                    while j <= jhi:
                        jj0 = j % ny if periodic else j
                        run = min(jhi - j + 1, ny - jj0)
                        start = np.uint64(row + jj0)
                        offset = j + 0.5 - py
                        for m in range(run):
                            dv = (offset + m) * inv_hy
                            x = min(cu + dv * dv, 1.0) * scale
                            ki = np.int64(x)
                            k = np.uint64(ki)
                            w = table[k] + (x - ki) * (table[k + ONE] - table[k])
                            scratch[start + np.uint64(m)] += coef * w
                        j += run

    return deposit


#: ``deposit_kernel_2d(name)``: the compiled 2D binning function for a kernel name (built
#: once per kernel, then kept).
deposit_kernel_2d = per_kernel(_make)


def call_kernel(
    compiled: Callable[..., None],
    pos: np.ndarray,
    hsml: np.ndarray,
    amounts: np.ndarray,
    s_in: np.ndarray | None,
    s_out: np.ndarray | None,
    scratch: np.ndarray | None,
    params: tuple,
    rows: tuple[int, int],
    mode: int,
    threads: int,
) -> None:
    """Call a compiled 2D or 3D binning kernel, with placeholders for absent arrays.

    ``s_in`` given means "use these S values", ``s_out`` given means "write the S
    values", ``scratch`` given means "deposit" (into ``threads`` private images).
    """
    empty = np.zeros(0)
    arguments = (
        pos, hsml, amounts,
        empty if s_in is None else s_in,
        empty if s_out is None else s_out,
        empty if scratch is None else scratch,
        *params, rows[0], rows[1], mode,
        s_in is not None, scratch is not None, s_out is not None,
    )  # fmt: skip
    run_per_thread(lambda t: compiled(*arguments, t, threads), threads)
