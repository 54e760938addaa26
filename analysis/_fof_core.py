"""In-memory friends-of-friends linking and the group bookkeeping shared with the slab driver."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sphooc.analysis import _fof
from sphooc.errors import InputError

__all__ = [
    "PIECE_PARTICLES",
    "PIECE_ROWS",
    "absolute_linking_length",
    "cell_grid",
    "group_sums",
    "link_in_core",
    "rank_groups",
    "row_pieces",
]

#: Bound on the particles of one call of the linking kernel (:func:`_fof.link_runs`),
#: about 0.05 s of CPU time. Python handles signals (Ctrl-C, SIGTERM) only
#: between two compiled calls (:mod:`sphooc.analysis._signals`), so the cells are linked
#: in pieces of at most this many particles (a cell is never split).
PIECE_PARTICLES: int = 1 << 14
#: The same bound for the passes that do a few operations per particle (cell keys,
#: roots, centres of mass): rows per call.
PIECE_ROWS: int = 1 << 19

# Cells a little smaller than b / sqrt(3): any two particles sharing one are friends.
_CELL_FRACTION = (1.0 - 1e-9) / np.sqrt(3.0)
_MAX_CELLS = 2**62


def cell_grid(extent: np.ndarray, linking_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells of side at most ``linking_length / sqrt(3)`` tiling the region.

    Parameters
    ----------
    extent : numpy.ndarray
        Side lengths of the region (the period along periodic axes), shape (3,).
    linking_length : float
        Absolute linking length, position units.

    Returns
    -------
    n_cells : numpy.ndarray
        Cells per axis, shape (3,), int64.
    cell_size : numpy.ndarray
        Cell side per axis, shape (3,), float64.

    Raises
    ------
    ValueError
        When the cell keys would overflow 62 bits (a linking length tiny against the
        region).
    """
    side = linking_length * _CELL_FRACTION
    extent = np.asarray(extent, dtype=np.float64)
    n_cells = np.maximum(np.ceil(extent / side), 1).astype(np.int64)
    if float(np.prod(n_cells.astype(np.float64))) >= _MAX_CELLS:
        raise InputError(
            f"linking length {linking_length:g} is too small for a region of {extent}: "
            "the cell grid would exceed 2^62 cells"
        )
    cell_size = np.where(extent > 0, extent / n_cells, side)
    return n_cells, cell_size


def row_pieces(n: int, rows: int) -> list[tuple[int, int]]:
    """Consecutive ranges ``[start, stop)`` of at most ``rows`` covering ``range(n)``."""
    step = max(1, int(rows))
    return [(start, min(start + step, n)) for start in range(0, n, step)]


def _run_pieces(run_start: np.ndarray) -> list[tuple[int, int]]:
    """Ranges of runs (cells) of at most :data:`PIECE_PARTICLES` particles (or one run)."""
    n_runs = run_start.shape[0] - 1
    ranges = []
    first = 0
    while first < n_runs:
        limit = run_start[first] + PIECE_PARTICLES
        stop = int(np.searchsorted(run_start, limit, side="right")) - 1
        stop = min(max(stop, first + 1), n_runs)
        ranges.append((first, stop))
        first = stop
    return ranges


