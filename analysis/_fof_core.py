"""In-memory friends-of-friends linking and the group bookkeeping shared with the slab driver."""

from __future__ import annotations

import numpy as np

from analysis import _fof

__all__ = ["cell_grid", "link_in_core", "rank_groups"]

# Cells per particle at most: finer grids cost memory (one offset per cell), coarser
# ones cost pair tests in dense regions.
_CELLS_PER_PARTICLE = 2.0


def cell_grid(
    extent: np.ndarray, linking_length: float, n_particles: int
) -> tuple[np.ndarray, np.ndarray]:
    """Choose cells of at least the linking length, at most ~2 per particle.

    Parameters
    ----------
    extent : numpy.ndarray
        Side lengths of the region, shape (3,), position units.
    linking_length : float
        Absolute linking length, position units.
    n_particles : int
        Number of particles in the region.

    Returns
    -------
    n_cells : numpy.ndarray
        Cells per axis, shape (3,), int64.
    cell_size : numpy.ndarray
        Cell side per axis, shape (3,), float64, each >= ``linking_length``.
    """
    padded = np.maximum(np.asarray(extent, dtype=np.float64), linking_length)
    volume = float(np.prod(padded))
    side = max(linking_length, (volume / max(_CELLS_PER_PARTICLE * n_particles, 1.0)) ** (1 / 3))
    n_cells = np.maximum(np.floor(padded / side), 1).astype(np.int64)
    cell_size = np.maximum(padded / n_cells, linking_length)
    return n_cells, cell_size


def link_in_core(
    positions: np.ndarray,
    linking_length: float,
    origin: np.ndarray,
    extent: np.ndarray,
    periodic: np.ndarray,
) -> np.ndarray:
    """Friends-of-friends sets of in-memory positions.

    Parameters
    ----------
    positions : numpy.ndarray
        Shape (n, 3), float64; along periodic axes inside ``[origin, origin + extent)``.
    linking_length : float
        Absolute linking length, position units.
    origin, extent : numpy.ndarray
        Lower corner and side lengths of the region, shape (3,); along periodic axes the
        extent is the period.
    periodic : numpy.ndarray
        Shape (3,), bool: which axes wrap.

    Returns
    -------
    numpy.ndarray
        Shape (n,), int64: for each particle the smallest index of its set.
    """
    n = positions.shape[0]
    n_cells, cell_size = cell_grid(extent, linking_length, n)
    cell_of = np.empty(n, dtype=np.int64)
    _fof.assign_cells(positions, origin.astype(np.float64), cell_size, n_cells, cell_of)
    cell_start = np.empty(int(np.prod(n_cells)) + 1, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    _fof.counting_sort(cell_of, cell_start, order)
    del cell_of
    parent = np.arange(n, dtype=np.int64)
    _fof.link_pairs(
        positions,
        order,
        cell_start,
        n_cells,
        periodic.astype(np.bool_),
        np.asarray(extent, dtype=np.float64),
        float(linking_length),
        parent,
    )
    del order, cell_start
    roots = np.empty(n, dtype=np.int64)
    _fof.resolve_roots(parent, roots)
    return roots


def rank_groups(
    sizes: np.ndarray, first_members: np.ndarray, min_members: int
) -> np.ndarray:
    """Order groups by decreasing size, ties by their smallest member index.

    Parameters
    ----------
    sizes : numpy.ndarray
        Members of each candidate group, shape (k,).
    first_members : numpy.ndarray
        Smallest particle index of each candidate group, shape (k,).
    min_members : int
        Groups smaller than this get no number.

    Returns
    -------
    numpy.ndarray
        Shape (k,), int64: the group number of each candidate, or -1.
    """
    numbers = np.full(sizes.shape[0], -1, dtype=np.int64)
    keep = np.nonzero(sizes >= min_members)[0]
    order = keep[np.lexsort((first_members[keep], -sizes[keep]))]
    numbers[order] = np.arange(order.shape[0], dtype=np.int64)
    return numbers
