"""Neighbour search within SPH kernel supports: a numba k-d tree, open or periodic boxes.

:func:`neighbour_lists` returns compressed sparse rows (CSR): the neighbours of
particle ``i`` are ``indices[offsets[i]:offsets[i + 1]]``, sorted ascending. In
``"gather"`` mode ``j`` is a neighbour of ``i`` when ``|x_i - x_j| < H_i``; in
``"symmetric"`` mode when ``|x_i - x_j| < max(H_i, H_j)``, so the pattern is symmetric
(what pairwise-conservative SPH sums need). Distances are minimum-image distances in a
periodic box; a support radius must then stay below half the box.

:class:`KDTree` is the search structure: built once for a particle set, it answers
queries for arbitrary points and radii (:meth:`KDTree.count`,
:meth:`KDTree.lists`, :meth:`KDTree.density`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from sphooc.errors import InputError
from sphooc.solver import _cells, _tree
from sphooc.solver._checks import check_box_size, check_positions, check_radii
from sphooc.sph.kernels import get_kernel

__all__ = ["PIECE_QUERIES", "KDTree", "check_box_size", "neighbour_lists", "neighbour_lists_ooc"]

#: Bound on the queries of one call of the compiled tree walk, a multiple of its block of
#: queries (0.05-0.2 s on a loaded core). Python handles signals (Ctrl-C, SIGTERM) only
#: between two compiled calls, so every walk (counts, lists, densities) runs in pieces.
PIECE_QUERIES: int = 1 << 14

# Particles per tree leaf: small enough that a leaf's box hugs its particles, large
# enough that the walk spends its time on distance tests rather than on nodes.
_LEAF_SIZE = 64


def _pad3(array: np.ndarray) -> np.ndarray:
    if array.shape[1] == 3:
        return np.ascontiguousarray(array)
    padded = np.zeros((array.shape[0], 3), dtype=np.float64)
    padded[:, : array.shape[1]] = array
    return padded


@dataclass(frozen=True, slots=True)
class KDTree:
    """Particles sorted into the leaves of a balanced k-d tree for radius queries.

    Build it with :meth:`KDTree.build`. The cells are the tree's nodes: each is cut at
    the median of its particles along its widest axis, so they follow the particle
    density and a query of any radius visits few particles beyond those it finds, on
    uniform and on strongly clustered sets alike. All arrays are three-dimensional
    internally (missing axes carry zero coordinates).

    Attributes
    ----------
    ndim : int
        Dimension of the particle positions (1, 2 or 3).
    sorted_positions : (n, 3) float64
        Positions in tree order (wrapped into the box when periodic).
    order : (n,) int64
        Original index of each sorted particle.
    rank : (n,) int64
        Sorted slot of each original particle (inverse of ``order``).
    node_start, node_stop : (nnodes,) int64
        Sorted-slot range of each tree node (heap layout: children of node ``i`` are
        ``2 i + 1`` and ``2 i + 2``).
    node_low, node_high : (nnodes, 3) float64
        Tight bounding box of each node's particles.
    depth : int
        Number of levels of splits (``2**depth`` leaves).
    box : (3,) float64
        Box length per axis (ones on padded or open axes, unused there).
    periodic : bool
        Whether distances are minimum-image distances.
    slack : float
        Length added to pruning distances to absorb rounding (relative 1e-12 of the
        coordinate scale).
    """

    ndim: int
    sorted_positions: np.ndarray
    order: np.ndarray
    rank: np.ndarray
    node_start: np.ndarray
    node_stop: np.ndarray
    node_low: np.ndarray
    node_high: np.ndarray
    depth: int
    box: np.ndarray
    periodic: bool
    slack: float

    @classmethod
    def build(
        cls,
        positions: np.ndarray,
        typical_radius: float | None = None,
        *,
        box_size: float | np.ndarray | None = None,
        leaf_size: int = _LEAF_SIZE,
    ) -> KDTree:
        """Sort particles into a k-d tree whose leaves hold at most ``leaf_size`` each.

        Parameters
        ----------
        positions : (n, ndim) array_like
            Particle positions, length units; ``ndim`` is 1, 2 or 3.
        typical_radius : float, optional
            Typical query radius (e.g. the median support H). The tree adapts to the
            particle density and does not need it; when given it must be finite and
            positive.
        box_size : float or (ndim,) array_like or None
            Periodic box length(s); ``None`` for an open box.
        leaf_size : int
            Most particles per leaf.

        Returns
        -------
        KDTree
        """
        points = check_positions(positions)
        n, ndim = points.shape
        box = check_box_size(box_size, ndim)
        if typical_radius is not None and not (
            np.isfinite(typical_radius) and typical_radius > 0.0
        ):
            raise InputError(f"typical_radius must be finite and positive, got {typical_radius}")
        if leaf_size < 1:
            raise InputError(f"leaf_size must be positive, got {leaf_size}")
        if box is not None:
            points = np.mod(points, box)
            # np.mod can round a tiny negative coordinate up to exactly the box length.
            points = np.where(points >= box, 0.0, points)
        padded = _pad3(points)
        depth = _tree.tree_depth(n, leaf_size)
        nnodes = (1 << (depth + 1)) - 1
        order = np.empty(n, dtype=np.int64)
        node_start = np.empty(nnodes, dtype=np.int64)
        node_stop = np.empty(nnodes, dtype=np.int64)
        node_low = np.empty((nnodes, 3), dtype=np.float64)
        node_high = np.empty((nnodes, 3), dtype=np.float64)
        _tree.build_tree(padded, depth, order, node_start, node_stop, node_low, node_high)
        rank = np.empty(n, dtype=np.int64)
        rank[order] = np.arange(n, dtype=np.int64)
        scale = float(np.abs(padded).max()) if n else 1.0
        if box is not None:
            scale = max(scale, float(box.max()))

        def to3(values: np.ndarray, fill: float) -> np.ndarray:
            out = np.full(3, fill, dtype=np.float64)
            out[:ndim] = values
            return out

        return cls(
            ndim=ndim,
            sorted_positions=np.ascontiguousarray(padded[order]),
            order=order,
            rank=rank,
            node_start=node_start,
            node_stop=node_stop,
            node_low=node_low,
            node_high=node_high,
            depth=depth,
            box=to3(box if box is not None else np.ones(ndim), 1.0),
            periodic=box is not None,
            slack=1e-12 * max(scale, np.finfo(np.float64).tiny),
        )

    @property
    def size(self) -> int:
        """Number of particles in the tree."""
        return int(self.order.size)

    def _walk(
        self,
        action: int,
        query_positions: np.ndarray,
        radii: np.ndarray,
        exclude: np.ndarray | None,
        *,
        kernel: str = "cubic_spline",
        masses: np.ndarray | None = None,
        offsets: np.ndarray | None = None,
        indices: np.ndarray | None = None,
        particle_radii: np.ndarray | None = None,
        query_order: np.ndarray | None = None,
    ) -> np.ndarray:
        nquery = query_positions.shape[0]
        reach = 0.0
        if particle_radii is not None:
            reach = float(particle_radii.max()) if particle_radii.size else 0.0
        largest = max(float(radii.max()) if radii.size else 0.0, reach)
        if self.periodic and np.any(largest >= 0.5 * self.box[: self.ndim]):
            raise InputError("a search radius reaches half the periodic box or more")
        points = _pad3(query_positions)
        # One compiled signature for every caller (a strided radii view compiled the
        # walk a second time, 8 CPU-s).
        radii = np.ascontiguousarray(radii, dtype=np.float64)
        if exclude is None:
            exclude = np.full(nquery, -1, dtype=np.int64)
        sorted_masses = (
            np.ascontiguousarray(masses[self.order], dtype=np.float64)
            if masses is not None
            else np.zeros(1)
        )
        result = np.zeros(nquery, dtype=np.float64)
        # Queries that are the tree's own particles are walked in tree order, so that
        # neighbouring queries reuse the nodes and particles just loaded into cache.
        if query_order is not None:
            visit = np.ascontiguousarray(query_order, dtype=np.int64)
            if visit.shape != (nquery,):
                raise InputError(f"query_order must have shape ({nquery},), got {visit.shape}")
        elif nquery == self.size:
            visit = self.order
        else:
            visit = np.arange(nquery, dtype=np.int64)
        sorted_radii = (
            np.ascontiguousarray(particle_radii[self.order], dtype=np.float64)
            if particle_radii is not None
            else np.zeros(1)
        )
        offsets = offsets if offsets is not None else np.zeros(nquery + 1, dtype=np.int64)
        indices = indices if indices is not None else np.zeros(1, dtype=np.int64)
        kernel_index = get_kernel(kernel).index
        # In pieces of whole walk blocks (the same blocks as one call), so that a signal
        # acts between two calls; every query's result is its own.
        step = max(1, PIECE_QUERIES // _tree.BLOCK) * _tree.BLOCK
        for start in range(0, nquery, step):
            _tree.walk_tree(
                action, kernel_index, visit[start : start + step], points, radii,
                reach, self.sorted_positions, sorted_radii, sorted_masses, self.order,
                self.rank, self.node_start, self.node_stop, self.node_low, self.node_high,
                self.depth, self.box, self.periodic, self.slack, exclude, offsets, indices,
                result,
            )
        return result

    def count(
        self,
        query_positions: np.ndarray,
        radii: np.ndarray,
        exclude: np.ndarray | None = None,
        particle_radii: np.ndarray | None = None,
        *,
        query_order: np.ndarray | None = None,
    ) -> np.ndarray:
        """Number of particles strictly within ``radii`` of each query point.

        Parameters
        ----------
        query_positions : (m, ndim) float64
        radii : (m,) float64
            Search radius per query, length units.
        exclude : (m,) int64, optional
            A particle index to leave out per query (``-1`` for none).
        particle_radii : (n,) float64, optional
            Support radii of the tree's particles (original order): when given, particle
            ``j`` counts within ``max(radii[q], particle_radii[j])`` (symmetric criterion).
        query_order : (m,) int64, optional
            Order in which the queries are walked (a permutation of ``range(m)``; results
            do not depend on it, speed does: nearby queries should come together).
            Default: tree order when there are as many queries as particles (the
            particles themselves, in their original order), else the given order.

        Returns
        -------
        (m,) int64
        """
        return self._walk(
            _tree.ACTION_COUNT,
            query_positions,
            radii,
            exclude,
            particle_radii=particle_radii,
            query_order=query_order,
        ).astype(np.int64)

    def lists(
        self,
        query_positions: np.ndarray,
        radii: np.ndarray,
        exclude: np.ndarray | None = None,
        particle_radii: np.ndarray | None = None,
        *,
        query_order: np.ndarray | None = None,
        sort_rows: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """CSR lists of the particles strictly within ``radii`` of each query point.

        Parameters are those of :meth:`count`, and

        sort_rows : bool
            Sort each row ascending (default); ``False`` leaves the rows in walk order,
            which is faster where only sums over the rows are needed.

        Returns
        -------
        offsets : (m + 1,) int64
        indices : (offsets[-1],) int64
            Particle indices, sorted within each row unless ``sort_rows`` is false.
        """
        counts = self.count(
            query_positions, radii, exclude, particle_radii, query_order=query_order
        )
        offsets = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        indices = np.empty(int(offsets[-1]), dtype=np.int64)
        self._walk(
            _tree.ACTION_FILL if sort_rows else _tree.ACTION_FILL_UNSORTED,
            query_positions,
            radii,
            exclude,
            offsets=offsets,
            indices=indices,
            particle_radii=particle_radii,
            query_order=query_order,
        )
        return offsets, indices

    def density(
        self,
        query_positions: np.ndarray,
        radii: np.ndarray,
        masses: np.ndarray,
        kernel: str = "cubic_spline",
        *,
        query_order: np.ndarray | None = None,
    ) -> np.ndarray:
        """Kernel-weighted mass density at each query point, support ``radii``.

        Parameters
        ----------
        query_positions : (m, ndim) float64
        radii : (m,) float64
            Kernel support H per query, length units.
        masses : (n,) float64
            Particle masses in the tree's original order.
        kernel : str
            Kernel name (see :mod:`sphooc.sph.kernels`).
        query_order : (m,) int64, optional
            Walking order of the queries, as in :meth:`count`.

        Returns
        -------
        (m,) float64
            ``sum_j m_j W(|x_q - x_j|, H_q)``, mass per length**ndim.
        """
        if self.ndim != 3:
            # w is normalised in 3D inside the walk; other dimensions are rescaled here.
            raise InputError("density estimates are implemented for 3D positions only")
        return self._walk(
            _tree.ACTION_DENSITY,
            query_positions,
            radii,
            None,
            kernel=kernel,
            masses=masses,
            query_order=query_order,
        )


def _transpose(offsets: np.ndarray, indices: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    counts = _cells.transpose_count(offsets, indices, n)
    transposed_offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=transposed_offsets[1:])
    transposed_indices = np.empty(indices.size, dtype=np.int64)
    _cells.transpose_fill(offsets, indices, transposed_offsets, transposed_indices)
    return transposed_offsets, transposed_indices


def _lists_out_of_core(
    tree: KDTree,
    points: np.ndarray,
    radii: np.ndarray,
    exclude: np.ndarray | None,
    mode: str,
    manager: Any,
    chunk_rows: int,
    block_bytes: int | str | None,
) -> tuple[np.ndarray, Any]:
    # Row chunks are searched twice (count, then fill) with the symmetric criterion
    # evaluated in the walk, so no full-size temporary list is ever built.
    from sphooc import ooc

    if chunk_rows < 1:
        raise InputError(f"chunk_rows must be positive, got {chunk_rows}")
    n = points.shape[0]
    particle_radii = radii if mode == "symmetric" else None
    counts = np.empty(n, dtype=np.int64)
    for start in range(0, n, chunk_rows):
        rows = slice(start, min(n, start + chunk_rows))
        counts[rows] = tree.count(
            points[rows], radii[rows], None if exclude is None else exclude[rows], particle_radii
        )
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    indices = ooc.ManagedArray(
        (int(offsets[-1]),), np.int64, manager=manager, block_bytes=block_bytes
    )
    for start in range(0, n, chunk_rows):
        stop = min(n, start + chunk_rows)
        rows = slice(start, stop)
        _, chunk = tree.lists(
            points[rows], radii[rows], None if exclude is None else exclude[rows], particle_radii
        )
        if chunk.size:
            indices[offsets[start] : offsets[stop]] = chunk
    return offsets, indices


def _prepared(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    box_size: float | np.ndarray | None,
    mode: str,
    include_self: bool,
) -> tuple[np.ndarray, np.ndarray, Any, np.ndarray | None]:
    # Checked points and radii, the tree (None without particles) and the self exclusion.
    if mode not in ("gather", "symmetric"):
        raise InputError(f"mode must be 'gather' or 'symmetric', got {mode!r}")
    points = check_positions(positions)
    n = points.shape[0]
    radii = check_radii(smoothing_lengths, n, "smoothing_lengths")
    if n == 0:
        return points, radii, None, None
    tree = KDTree.build(points, box_size=box_size)
    exclude = None if include_self else np.arange(n, dtype=np.int64)
    return points, radii, tree, exclude


def neighbour_lists_ooc(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    *,
    box_size: float | np.ndarray | None = None,
    mode: Literal["gather", "symmetric"] = "gather",
    include_self: bool = True,
    manager: Any = None,
    chunk_rows: int = 1 << 16,
    block_bytes: int | str | None = None,
) -> tuple[np.ndarray, Any]:
    """:func:`neighbour_lists` with the indices in an out-of-core ``ooc.ManagedArray``.

    The indices are written, ``chunk_rows`` rows at a time, into managed blocks that the
    memory manager may swap out, so the lists of large particle sets need not fit in
    RAM (the offsets stay in memory).

    Parameters
    ----------
    positions, smoothing_lengths, box_size, mode, include_self
        As for :func:`neighbour_lists`.
    manager : ooc.MemoryManager, optional
        Manager of the out-of-core blocks (default ``ooc.get_manager()``).
    chunk_rows : int
        Rows searched per pass.
    block_bytes : int or str, optional
        Bytes per out-of-core block (default that of ``ooc.ManagedArray``, 4 MiB).

    Returns
    -------
    offsets : (n + 1,) int64
        Row starts; row ``i`` is ``indices[offsets[i]:offsets[i + 1]]``.
    indices : ooc.ManagedArray of int64, shape (offsets[-1],)
        Neighbour indices, ascending within each row.
    """
    points, radii, tree, exclude = _prepared(positions, smoothing_lengths, box_size, mode,
                                             include_self)
    if tree is None:
        from sphooc import ooc

        return np.zeros(1, dtype=np.int64), ooc.ManagedArray((0,), np.int64, manager=manager)
    return _lists_out_of_core(tree, points, radii, exclude, mode, manager, chunk_rows,
                              block_bytes)


def neighbour_lists(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    *,
    box_size: float | np.ndarray | None = None,
    mode: Literal["gather", "symmetric"] = "gather",
    include_self: bool = True,
    storage: Literal["memory", "ooc"] | None = None,
    **ooc_options: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours of every particle within the kernel support, as CSR arrays.

    Parameters
    ----------
    positions : (n, ndim) array_like
        Particle positions, length units, ``ndim`` 1, 2 or 3.
    smoothing_lengths : (n,) array_like or float
        Kernel support radii H (Gadget's ``SmoothingLength``), length units.
    box_size : float or (ndim,) array_like or None
        Periodic box length(s); ``None`` for an open box.
    mode : {"gather", "symmetric"}
        ``"gather"``: ``|x_ij| < H_i``; ``"symmetric"``: ``|x_ij| < max(H_i, H_j)``.
    include_self : bool
        Whether particle ``i`` is listed among its own neighbours.
    storage : {"memory", "ooc"}, optional
        Deprecated: ``"ooc"`` calls :func:`neighbour_lists_ooc` (which takes the
        ``ooc_options`` ``manager``, ``chunk_rows`` and ``block_bytes``); call that.

    Returns
    -------
    offsets : (n + 1,) int64
        Row starts; row ``i`` is ``indices[offsets[i]:offsets[i + 1]]``.
    indices : (offsets[-1],) int64 numpy.ndarray
        Neighbour indices, ascending within each row.

    Raises
    ------
    ValueError
        For non-finite positions, non-positive or non-finite smoothing lengths, a bad
        ``box_size`` or ``mode``, or supports reaching half a periodic box.
    """
    if storage is not None:
        if storage not in ("memory", "ooc"):
            raise InputError(f"storage must be 'memory' or 'ooc', got {storage!r}")
        warnings.warn("neighbour_lists(storage=...) is deprecated: call neighbour_lists() "
                      "or neighbour_lists_ooc()", DeprecationWarning, stacklevel=2)
        if storage == "ooc":
            return neighbour_lists_ooc(positions, smoothing_lengths, box_size=box_size,
                                       mode=mode, include_self=include_self, **ooc_options)
    if ooc_options:
        raise InputError(f"unknown options {', '.join(ooc_options)} (neighbour_lists_ooc "
                         "takes manager, chunk_rows, block_bytes)")
    points, radii, tree, exclude = _prepared(positions, smoothing_lengths, box_size, mode,
                                             include_self)
    n = points.shape[0]
    if tree is None:
        return np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64)
    offsets, indices = tree.lists(points, radii, exclude)
    if mode == "gather":
        return offsets, indices
    transposed_offsets, transposed_indices = _transpose(offsets, indices, n)
    counts = np.empty(n, dtype=np.int64)
    _cells.union_count(offsets, indices, transposed_offsets, transposed_indices, counts)
    union_offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=union_offsets[1:])
    union_indices = np.empty(int(union_offsets[-1]), dtype=np.int64)
    _cells.union_fill(
        offsets, indices, transposed_offsets, transposed_indices, union_offsets, union_indices
    )
    return union_offsets, union_indices
