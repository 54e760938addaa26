"""Gridding of dask arrays: one partial grid per particle block, tree-summed.

Each block of particles is deposited on its own into a partial grid (or, with
``slab_rows``, into partial slabs of the grid along axis 0, so that no task holds the
whole grid); the partials are summed pairwise-in-groups (a tree of fan-in
``split_every``), so the graph runs on any dask scheduler, ``dask.distributed``
clusters included. S values of SNSB depend on the particle and the full grid only,
so the sum of partials equals the in-core :func:`mapper.grid` / :func:`mapper.project`
result to rounding.

This module is named ``distributed`` so that it does not shadow the ``dask``
package inside ``mapper``.
"""

from __future__ import annotations

from typing import Any

import dask
import dask.array as da
import numpy as np

from mapper import snsb
from mapper._checks import make_geometry
from mapper._chunks import validate_chunk
from mapper._slabs import SlabLayout, slab_members, support_reach

__all__ = ["grid", "project"]


def _partial(
    index: int,
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    rows: tuple[int, int],
    slab_rows: int,
    options: dict[str, Any],
) -> np.ndarray:
    pos, hsml, amount = validate_chunk(index, (positions, smoothing_lengths, amounts))
    geometry = make_geometry(
        options["box"], options["shape"], periodic=options["periodic"], axis=options["axis"]
    )
    out = np.zeros((rows[1] - rows[0], *geometry.shape[1:]))
    if rows != (0, geometry.shape[0]):
        # Only the particles whose support overlaps this slab.
        layout = SlabLayout(geometry.shape[0], slab_rows)
        offsets, members = slab_members(
            pos[:, geometry.axes[0]],
            support_reach(hsml, options["method"], np.asarray(geometry.cell)),
            origin=geometry.lower[0],
            cell=geometry.cell[0],
            layout=layout,
            periodic=geometry.periodic,
        )
        slab = rows[0] // slab_rows
        index_in_slab = members[offsets[slab] : offsets[slab + 1]]
        pos, hsml, amount = pos[index_in_slab], hsml[index_in_slab], amount[index_in_slab]
    snsb.deposit(pos, hsml, amount, out, slab=rows, **options)
    return out


def _add(*parts: np.ndarray) -> np.ndarray:
    total = parts[0].copy()
    for part in parts[1:]:
        total += part
    return total


def _tree_sum(parts: list[Any], split_every: int) -> Any:
    while len(parts) > 1:
        parts = [
            dask.delayed(_add, pure=True)(*parts[i : i + split_every])
            for i in range(0, len(parts), split_every)
        ]
    return parts[0]


def _blocks(positions: Any, smoothing_lengths: Any, amounts: Any) -> list[tuple]:
    positions = da.asarray(positions)
    smoothing_lengths = da.asarray(smoothing_lengths)
    amounts = da.asarray(amounts)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    n = positions.shape[0]
    for name, array in (("smoothing_lengths", smoothing_lengths), ("amounts", amounts)):
        if array.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},) like positions, got {array.shape}")
    if n == 0:
        raise ValueError("positions is empty: no particles to map")
    positions = positions.rechunk({1: 3})
    rows = positions.chunks[0]
    smoothing_lengths = smoothing_lengths.rechunk((rows,))
    amounts = amounts.rechunk((rows,))
    return list(
        zip(
            positions.to_delayed()[:, 0].tolist(),
            smoothing_lengths.to_delayed().tolist(),
            amounts.to_delayed().tolist(),
            strict=True,
        )
    )


def _reduce(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    options: dict[str, Any],
    slab_rows: int | None,
    split_every: int,
) -> da.Array:
    snsb.check_method(options["method"])
    geometry = make_geometry(
        options["box"], options["shape"], periodic=options["periodic"], axis=options["axis"]
    )
    if split_every < 2:
        raise ValueError(f"split_every must be >= 2, got {split_every}")
    blocks = _blocks(positions, smoothing_lengths, amounts)
    n0 = geometry.shape[0]
    rows = n0 if slab_rows is None else max(1, min(int(slab_rows), n0))
    layout = SlabLayout(n0, rows)
    partial = dask.delayed(_partial, pure=True)
    slabs = []
    for s in range(layout.n_slabs):
        bounds = layout.bounds(s)
        parts = [
            partial(b, pos, hsml, amount, bounds, rows, options)
            for b, (pos, hsml, amount) in enumerate(blocks)
        ]
        total = _tree_sum(parts, split_every)
        slab_shape = (bounds[1] - bounds[0], *geometry.shape[1:])
        slabs.append(da.from_delayed(total, shape=slab_shape, dtype=np.float64))
    return slabs[0] if len(slabs) == 1 else da.concatenate(slabs, axis=0)


def grid(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    *,
    box: Any,
    shape: Any,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    slab_rows: int | None = None,
    split_every: int = 4,
) -> da.Array:
    """3D grid of dask particle arrays, lazily, as :func:`mapper.grid` computes it.

    Parameters
    ----------
    positions : dask.array.Array or array_like
        Shape (N, 3), length units; its blocks along axis 0 are the work units.
    smoothing_lengths : dask.array.Array or array_like
        Kernel support radii H, shape (N,) (rechunked to match ``positions``).
    amounts : dask.array.Array or array_like
        Extensive per-particle amounts, shape (N,).
    box, shape, method, kernel, periodic
        As for :func:`mapper.grid`.
    slab_rows : int, optional
        Cut the grid into slabs of this many cells along axis 0: every task then
        holds one slab, not the whole grid (for grids larger than a worker's memory).
    split_every : int
        Fan-in of the tree sum of partial grids.

    Returns
    -------
    dask.array.Array
        Amount per unit volume, shape ``shape``, float64, chunked by slab along axis 0.
        Errors in a block (NaN, mismatched lengths) name the block index when computed.
    """
    options = {
        "box": np.asarray(box, dtype=np.float64).tolist(),
        "shape": shape,
        "method": method,
        "kernel": kernel,
        "periodic": bool(periodic),
        "axis": None,
    }
    return _reduce(positions, smoothing_lengths, amounts, options, slab_rows, split_every)


def project(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    *,
    box: Any,
    shape: Any,
    axis: int = 2,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    slab_rows: int | None = None,
    split_every: int = 4,
) -> da.Array:
    """Native-2D projection of dask particle arrays, as :func:`mapper.project`.

    Parameters
    ----------
    positions, smoothing_lengths, amounts
        As for :func:`grid`.
    box, shape, axis, method, kernel, periodic
        As for :func:`mapper.project` (``shape`` has 2 entries).
    slab_rows, split_every
        As for :func:`grid`.

    Returns
    -------
    dask.array.Array
        Amount per unit area over the two remaining axes in increasing order.
    """
    options = {
        "box": np.asarray(box, dtype=np.float64).tolist(),
        "shape": shape,
        "method": method,
        "kernel": kernel,
        "periodic": bool(periodic),
        "axis": int(axis),
    }
    return _reduce(positions, smoothing_lengths, amounts, options, slab_rows, split_every)
