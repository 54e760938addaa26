"""Gridding of dask particle arrays: partial grids tree-summed, or one gridder per part.

Two designs, for two sizes of grid:

* :func:`grid` / :func:`project` deposit each particle block on its own into a partial
  grid (or, with ``slab_rows``, partial slabs along axis 0) and sum the partials in a
  tree of fan-in ``split_every``; the result is a lazy dask array. Use them when the
  grid (or one slab of it, times the partials dask keeps alive) fits a worker's
  memory. :func:`map_delayed` does the same for delayed chunks that the workers make
  themselves (``analysis.maps`` reads snapshot rows that way).
* :func:`grid_to_zarr` / :func:`project_to_zarr` decompose the grid by rows along
  axis 0 into ``parts``: one task per part runs an out-of-core :class:`mapper.Gridder`
  holding only its rows under its own ``ooc`` memory budget, reads every particle
  block itself, and writes its finished rows straight into a zarr store. No partial
  grids travel between workers, so a grid many times a worker's memory is made with
  memory bounded by ``worker_budget`` per worker. Each part reads all particles and
  computes S values (of the full grid) only for the particles that touch its rows.

S values of SNSB depend on the particle and the full grid only, so both designs give
the in-core :func:`mapper.grid` / :func:`mapper.project` result to rounding.

This module is named ``distributed`` so that it does not shadow the ``dask``
package inside ``mapper``.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from typing import Any

import dask
import dask.array as da
import numpy as np
from dask.delayed import Delayed

from sphooc import ooc
from sphooc.errors import InputError
from sphooc.mapper import multilevel, snsb
from sphooc.mapper._checks import check_kernel
from sphooc.mapper._chunks import validate_chunk
from sphooc.mapper._slabs import SlabLayout, row_work, slab_members
from sphooc.mapper.gridder import Gridder, default_slab_rows, store_attributes
from sphooc.mapper.target import Target
from sphooc.mapper.zarr_io import (
    abandon_store,
    create_partial_store,
    default_chunks,
    discard_store,
    finish_store,
    is_abandoned,
    write_rows,
)

__all__ = [
    "grid",
    "grid_to_zarr",
    "map_delayed",
    "map_particles",
    "map_to_zarr",
    "project",
    "project_to_zarr",
]

# Parts when no dask.distributed client is active.
_DEFAULT_PARTS = 2
# Share of the estimated work spread evenly over the rows: the part of a gridder's
# cost that scales with its rows (slab pins, swap traffic, zarr writes).
_ROW_COST_SHARE = 0.05
# After a failure, how long to wait for the other part tasks to notice the abandoned
# store (they check it once per particle block) before removing it.
_ABORT_GRACE_S = 120.0


def _partial(
    index: int,
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    rows: tuple[int, int],
    slab_rows: int,
    target: Target,
    method: str,
    kernel: str,
    levels: int | None = 1,
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> list[np.ndarray]:
    # One block's contribution to one slab: the slab's rows (target-grid particles),
    # then the raw coarse-lattice rows of every coarse level; all are summed over
    # blocks before the coarse levels are carried down (_finish), as in core.
    pos, hsml, amount = validate_chunk(index, (positions, smoothing_lengths, amounts))
    pos = target.view(pos)
    geometry = target.geometry
    plan = snsb.level_plan(geometry, method, levels, tolerance, kernel)
    out = np.zeros((rows[1] - rows[0], *geometry.shape[1:]))
    level = np.zeros(pos.shape[0], dtype=np.int64)
    if plan is not None:
        level = plan.levels_of(pos, hsml)
    if rows != (0, geometry.shape[0]):
        # Only the particles whose support (and coarse stencils) overlap this slab.
        reach = snsb.support_reach(hsml, method, np.asarray(geometry.cell))
        if plan is not None:
            reach = np.where(level > 0, plan.reach(hsml, level), reach)
        layout = SlabLayout(geometry.shape[0], slab_rows)
        offsets, members = slab_members(
            pos[:, geometry.axes[0]],
            reach,
            origin=geometry.lower[0],
            cell=geometry.cell[0],
            layout=layout,
            periodic=geometry.periodic,
        )
        slab = rows[0] // slab_rows
        index_in_slab = members[offsets[slab] : offsets[slab + 1]]
        pos, hsml, amount = pos[index_in_slab], hsml[index_in_slab], amount[index_in_slab]
        level = level[index_in_slab]
    fine = np.flatnonzero(level == 0)
    snsb.deposit_checked(pos[fine], hsml[fine], amount[fine], out, target, method=method,
                         kernel=kernel, slab=rows)
    fields = [out]
    for lev in range(1, 0 if plan is None else plan.max_level + 1):
        lattice = plan.lattice(lev)
        r0, r1, _ = plan.coarse_rows(lattice, rows)
        field = np.zeros((max(r1 - r0, 0), *lattice.geometry.shape[1:]))
        members = np.flatnonzero(level == lev)
        if members.size and r1 > r0:
            plan.deposit_coarse(lattice, pos[members], hsml[members], amount[members], kernel,
                                field, (r0, r1))
        fields.append(field)
    return fields


def _add(*parts: np.ndarray) -> np.ndarray:
    total = parts[0].copy()
    for part in parts[1:]:
        total += part
    return total


def _add_fields(*parts: list[np.ndarray]) -> list[np.ndarray]:
    # The sum of partials that are lists of arrays (a slab and its coarse levels).
    return [_add(*fields) for fields in zip(*parts, strict=True)]


def _finish(
    fields: list[np.ndarray],
    rows: tuple[int, int],
    target: Target,
    method: str,
    kernel: str,
    levels: int | None,
    tolerance: float,
) -> np.ndarray:
    # Carry the summed coarse levels down into the slab.
    out = fields[0]
    plan = snsb.level_plan(target.geometry, method, levels, tolerance, kernel)
    if plan is not None:
        coarse = {}
        for lev, field in enumerate(fields[1:], start=1):
            if field.size and field.any():
                coarse[lev] = (field, plan.coarse_rows(plan.lattice(lev), rows))
        plan.finish(out, rows, coarse)
    return out


def _tree_sum(parts: list[Any], split_every: int, add: Any = _add) -> Any:
    while len(parts) > 1:
        parts = [
            dask.delayed(add, pure=True)(*parts[i : i + split_every])
            for i in range(0, len(parts), split_every)
        ]
    return parts[0]


def _blocks(positions: Any, smoothing_lengths: Any, amounts: Any) -> list[tuple]:
    positions, smoothing_lengths, amounts = _aligned(positions, smoothing_lengths, amounts)
    return list(
        zip(
            positions.to_delayed()[:, 0].tolist(),
            smoothing_lengths.to_delayed().tolist(),
            amounts.to_delayed().tolist(),
            strict=True,
        )
    )


def _aligned(positions: Any, smoothing_lengths: Any, amounts: Any) -> tuple[da.Array, ...]:
    # Checked dask arrays whose blocks along axis 0 coincide (positions set them).
    positions = da.asarray(positions)
    smoothing_lengths = da.asarray(smoothing_lengths)
    amounts = da.asarray(amounts)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise InputError(f"positions must have shape (N, 3), got {positions.shape}")
    n = positions.shape[0]
    for name, array in (("smoothing_lengths", smoothing_lengths), ("amounts", amounts)):
        if array.shape != (n,):
            raise InputError(f"{name} must have shape ({n},) like positions, got {array.shape}")
    if n == 0:
        raise InputError("positions is empty: no particles to map")
    positions = positions.rechunk({1: 3})
    rows = positions.chunks[0]
    smoothing_lengths = smoothing_lengths.rechunk((rows,))
    amounts = amounts.rechunk((rows,))
    return positions, smoothing_lengths, amounts


def _partial_of_chunk(
    index: int, chunk: tuple[np.ndarray, np.ndarray, np.ndarray], *options: Any
) -> list[np.ndarray]:
    # A delayed chunk arrives as one (positions, smoothing_lengths, amounts) value;
    # ``options`` are _partial's arguments after the particles.
    positions, smoothing_lengths, amounts = chunk
    return _partial(index, positions, smoothing_lengths, amounts, *options)


def _reduce(
    blocks: list[Any],
    target: Target,
    method: str,
    kernel: str,
    slab_rows: int | None,
    split_every: int,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> da.Array:
    # ``blocks``: per particle block, a triple of delayed arrays or one delayed triple.
    method = snsb.check_method(method, streaming=True)
    kernel = check_kernel(kernel)
    level_count = multilevel.check_levels(levels)
    tolerance = multilevel.check_tolerance(tolerance)
    geometry = target.geometry
    if split_every < 2:
        raise InputError(f"split_every must be >= 2, got {split_every}")
    n0 = geometry.shape[0]
    rows = n0 if slab_rows is None else max(1, min(int(slab_rows), n0))
    layout = SlabLayout(n0, rows)
    partial = dask.delayed(_partial, pure=True)
    partial_of_chunk = dask.delayed(_partial_of_chunk, pure=True)
    slabs = []
    for s in range(layout.n_slabs):
        bounds = layout.bounds(s)
        options = (bounds, rows, target, method, kernel, level_count, tolerance)
        parts = [
            partial(b, *block, *options) if isinstance(block, tuple)
            else partial_of_chunk(b, block, *options)
            for b, block in enumerate(blocks)
        ]
        total = dask.delayed(_finish, pure=True)(_tree_sum(parts, split_every, _add_fields),
                                                 bounds, target, method, kernel, level_count,
                                                 tolerance)
        slab_shape = (bounds[1] - bounds[0], *geometry.shape[1:])
        slabs.append(da.from_delayed(total, shape=slab_shape, dtype=np.float64))
    return slabs[0] if len(slabs) == 1 else da.concatenate(slabs, axis=0)


def map_particles(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    target: Target,
    *,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    slab_rows: int | None = None,
    split_every: int = 4,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> da.Array:
    """Map dask particle arrays onto a :class:`mapper.Target`, lazily.

    The one implementation behind :func:`grid` and :func:`project`: each particle
    block is deposited on its own into a partial grid, and the partials are summed in
    a tree, giving :func:`mapper.map_particles`'s result to rounding.

    Parameters
    ----------
    positions : dask.array.Array or array_like
        Shape (N, 3), length units; its blocks along axis 0 are the work units.
    smoothing_lengths : dask.array.Array or array_like
        Kernel support radii H, shape (N,) (rechunked to match ``positions``).
    amounts : dask.array.Array or array_like
        Extensive per-particle amounts, shape (N,).
    target : mapper.Target
        The 3D grid or 2D projection.
    method, kernel
        As for :func:`mapper.grid` (one of :attr:`mapper.Gridder.METHODS`).
    slab_rows : int, optional
        Cut the grid into slabs of this many cells along axis 0: every task then
        holds one slab, not the whole grid (for grids larger than a worker's memory).
    split_every : int
        Fan-in of the tree sum of partial grids.
    levels, tolerance
        As for :func:`mapper.grid`. The partials carry the coarse levels' deposits,
        carried down once after the sum.

    Returns
    -------
    dask.array.Array
        Amount per unit volume (area), shape ``target.shape``, float64, chunked by
        slab along axis 0. Errors in a block (NaN, mismatched lengths) name the block
        index when computed.
    """
    if not isinstance(target, Target):
        raise InputError(f"target must be a mapper.Target, got {type(target).__name__}")
    return _reduce(_blocks(positions, smoothing_lengths, amounts), target, method, kernel,
                   slab_rows, split_every, levels, tolerance)


def map_delayed(
    chunks: Any,
    target: Target,
    *,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    slab_rows: int | None = None,
    split_every: int = 4,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> da.Array:
    """Map delayed particle chunks onto a :class:`mapper.Target`, lazily.

    As :func:`map_particles`, for chunks that the workers make themselves (read from
    files, selected, transformed): each chunk is deposited where it was made, and only
    the partial grids travel to be tree-summed.

    Parameters
    ----------
    chunks : sequence of dask.delayed.Delayed
        Each computes to a ``(positions, smoothing_lengths, amounts)`` triple: shapes
        (n, 3), (n,) and (n,), length units, kernel support radii H, extensive amounts;
        n may differ between chunks and be 0.
    target : mapper.Target
        The 3D grid or 2D projection.
    method, kernel, slab_rows, split_every, levels, tolerance
        As for :func:`map_particles`.

    Returns
    -------
    dask.array.Array
        Amount per unit volume (area), shape ``target.shape``, float64, chunked by
        slab along axis 0. A bad chunk (NaN, mismatched lengths) raises when computed,
        naming its index in ``chunks``.
    """
    if not isinstance(target, Target):
        raise InputError(f"target must be a mapper.Target, got {type(target).__name__}")
    chunks = list(chunks)
    if not chunks:
        raise InputError("chunks is empty: no particles to map")
    for index, chunk in enumerate(chunks):
        if not isinstance(chunk, Delayed):
            raise InputError(
                f"chunk {index}: expected a dask.delayed value, got {type(chunk).__name__}"
            )
    return _reduce(chunks, target, method, kernel, slab_rows, split_every, levels, tolerance)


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
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> da.Array:
    """3D grid of dask particle arrays, lazily, as :func:`mapper.grid` computes it.

    :func:`map_particles` on ``Target.grid(box, shape, periodic=periodic)``.

    Parameters
    ----------
    positions, smoothing_lengths, amounts, method, kernel, slab_rows, split_every, levels
        As for :func:`map_particles` (and ``tolerance``).
    box, shape, periodic
        As for :func:`mapper.grid`.

    Returns
    -------
    dask.array.Array
        Amount per unit volume, shape ``shape``, float64, chunked by slab along axis 0.
    """
    return map_particles(positions, smoothing_lengths, amounts,
                         Target.grid(box, shape, periodic=periodic), method=method,
                         kernel=kernel, slab_rows=slab_rows, split_every=split_every,
                         levels=levels, tolerance=tolerance)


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
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> da.Array:
    """Native-2D projection of dask particle arrays, as :func:`mapper.project`.

    :func:`map_particles` on ``Target.projection(box, shape, axis=axis, periodic=periodic)``.

    Parameters
    ----------
    positions, smoothing_lengths, amounts, method, kernel, slab_rows, split_every, levels
        As for :func:`map_particles` (and ``tolerance``).
    box, shape, axis, periodic
        As for :func:`mapper.project` (``shape`` has 2 entries).

    Returns
    -------
    dask.array.Array
        Amount per unit area over the two remaining axes in increasing order.
    """
    return map_particles(positions, smoothing_lengths, amounts,
                         Target.projection(box, shape, axis=axis, periodic=periodic),
                         method=method, kernel=kernel, slab_rows=slab_rows,
                         split_every=split_every, levels=levels, tolerance=tolerance)


# -- one out-of-core gridder per part of the rows --------------------------------------


class _ParticleArrays:
    """The three dask particle arrays, opaque to dask.

    Passed to a part task as a plain object, so that dask does not turn the arrays
    into dependencies of the task (which would compute every particle on one worker
    before the task starts); the task computes them block by block itself.
    """

    __slots__ = ("amounts", "positions", "smoothing_lengths")

    def __init__(self, positions: da.Array, smoothing_lengths: da.Array, amounts: da.Array):
        self.positions = positions
        self.smoothing_lengths = smoothing_lengths
        self.amounts = amounts

    @property
    def n_blocks(self) -> int:
        """Number of particle blocks (along axis 0)."""
        return int(self.positions.numblocks[0])

    def block(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Block ``index`` of the three arrays, computed in this process."""
        return dask.compute(
            self.positions.blocks[index, 0],
            self.smoothing_lengths.blocks[index],
            self.amounts.blocks[index],
            scheduler="sync",
        )


def _stats_summary(stats: dict[str, Any]) -> dict[str, Any]:
    keys = ("limit", "peak_resident_bytes", "bytes_written", "bytes_read", "swap_outs", "swap_ins")
    return {key: int(stats.get(key, 0)) for key in keys}


def _grid_part(
    part: int,
    rows: tuple[int, int],
    particles: _ParticleArrays,
    temporary: str,
    options: dict[str, Any],
    worker_budget: int,
    swap_dir: str | None,
    pass_bytes: int | None,
) -> dict[str, Any]:
    # One part task: an out-of-core gridder of rows [start, stop) fed every particle
    # block, its rows written into the store slab by slab.
    started = time.perf_counter()
    manager = ooc.MemoryManager(worker_budget, swap_dir=swap_dir, swap_policy="extend")
    try:
        with Gridder(rows=rows, manager=manager, pass_bytes=pass_bytes, **options) as gridder:
            for index in range(particles.n_blocks):
                if is_abandoned(temporary):
                    raise RuntimeError(f"part {part}: the store was abandoned (another failed)")
                gridder.add_chunk(particles.block(index))
            result = gridder.result()
            for start, _, slab in result.iter_blocks(const=True):
                write_rows(temporary, rows[0] + start, slab)
            result.free()
            diagnostics = gridder.diagnostics()
        diagnostics["rows"] = list(diagnostics["rows"])
        diagnostics["ooc"] = _stats_summary(manager.stats())
    finally:
        manager.close()
    diagnostics["part"] = part
    diagnostics["wall_s"] = time.perf_counter() - started
    return diagnostics


def _current_client() -> Any:
    try:
        from distributed import get_client
    except ImportError:
        return None
    try:
        return get_client()
    except ValueError:
        return None


def _part_bounds(cuts: list[int], step: int, n0: int) -> list[tuple[int, int]]:
    return [(min(a * step, n0), min(b * step, n0)) for a, b in itertools.pairwise(cuts)]


def equal_part_rows(n0: int, step: int, parts: int) -> list[tuple[int, int]]:
    """Rows of ``parts`` parts of about equal size, boundaries multiples of ``step``.

    Parameters
    ----------
    n0 : int
        Rows of the grid along axis 0.
    step : int
        Granularity of the boundaries (zarr chunk rows).
    parts : int
        Number of parts wanted; fewer when there are fewer than ``parts`` steps.

    Returns
    -------
    list of (int, int)
        Half-open row ranges partitioning ``range(n0)``, in order.
    """
    n_groups = -(-n0 // step)
    parts = max(1, min(parts, n_groups))
    cuts = [round(k * n_groups / parts) for k in range(parts + 1)]
    return _part_bounds(cuts, step, n0)


def balanced_part_rows(work: np.ndarray, step: int, parts: int) -> list[tuple[int, int]]:
    """Rows of ``parts`` parts of about equal estimated work, boundaries multiples of ``step``.

    Parameters
    ----------
    work : numpy.ndarray
        Estimated work per row along axis 0, shape (n0,) (see ``mapper._slabs.row_work``).
    step : int
        Granularity of the boundaries (zarr chunk rows).
    parts : int
        Number of parts wanted; fewer when there are fewer than ``parts`` steps.

    Returns
    -------
    list of (int, int)
        Half-open row ranges partitioning ``range(n0)``, every part at least one step.
    """
    n0 = work.shape[0]
    groups = np.add.reduceat(np.asarray(work, dtype=np.float64), np.arange(0, n0, step))
    n_groups = groups.shape[0]
    parts = max(1, min(parts, n_groups))
    cumulative = np.concatenate([[0.0], np.cumsum(groups)])  # work before group b
    cuts = [0]
    for k in range(1, parts):
        target = cumulative[-1] * k / parts
        b = int(np.searchsorted(cumulative, target))
        if b > 0 and target - cumulative[b - 1] < cumulative[min(b, n_groups)] - target:
            b -= 1
        # Every part keeps at least one group.
        cuts.append(min(max(b, cuts[-1] + 1), n_groups - (parts - k)))
    cuts.append(n_groups)
    return _part_bounds(cuts, step, n0)


def _block_row_work(
    index: int, positions: np.ndarray, smoothing_lengths: np.ndarray, options: dict[str, Any]
) -> np.ndarray:
    pos, hsml, _ = validate_chunk(index, (positions, smoothing_lengths, np.zeros(len(positions))))
    target: Target = options["target"]
    pos = target.view(pos)
    geometry = target.geometry
    cells = np.asarray(geometry.cell)
    return row_work(
        pos[:, geometry.axes[0]],
        snsb.support_reach(hsml, options["method"], cells),
        origin=geometry.lower[0],
        cell_sizes=cells,
        n_cells=geometry.shape[0],
        periodic=geometry.periodic,
    )


def _estimated_row_work(blocks: list[tuple], options: dict[str, Any]) -> np.ndarray:
    task = dask.delayed(_block_row_work, pure=True)
    per_block = [task(b, pos, hsml, options) for b, (pos, hsml, _) in enumerate(blocks)]
    (work,) = dask.compute(_tree_sum(per_block, 8))
    work = np.asarray(work, dtype=np.float64)
    return work + _ROW_COST_SHARE * work.sum() / work.shape[0]


def _run_parts(
    bounds: list[tuple[int, int]],
    particles: _ParticleArrays,
    temporary: Path,
    options: dict[str, Any],
    worker_budget: int,
    swap_dir: str | None,
    pass_bytes: int | None,
) -> list[dict[str, Any]]:
    arguments = [
        (k, rows, particles, str(temporary), options, worker_budget, swap_dir, pass_bytes)
        for k, rows in enumerate(bounds)
    ]
    client = _current_client()
    if client is None:
        return [_grid_part(*args) for args in arguments]
    tag = temporary.name.rsplit("-", 1)[-1]
    futures = [
        client.submit(_grid_part, *args, key=f"grid_to_zarr-{tag}-part-{args[0]}", pure=False)
        for args in arguments
    ]
    try:
        return client.gather(futures)
    except BaseException:
        # Stop the other parts (they see the abandoned store at their next block)
        # and let them end before the store is removed, so that no late write
        # recreates its directory.
        abandon_store(temporary)
        try:
            from distributed import wait

            wait(futures, timeout=_ABORT_GRACE_S)
        except (Exception, KeyboardInterrupt):
            pass
        client.cancel(futures)
        raise


def map_to_zarr(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    path: Any,
    target: Target,
    *,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    parts: int | None = None,
    worker_budget: int | str = "1GiB",
    swap_dir: str | None = None,
    pass_bytes: int | str | None = None,
    overwrite: bool = False,
    balance: bool = True,
    attributes: dict[str, Any] | None = None,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> Path:
    """Map dask particle arrays onto a :class:`mapper.Target`, in parts, into zarr.

    The one implementation behind :func:`grid_to_zarr` and :func:`project_to_zarr`,
    which describe it in full.

    Parameters
    ----------
    positions, smoothing_lengths, amounts, path
        As for :func:`grid_to_zarr`.
    target : mapper.Target
        The 3D grid or 2D projection.
    method, kernel, parts, worker_budget, swap_dir, pass_bytes, overwrite, balance
        As for :func:`grid_to_zarr`.
    attributes : dict, optional
        Extra JSON attributes of the store.
    levels, tolerance
        As for :func:`mapper.grid` (stored with the grid).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if not isinstance(target, Target):
        raise InputError(f"target must be a mapper.Target, got {type(target).__name__}")
    options = {
        "target": target,
        "method": snsb.check_method(method, streaming=True),
        "kernel": check_kernel(kernel),
        "levels": "auto" if multilevel.check_levels(levels) is None else int(levels),
        "tolerance": multilevel.check_tolerance(tolerance),
    }
    geometry = target.geometry
    budget = ooc.parse_size(worker_budget, "worker_budget")
    if pass_bytes is not None:
        pass_bytes = ooc.parse_size(pass_bytes, "pass_bytes")
    if parts is None:
        client = _current_client()
        parts = len(client.nthreads()) if client is not None else _DEFAULT_PARTS
    if int(parts) < 1:
        raise InputError(f"parts must be >= 1, got {parts}")
    arrays = _aligned(positions, smoothing_lengths, amounts)
    n0 = geometry.shape[0]
    # Zarr chunks tile every gridder's slabs (slab rows are a multiple of the chunk rows
    # and the parts start on chunk boundaries): no two writers share a chunk.
    slab_rows = min(default_slab_rows(geometry.shape, budget), n0)
    chunks = default_chunks(geometry.shape, 8, rows=slab_rows)
    if balance:
        work = _estimated_row_work(_blocks(*arrays), options)
        bounds = balanced_part_rows(work, chunks[0], int(parts))
    else:
        bounds = equal_part_rows(n0, chunks[0], int(parts))
    meta = {**store_attributes(target, options["method"], options["kernel"]),
            "levels": options["levels"], "tolerance": options["tolerance"],
            **(attributes or {})}
    # Absolute, so that workers with another working directory find the store.
    path = Path(path).absolute()
    temporary = create_partial_store(
        path, geometry.shape, np.float64, chunks=chunks, attributes=meta, overwrite=overwrite
    )
    try:
        diagnostics = _run_parts(
            bounds, _ParticleArrays(*arrays), temporary, options, budget, swap_dir, pass_bytes
        )
        summary = {
            "parts": diagnostics,
            "part_rows": [list(rows) for rows in bounds],
            "amount_added": float(sum(d["amount_added"] for d in diagnostics)),
        }
        return finish_store(temporary, path, overwrite=overwrite, attributes=summary)
    except BaseException:
        discard_store(temporary)
        raise


def grid_to_zarr(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    path: Any,
    *,
    box: Any,
    shape: Any,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    parts: int | None = None,
    worker_budget: int | str = "1GiB",
    swap_dir: str | None = None,
    pass_bytes: int | str | None = None,
    overwrite: bool = False,
    balance: bool = True,
    attributes: dict[str, Any] | None = None,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> Path:
    """3D grid of dask particle arrays, out of core in parts, written to a zarr store.

    The grid is cut along axis 0 into ``parts`` row ranges; one task per part runs an
    out-of-core :class:`mapper.Gridder` of those rows under its own
    ``ooc.MemoryManager(worker_budget, swap_dir=swap_dir)``, computes every particle
    block itself, and writes its rows into the store slab by slab. The store reads as
    complete only once every part has finished (see :mod:`mapper.zarr_io`); on any
    failure (an error in a task, a KeyboardInterrupt here, a worker killed more often
    than dask retries) the temporary store is removed and nothing at ``path`` reads as
    complete. A part that dask retries after a killed worker rewrites all its rows.

    Parameters
    ----------
    positions : dask.array.Array or array_like
        Shape (N, 3), length units; its blocks along axis 0 are read one at a time by
        every part. The arrays travel to the workers as task graphs and are computed
        there, so they must be computable in any process (``da.from_zarr``, or
        ``da.from_delayed`` readers that open an HDF5 file themselves; not arrays
        holding open file handles). Arrays over in-memory numpy data (``da.from_array``
        of a numpy array, or plain numpy input) are copied whole to every part.
    smoothing_lengths : dask.array.Array or array_like
        Kernel support radii H, shape (N,) (rechunked to match ``positions``).
    amounts : dask.array.Array or array_like
        Extensive per-particle amounts, shape (N,).
    path : str or os.PathLike
        Destination zarr v3 store, on a file system that every worker sees.
    box, shape, method, kernel, periodic
        As for :func:`mapper.grid`; ``method`` may be any of :attr:`Gridder.METHODS`.
    parts : int, optional
        Number of row ranges (tasks); default the number of workers of the current
        ``dask.distributed`` client, else 2. Without a client the parts run one after
        the other in this process.
    worker_budget : int or str
        ``ooc`` memory budget of each part's gridder (slabs and particle buckets),
        bytes or a size string. A worker process needs about this plus the deposit
        scratch (two thread-private copies of a slab band, at most 256 MiB), the
        particle block in flight and the interpreter. The deposit kernels of every part
        run on ``NUMBA_NUM_THREADS`` threads (all cores by default): where several
        workers share a machine, give each its share (``LocalCluster(...,
        env={"NUMBA_NUM_THREADS": "4"})``), or they oversubscribe the cores.
    swap_dir : str, optional
        Directory of each part's swap files (default the system temp directory).
    pass_bytes : int or str, optional
        Bucket volume that makes a part's gridder run a pass over its slabs (default
        ``worker_budget``). Each pass swaps the part's slabs in and out once, so a
        larger value means fewer passes, and more bucket blocks swapped out meanwhile.
    overwrite : bool
        Replace an existing store at ``path`` (only once the new one is complete).
    balance : bool
        Choose the part boundaries for about equal estimated work (one cheap pass over
        the positions and smoothing lengths: particle-cell pairs per row); else equal
        rows. Boundaries are multiples of the zarr chunk rows either way.
    attributes : dict, optional
        Extra JSON attributes of the store.
    levels, tolerance
        As for :func:`mapper.grid` (stored with the grid).

    Returns
    -------
    pathlib.Path
        ``path``. Amount per unit volume, shape ``shape``, indexed ``[ix, iy, iz]``;
        open it with :func:`mapper.open_grid`. The store's attributes hold the run's
        diagnostics: ``part_rows`` (the row ranges), ``parts`` (per part the
        :meth:`Gridder.diagnostics`, its ``ooc`` counters ``peak_resident_bytes``,
        ``bytes_written``, ``bytes_read``, ``swap_outs``, ``swap_ins``, and ``wall_s``)
        and ``amount_added`` (sum of all particles' amounts).

    Raises
    ------
    ValueError
        On bad arguments; a bad particle block (NaN, mismatched lengths) raises when
        computed, naming the block index (``chunk i``).
    FileExistsError
        When ``path`` exists and ``overwrite`` is false.
    """
    return map_to_zarr(
        positions, smoothing_lengths, amounts, path,
        Target.grid(box, shape, periodic=periodic), method=method, kernel=kernel, parts=parts,
        worker_budget=worker_budget, swap_dir=swap_dir, pass_bytes=pass_bytes,
        overwrite=overwrite, balance=balance, attributes=attributes, levels=levels,
        tolerance=tolerance,
    )  # fmt: skip


def project_to_zarr(
    positions: Any,
    smoothing_lengths: Any,
    amounts: Any,
    path: Any,
    *,
    box: Any,
    shape: Any,
    axis: int = 2,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    parts: int | None = None,
    worker_budget: int | str = "1GiB",
    swap_dir: str | None = None,
    pass_bytes: int | str | None = None,
    overwrite: bool = False,
    balance: bool = True,
    attributes: dict[str, Any] | None = None,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> Path:
    """Native-2D projection of dask particle arrays, in parts, written to a zarr store.

    As :func:`grid_to_zarr`, the parts being row ranges of axis 0 of the map.

    Parameters
    ----------
    positions, smoothing_lengths, amounts, path
        As for :func:`grid_to_zarr`.
    box, shape, axis, method, kernel, periodic
        As for :func:`mapper.project` (``shape`` has 2 entries).
    parts, worker_budget, swap_dir, pass_bytes, overwrite, balance, attributes, levels
        As for :func:`grid_to_zarr` (and ``tolerance``).

    Returns
    -------
    pathlib.Path
        ``path``: amount per unit area over the two remaining axes in increasing order.
    """
    return map_to_zarr(
        positions, smoothing_lengths, amounts, path,
        Target.projection(box, shape, axis=axis, periodic=periodic), method=method,
        kernel=kernel, parts=parts,
        worker_budget=worker_budget, swap_dir=swap_dir, pass_bytes=pass_bytes,
        overwrite=overwrite, balance=balance, attributes=attributes, levels=levels,
        tolerance=tolerance,
    )  # fmt: skip
