"""The 3-D real FFT of a grid held in managed slabs, by slabs and pencils (internal).

A distributed-memory-style transform on one machine: the grid (an ``ooc.ManagedArray``
of shape (n, n, n), slabs along x) is transformed in two passes through managed tiles.

1. Slabs: each x-plane is transformed along z (real FFT) and y, into a pinned work
   buffer of ``t`` planes; every ``t`` planes are cut along y into tiles of
   ``(t, t, n // 2 + 1)`` complex values, each written once to a managed block.
2. Pencils: the tiles of one y-range (every x) are gathered into the same work buffer,
   which is transformed along x one y-row at a time; each row of modes goes to the
   caller (binned into a spectrum there) and is not stored.

The work buffer is a managed block pinned for the whole transform (a quarter of the
budget), the tiles and the grid's slabs are managed blocks, so the manager's budget holds
all of them. Outside the budget: numpy's temporaries of one plane's transforms and of one
row's mode powers, about four planes of ``n (n // 2 + 1)`` complex values (4 MiB at
n = 256, 64 MiB at n = 1024).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from sphooc import ooc
from sphooc.errors import InputError

__all__ = ["WORK_FRACTION", "mode_rows", "plane_bytes"]

WORK_FRACTION = 0.25
"""Share of the budget held by the pinned work buffer (slab planes, then one pencil)."""


def plane_bytes(n: int) -> int:
    """Bytes of one x-plane of modes of an n^3 real grid: ``n (n // 2 + 1)`` complex128."""
    return 16 * n * (n // 2 + 1)


def mode_rows(
    grid: ooc.ManagedArray, transform: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield the 3-D real FFT of ``grid`` one y-row of modes at a time.

    Parameters
    ----------
    grid : ooc.ManagedArray
        Real values, shape (n, n, n), indexed ``[ix, iy, iz]``.
    transform : callable, optional
        Applied to each real x-plane (shape (n, n), float64, a copy) before it is
        transformed; it may check or rescale it and returns the plane to use.

    Yields
    ------
    (int, numpy.ndarray)
        ``iy`` and the modes ``F[:, iy, :]`` of ``numpy.fft.rfftn(grid)``, shape
        (n, n // 2 + 1), complex128, indexed ``[kx index, kz index]`` (the array is
        reused: copy what is kept).

    Raises
    ------
    sphooc.errors.InputError
        When four planes of modes do not fit the budget.
    """
    n = grid.shape[0]
    nz = n // 2 + 1
    manager = grid.manager
    plane = plane_bytes(n)
    thickness = min(n, int(WORK_FRACTION * manager.limit) // plane)
    if thickness < 1:
        raise InputError(
            f"the FFT of a {n}^3 grid out of core holds planes of {ooc.format_size(plane)}; "
            f"a memory budget of at least {ooc.format_size(int(plane / WORK_FRACTION))} is "
            "needed (raise the memory limit or lower the resolution)"
        )
    starts = list(range(0, n, thickness))
    spans = [(s, min(n, s + thickness)) for s in starts]
    work_ptr = ooc.ManagedPtr((thickness, n, nz), np.complex128, manager=manager)
    tiles: dict[tuple[int, int], ooc.ManagedPtr] = {}
    try:
        with ooc.adhere_to(work_ptr) as work:
            _slabs(grid, work, spans, tiles, transform)
            yield from _pencils(work, spans, tiles, n)
    finally:
        for tile in tiles.values():
            tile.free()
        work_ptr.free()


def _slabs(grid: ooc.ManagedArray, work: np.ndarray, spans: list[tuple[int, int]],
           tiles: dict[tuple[int, int], ooc.ManagedPtr],
           transform: Callable[[np.ndarray], np.ndarray] | None) -> None:
    """Pass 1: transform every x-plane along z and y, and store it as tiles."""
    manager = grid.manager
    thickness = work.shape[0]
    for lo, hi, slab in grid.iter_blocks(const=True):
        for x in range(lo, hi):
            values = slab[x - lo]
            if transform is not None:
                values = transform(np.array(values, dtype=np.float64))
            row = x % thickness
            np.fft.fft(np.fft.rfft(values, axis=1), axis=0, out=work[row])
            last = x + 1 == grid.shape[0] or row + 1 == thickness
            if not last:
                continue
            i = x // thickness
            depth = row + 1
            for j, (y0, y1) in enumerate(spans):
                tiles[i, j] = ooc.ManagedPtr.from_numpy(work[:depth, y0:y1], manager=manager)


def _pencils(work: np.ndarray, spans: list[tuple[int, int]],
             tiles: dict[tuple[int, int], ooc.ManagedPtr], n: int) -> Iterator[
                 tuple[int, np.ndarray]]:
    """Pass 2: gather the tiles of each y-range, transform along x row by row."""
    nz = work.shape[2]
    flat = work.reshape(-1)
    out = np.empty((n, nz), np.complex128)
    for j, (y0, y1) in enumerate(spans):
        width = y1 - y0
        pencil = flat[:n * width * nz].reshape(n, width, nz)
        for i, (x0, x1) in enumerate(spans):
            tile = tiles.pop((i, j))
            with ooc.adhere_to(tile, const=True) as a:
                pencil[x0:x1] = a
            tile.free()
        for r in range(width):
            np.fft.fft(pencil[:, r, :], axis=0, out=out)
            yield y0 + r, out
