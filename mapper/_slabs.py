"""Slabs of a grid along its first axis, and which particles touch which slab.

A grid too large for the memory budget is cut along axis 0 into slabs of ``rows``
cells (the last one may be thinner). A particle belongs to every slab that its
support overlaps, so depositing each slab's members into that slab alone gives
exactly the part of the full grid that lies in the slab. Membership is computed
conservatively (one extra cell each side): a slab that receives a particle whose
support misses it just gets zero from that particle, while a missed slab would
lose mass. Periodic grids wrap the support around the box.

The members of all slabs are returned in compressed-sparse-row form: slab ``s``
owns ``members[offsets[s]:offsets[s + 1]]`` (indices into the chunk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["SlabLayout", "slab_members", "support_reach"]

# Extra cells added on each side of a support before deciding slab membership:
# guards against rounding in the floor/ceil of positions that sit on cell centres.
_MARGIN_CELLS = 1

# Broadened SPH adds sqrt(3)/2 of a cell (VI-3.2) to the support; cic and tsc reach
# one and one and a half cells from the particle (standard window definitions).
_BROADENING = math.sqrt(3.0) / 2.0
_WINDOW_REACH_CELLS = {"ngp": 0.5, "cic": 1.0, "tsc": 1.5}


@dataclass(frozen=True, slots=True)
class SlabLayout:
    """Cut of ``n_cells`` cells along axis 0 into slabs of ``rows`` cells.

    Attributes
    ----------
    n_cells : int
        Number of cells along axis 0 of the grid.
    rows : int
        Cells per slab; the last slab holds ``n_cells - (n_slabs - 1) * rows``.
    """

    n_cells: int
    rows: int

    def __post_init__(self) -> None:
        if self.n_cells < 1:
            raise ValueError(f"n_cells must be >= 1, got {self.n_cells}")
        if self.rows < 1:
            raise ValueError(f"rows must be >= 1, got {self.rows}")

    @property
    def n_slabs(self) -> int:
        """Number of slabs."""
        return -(-self.n_cells // self.rows)

    def bounds(self, slab: int) -> tuple[int, int]:
        """Cell range ``(i0, i1)`` (half open) of slab ``slab`` along axis 0."""
        if not 0 <= slab < self.n_slabs:
            raise IndexError(f"slab {slab} out of range for {self.n_slabs} slabs")
        start = slab * self.rows
        return start, min(start + self.rows, self.n_cells)


def support_reach(smoothing_lengths: np.ndarray, method: str, cell_sizes: np.ndarray) -> np.ndarray:
    """Distance from a particle beyond which ``method`` deposits nothing.

    Parameters
    ----------
    smoothing_lengths : numpy.ndarray
        Kernel support radii H, shape (n,), length units of the box.
    method : str
        Gridding method: ``"snsb"``, ``"sph"``, ``"broadened"``, ``"ngp"``, ``"cic"``
        or ``"tsc"``.
    cell_sizes : numpy.ndarray
        Cell sizes of the grid along each of its axes, shape (ndim,), length units.

    Returns
    -------
    numpy.ndarray
        Reach along axis 0 of the grid, shape (n,), length units. It bounds the
        support from above; the S = 0 nearest-cell rule of SNSB deposits into the
        containing cell, which lies within any reach >= 0.
    """
    cell_sizes = np.asarray(cell_sizes, dtype=np.float64)
    if method in ("snsb", "sph"):
        return np.asarray(smoothing_lengths, dtype=np.float64)
    if method == "broadened":
        return np.asarray(smoothing_lengths, dtype=np.float64) + _BROADENING * float(
            cell_sizes.max()
        )
    if method in _WINDOW_REACH_CELLS:
        n = len(smoothing_lengths)
        return np.full(n, _WINDOW_REACH_CELLS[method] * float(cell_sizes[0]))
    raise ValueError(f"method: unknown gridding method {method!r}")


@numba.njit(cache=True)
def _slab_ranges(
    coord: np.ndarray,
    reach: np.ndarray,
    origin: float,
    cell: float,
    n_cells: int,
    rows: int,
    periodic: bool,
    margin: int,
    first: np.ndarray,
    last: np.ndarray,
) -> None:
    # first/last are slab indices; with wrap-around last may exceed n_slabs - 1 and
    # is then taken modulo n_slabs by the caller.
    n_slabs = (n_cells + rows - 1) // rows
    for j in range(coord.shape[0]):
        u = (coord[j] - origin) / cell - 0.5
        r = reach[j] / cell
        lo = math.floor(u - r) - margin
        hi = math.ceil(u + r) + margin
        if periodic:
            if hi - lo + 1 >= n_cells:
                first[j] = 0
                last[j] = n_slabs - 1
                continue
            lo_w = lo % n_cells
            hi_w = hi % n_cells
            s_lo = lo_w // rows
            s_hi = hi_w // rows
            if lo_w <= hi_w:
                first[j] = s_lo
                last[j] = s_hi
            elif s_hi + n_slabs - s_lo + 1 >= n_slabs:
                first[j] = 0
                last[j] = n_slabs - 1
            else:
                first[j] = s_lo
                last[j] = s_hi + n_slabs
        else:
            # Particles outside the grid go to the nearest boundary slab: the deposit
            # decides whether they contribute (it is exact whatever we send it).
            lo = min(max(lo, 0), n_cells - 1)
            hi = min(max(hi, 0), n_cells - 1)
            first[j] = lo // rows
            last[j] = hi // rows


@numba.njit(cache=True)
def _count_members(first: np.ndarray, last: np.ndarray, n_slabs: int) -> np.ndarray:
    counts = np.zeros(n_slabs + 1, dtype=np.int64)
    for j in range(first.shape[0]):
        for s in range(first[j], last[j] + 1):
            counts[s % n_slabs + 1] += 1
    for s in range(n_slabs):
        counts[s + 1] += counts[s]
    return counts


@numba.njit(cache=True)
def _fill_members(
    first: np.ndarray, last: np.ndarray, offsets: np.ndarray, members: np.ndarray
) -> None:
    n_slabs = offsets.shape[0] - 1
    cursor = offsets[:-1].copy()
    for j in range(first.shape[0]):
        for s in range(first[j], last[j] + 1):
            k = s % n_slabs
            members[cursor[k]] = j
            cursor[k] += 1


def slab_members(
    coord: np.ndarray,
    reach: np.ndarray,
    *,
    origin: float,
    cell: float,
    layout: SlabLayout,
    periodic: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Particles whose support overlaps each slab.

    Parameters
    ----------
    coord : numpy.ndarray
        Particle coordinate along axis 0 of the grid, shape (n,), length units.
    reach : numpy.ndarray
        Support reach of each particle along that axis (see :func:`support_reach`),
        shape (n,), length units.
    origin : float
        Lower edge of the grid along axis 0.
    cell : float
        Cell size along axis 0, > 0.
    layout : SlabLayout
        How axis 0 is cut into slabs.
    periodic : bool
        Whether supports wrap around the box.

    Returns
    -------
    offsets : numpy.ndarray
        Shape (n_slabs + 1,), int64; slab ``s`` owns ``members[offsets[s]:offsets[s+1]]``.
    members : numpy.ndarray
        Particle indices, int64, ascending within each slab.
    """
    coord = np.ascontiguousarray(coord, dtype=np.float64)
    reach = np.ascontiguousarray(reach, dtype=np.float64)
    if coord.shape != reach.shape or coord.ndim != 1:
        raise ValueError(
            f"coord and reach must be 1-D of equal length, got {coord.shape} and {reach.shape}"
        )
    if not cell > 0:
        raise ValueError(f"cell must be > 0, got {cell}")
    first = np.empty(coord.shape[0], dtype=np.int64)
    last = np.empty(coord.shape[0], dtype=np.int64)
    _slab_ranges(
        coord,
        reach,
        float(origin),
        float(cell),
        layout.n_cells,
        layout.rows,
        bool(periodic),
        _MARGIN_CELLS,
        first,
        last,
    )
    offsets = _count_members(first, last, layout.n_slabs)
    members = np.empty(offsets[-1], dtype=np.int64)
    _fill_members(first, last, offsets, members)
    return offsets, members