def link_in_core(
    positions: np.ndarray,
    linking_length: float,
    origin: np.ndarray,
    extent: np.ndarray,
    periodic: np.ndarray,
    on_piece: Callable[[int], None] | None = None,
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
    on_piece : callable, optional
        Called with the number of particles of every piece linked (for progress).

    Returns
    -------
    numpy.ndarray
        Shape (n,), int64: for each particle the smallest index of its set.

    Notes
    -----
    Every compiled pass runs in pieces (:data:`PIECE_PARTICLES`, :data:`PIECE_ROWS`),
    in the same order as one call over everything: the result does not depend on them.
    """
    n = positions.shape[0]
    n_cells, cell_size = cell_grid(extent, linking_length)
    keys = np.empty(n, dtype=np.int64)
    origin = np.asarray(origin, dtype=np.float64)
    rows = row_pieces(n, PIECE_ROWS)
    for a, b in rows:
        _fof.cell_keys(positions[a:b], origin, cell_size, n_cells, keys[a:b])
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    run_start = np.concatenate([[0], np.flatnonzero(np.diff(keys)) + 1, [n]]).astype(np.int64)
    run_keys = keys[run_start[:-1]]
    del keys
    # Sorted positions keep each cell's particles together in memory.
    sorted_positions = np.ascontiguousarray(positions[order])
    parent = np.arange(n, dtype=np.int64)
    run_ranges = _run_pieces(run_start)
    for r_first, r_stop in run_ranges:
        _fof.join_runs(run_start, r_first, r_stop, parent)
    periodic = np.asarray(periodic, dtype=np.bool_)
    box = np.asarray(extent, dtype=np.float64)
    pointers = np.zeros(_fof.N_COLUMNS, dtype=np.int64)
    for r_first, r_stop in run_ranges:
        _fof.link_runs(sorted_positions, run_start, run_keys, n_cells, periodic, box,
                       float(linking_length), r_first, r_stop, pointers, parent)
        if on_piece is not None:
            on_piece(int(run_start[r_stop] - run_start[r_first]))
    del sorted_positions, run_start, run_keys
    sorted_roots = np.empty(n, dtype=np.int64)
    for a, b in rows:
        _fof.resolve_roots(parent, a, b, sorted_roots)
    del parent
    smallest = np.full(n, n, dtype=np.int64)
    for a, b in rows:
        _fof.smallest_members(sorted_roots, order, a, b, smallest)
    roots = np.empty(n, dtype=np.int64)
    for a, b in rows:
        _fof.original_roots(sorted_roots, order, smallest, a, b, roots)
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


def _rows(source: Any, start: int, stop: int) -> np.ndarray:
    """Rows ``start:stop`` of a numpy array, memmap, HDF5 dataset, ManagedArray or Field."""
    return np.asarray(source[start:stop])


def absolute_linking_length(
    linking_length: float, relative: bool, extent: np.ndarray, n: int
) -> float:
    """The linking length in position units (``relative``: in mean separations)."""
    if not relative:
        return float(linking_length)
    volume = float(np.prod(np.maximum(extent, 0.0)))
    if n == 0 or volume <= 0:
        raise InputError("a relative linking length needs particles spanning a volume")
    return float(linking_length) * (volume / n) ** (1.0 / 3.0)


def group_sums(
    blocks: Any, masses: Any, n_groups: int, box_size: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lengths, masses and periodic centres of mass from (start, stop, ids, positions) blocks."""
    lengths = np.zeros(n_groups, dtype=np.int64)
    reference = np.zeros((n_groups, 3))
    has_reference = np.zeros(n_groups, dtype=np.bool_)
    offsets = np.zeros((n_groups, 3))
    mass_sums = np.zeros(n_groups)
    for start, stop, ids, positions in blocks:
        if masses is None:
            block_masses = np.ones(1)
        elif isinstance(masses, float):
            block_masses = np.array([masses])
        else:
            block_masses = np.ascontiguousarray(_rows(masses, start, stop), dtype=np.float64)
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        lengths += np.bincount(ids[ids >= 0], minlength=n_groups)
        positions = np.ascontiguousarray(positions, dtype=np.float64)
        for a, b in row_pieces(ids.shape[0], PIECE_ROWS):
            _fof.centres_of_mass(
                ids[a:b],
                positions[a:b],
                block_masses if block_masses.shape[0] == 1 else block_masses[a:b],
                box_size is not None,
                float(box_size or 0.0),
                reference,
                has_reference,
                offsets,
                mass_sums,
            )
    with np.errstate(invalid="ignore", divide="ignore"):
        centres = reference + offsets / np.maximum(mass_sums, np.finfo(float).tiny)[:, None]
    if box_size is not None:
        centres = np.mod(centres, box_size)
    return lengths, mass_sums, centres
