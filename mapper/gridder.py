"""Streaming gridding: particle chunk after particle chunk, grids larger than memory.

A :class:`Gridder` accumulates chunks of particles into a 3D grid or a native-2D
projection. Each particle's contribution depends on that particle and the grid alone
(SNSB's S value is a sum over the full grid of the particle's own kernel), so the sum
of per-chunk deposits equals the in-core result to rounding.

When the grid fits the memory budget it is one block and each chunk is deposited as
it arrives. When it does not, the grid is cut along axis 0 into slabs, each an
``ooc`` block. Every particle is appended (with its S value, computed over the full
grid) to the bucket of each slab its support overlaps; buckets are ``ooc`` blocks
too, so they spill to swap when memory runs short. A *pass* then pins each slab once
and deposits its whole bucket: a slab is swapped in once per pass, not once per chunk.
A pass runs when the buckets exceed ``pass_bytes`` and at :meth:`Gridder.result`.

A gridder may own only rows ``[start, stop)`` of the full grid along axis 0
(``rows=``): its slabs then cover those rows, it keeps only the particles whose support
overlaps them (and computes S values for those alone), and the sub-grids of a
partition of the rows are exactly the rows of the full grid. This is the domain
decomposition of :func:`mapper.distributed.grid_to_zarr`: one gridder per part.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable
from types import TracebackType
from typing import Any

import numpy as np

from sphooc import ooc
from sphooc.errors import InputError
from sphooc.mapper import multilevel, snsb
from sphooc.mapper._checks import Geometry, check_kernel
from sphooc.mapper._chunks import iter_chunks, n_particles_hint, validate_chunk
from sphooc.mapper._slabs import SlabLayout, members_of_ranges, slab_ranges
from sphooc.mapper.target import Target, as_target

__all__ = [
    "Gridder",
    "default_slab_rows",
    "fits_in_core",
    "grid_chunks",
    "map_chunks",
    "project_chunks",
]

# The gridder's named shares of its manager's budget (MemoryManager.share): the grid
# (kept as one block when it fits this share; out of core, a slab, its two
# thread-private deposit copies and a bucket block being drained stay within it) ...
_GRID_SHARE = ("mapper.grid", 0.5)
# ... and the unsealed numpy tails of all buckets, outside the manager.
_BUCKET_TAILS_SHARE = ("mapper.bucket_tails", 1.0 / 8.0)
# The grid is kept as one block when it takes at most this fraction of the budget.
_IN_CORE_FRACTION = _GRID_SHARE[1]
# A slab takes at most this fraction of the budget: the deposit kernels add two
# thread-private copies of the slab (outside the manager), and buckets need room.
_SLAB_FRACTION = 1.0 / 16.0
# The deposit kernels' thread-private scratch (outside the manager) takes at most this
# fraction of the budget; a grid wider than that is deposited band by band.
_SCRATCH_FRACTION = 1.0 / 4.0
# Bucket blocks are sealed into ooc blocks once they hold this many particles.
_BUCKET_PARTICLES = 1 << 15
# Particles handed to one slab-deposit call (at most about 12 MiB of records).
_DEPOSIT_BATCH = 1 << 18


def default_slab_rows(shape: tuple[int, ...], limit: int) -> int:
    """Rows per slab that a :class:`Gridder` picks for a grid too large for ``limit``.

    Parameters
    ----------
    shape : tuple of int
        Grid shape (3D, or 2D for a projection).
    limit : int
        Memory budget of the gridder's manager, bytes.

    Returns
    -------
    int
        Rows along axis 0 per slab: a slab takes at most 1/16 of the budget.

    Raises
    ------
    ValueError
        When one row of the grid does not fit that share of the budget.
    """
    row_bytes = 8 * math.prod(shape[1:])
    rows = int(_SLAB_FRACTION * limit // row_bytes)
    if rows < 1:
        raise InputError(
            f"shape: one row of the grid ({row_bytes} bytes) does not fit "
            f"{_SLAB_FRACTION:g} of the memory budget ({limit} bytes)"
        )
    return rows


def fits_in_core(shape: tuple[int, ...], limit: int) -> bool:
    """Whether a :class:`Gridder` keeps a grid of ``shape`` as one block under ``limit``."""
    return 8 * math.prod(shape) <= _IN_CORE_FRACTION * limit


class _Bucket:
    """Particles waiting for one slab: sealed ooc blocks plus a short numpy tail."""

    __slots__ = ("blocks", "n_pending", "pending")

    def __init__(self) -> None:
        self.blocks: list[tuple[Any, int]] = []
        self.pending: list[np.ndarray] = []
        self.n_pending = 0


class Gridder:
    """Accumulate particle chunks into a grid that may exceed the memory budget.

    Parameters
    ----------
    box : sequence
        ``((x0, x1), (y0, y1), (z0, z1))``, length units.
    shape : int or tuple of int
        Cells per axis: 3 ints for a 3D grid, 2 for a projection.
    method : str
        One of :data:`mapper.snsb.STREAMING_METHODS` (``"snsb"``, ``"sph"``,
        ``"broadened"``, ``"ngp"``, ``"cic"``, ``"tsc"``).
    kernel : str
        SPH kernel name (see :mod:`sphooc.sph.kernels`).
    periodic : bool
        Whether the box is periodic (supports wrap across it).
    axis : int, optional
        Build the native-2D projection along this axis (as :func:`mapper.project`)
        instead of a 3D grid. ``projection_axis`` is an older name for it.
    target : mapper.Target, optional
        The grid or projection, instead of ``box``, ``shape``, ``axis`` and
        ``periodic``.
    manager : ooc.MemoryManager, optional
        Memory manager holding slabs and buckets; the process default when omitted.
    rows : (int, int), optional
        Rows ``[start, stop)`` of the full grid along axis 0 that this gridder holds
        (default all). S values and geometry stay those of the full grid, so the
        sub-grids of a partition of the rows are the rows of the full grid; a chunk's
        particles whose support misses the rows are dropped before any work.
    slab_rows : int, optional
        Cells per slab along axis 0 (slabs start at ``rows[0]``); chosen from the
        budget when omitted.
    pass_bytes : int, optional
        Bucket volume that triggers a pass over the slabs (default: the budget).
    bucket_block : int, optional
        Particles per sealed bucket block (the unit swapped out when buckets spill);
        by default 32768, or fewer so that a block takes at most 1/16 of the budget
        and the unsealed tails of all buckets (numpy, outside the manager) at most 1/8.
    keep_s_values : bool
        Keep every particle's S value (8 bytes each, in ooc blocks) for
        :meth:`s_values` (whole-axis gridders only).
    levels : int or "auto"
        Grid levels, as for :func:`mapper.grid` (``"snsb"``, ``"sph"``,
        ``"broadened"``). Particles of the coarser levels are deposited chunk by chunk
        onto coarse lattices (``ooc`` arrays) and carried down once, in
        :meth:`result`, so the result is that of :func:`mapper.grid` to rounding.
    tolerance : float
        Target relative L1 difference from the single-level map (default 1e-3).

    Notes
    -----
    The result has the units of :func:`mapper.grid` (amount per unit volume) or
    :func:`mapper.project` (amount per unit area).
    """

    #: The gridding methods a gridder accepts.
    METHODS = snsb.STREAMING_METHODS

    def __init__(
        self,
        box: Any = None,
        shape: Any = None,
        *,
        method: str = "snsb",
        kernel: str = "cubic_spline",
        periodic: bool = False,
        axis: int | None = None,
        target: Target | None = None,
        projection_axis: int | None = None,
        manager: Any = None,
        rows: tuple[int, int] | None = None,
        slab_rows: int | None = None,
        pass_bytes: int | None = None,
        bucket_block: int | None = None,
        keep_s_values: bool = False,
        levels: int | str = "auto",
        tolerance: float = multilevel.DEFAULT_TOLERANCE,
    ) -> None:
        if projection_axis is not None:
            if axis is not None:
                raise InputError("give axis= (projection_axis is its older name), not both")
            axis = projection_axis
        self.method = snsb.check_method(method, streaming=True)
        self.kernel = check_kernel(kernel)
        #: The grid or projection being made.
        self.target: Target = as_target(target, box, shape, axis=axis, periodic=periodic)
        self.periodic = self.target.periodic
        self.axis = self.target.axis
        self.box = self.target.bounds
        self.geometry: Geometry = self.target.geometry
        self.shape: tuple[int, ...] = self.target.shape
        self.rows: tuple[int, int] = _check_rows(rows, self.shape[0])
        self.whole = self.rows == (0, self.shape[0])
        #: Shape of the rows held: ``(stop - start, *shape[1:])``.
        self.held_shape: tuple[int, ...] = (self.rows[1] - self.rows[0], *self.shape[1:])
        if keep_s_values and not self.whole:
            raise InputError("keep_s_values: only a gridder of the whole axis keeps S values")
        self.levels = multilevel.check_levels(levels)
        self.tolerance = multilevel.check_tolerance(tolerance)
        self._plan = snsb.level_plan(self.geometry, self.method, self.levels, self.tolerance,
                                     self.kernel)
        # Coarse lattices by level: (ooc array of the held lattice rows, (r0, r1, wrap)).
        self._coarse: dict[int, tuple[Any, tuple[int, int, bool]]] = {}
        self._manager = manager if manager is not None else ooc.get_manager()
        limit = int(self._manager.limit)
        self._shares = [self._manager.share(*_GRID_SHARE),
                        self._manager.share(*_BUCKET_TAILS_SHARE)]
        try:
            self._lay_out(limit, slab_rows, pass_bytes, bucket_block, keep_s_values)
        except BaseException:
            for share in self._shares:
                share.release()
            raise

    def _lay_out(self, limit: int, slab_rows: int | None, pass_bytes: int | None,
                 bucket_block: int | None, keep_s_values: bool) -> None:
        # Slabs, buckets and counters, sized by the budget shares held.
        self.in_core = slab_rows is None and fits_in_core(self.held_shape, limit)
        if slab_rows is None:
            slab_rows = (
                self.held_shape[0] if self.in_core else default_slab_rows(self.shape, limit)
            )
        if slab_rows < 1:
            raise InputError(f"slab_rows must be >= 1, got {slab_rows}")
        self.layout = SlabLayout(self.held_shape[0], min(int(slab_rows), self.held_shape[0]))
        self.pass_bytes = int(pass_bytes) if pass_bytes is not None else limit
        self._n_columns = 6 if self.method == "snsb" else 5
        if bucket_block is None:
            # Small budgets get small bucket blocks: one must never need the whole budget.
            # The numpy tails of all buckets (each up to one block, outside the manager)
            # stay within 1/8 of the budget however many slabs there are.
            record = 8 * self._n_columns
            bucket_block = max(
                1,
                min(
                    _BUCKET_PARTICLES,
                    limit // (16 * record),
                    self._shares[1].nbytes // (record * self.layout.n_slabs),
                ),
            )
        if bucket_block < 1:
            raise InputError(f"bucket_block must be >= 1, got {bucket_block}")
        self._bucket_block = int(bucket_block)
        self._keep_s = bool(keep_s_values)
        self._grid = ooc.ManagedArray(
            self.held_shape, np.float64, block_rows=self.layout.rows, manager=self._manager
        )
        self._slabs = [self._grid.block(s) for s in range(self.layout.n_slabs)]
        self._buckets = [_Bucket() for _ in self._slabs]
        self._bucket_bytes = 0
        self._s_blocks: list[Any] = []
        self._result: Any = None
        self._counters = {
            "n_chunks": 0,
            "n_particles": 0,
            "n_touching": 0,
            "amount_added": 0.0,
            "amount_s_zero": 0.0,
            "passes": 0,
            "slab_pins": 0,
            "bucketed_particles": 0,
            "peak_bucket_bytes": 0,
        }

    # -- accumulation ---------------------------------------------------------------

    def add(self, positions: Any, smoothing_lengths: Any, amounts: Any) -> None:
        """Add one chunk of particles.

        Parameters
        ----------
        positions : array_like
            Shape (n, 3), length units.
        smoothing_lengths : array_like
            Kernel support radii H, shape (n,), length units, > 0.
        amounts : array_like
            Extensive amount per particle (mass, ...), shape (n,).

        Raises
        ------
        ValueError
            When the chunk is malformed; the message names its index.
        """
        self.add_chunk((positions, smoothing_lengths, amounts))

    def add_chunk(self, chunk: Any) -> None:
        """Add one ``(positions, smoothing_lengths, amounts)`` triple (see :meth:`add`)."""
        with snsb.scratch_limit(int(_SCRATCH_FRACTION * self._manager.limit)):
            self._add_chunk(chunk)

    def _add_chunk(self, chunk: Any) -> None:
        if self._result is not None:
            raise RuntimeError("Gridder.add called after result()")
        index = self._counters["n_chunks"]
        pos, hsml, amount = validate_chunk(index, chunk)
        pos = self.target.view(pos)
        self._counters["n_chunks"] += 1
        n = pos.shape[0]
        if n == 0:
            return
        self._counters["n_particles"] += n
        first, last, centred = self._ranges(pos, hsml)
        self._counters["amount_added"] += float(amount[centred].sum())
        if self._plan is not None:
            if self._keep_s:
                self._keep_s_values(snsb.s_values_checked(pos, hsml, self.target, self.kernel))
            level = self._plan.levels_of(pos, hsml)
            coarse = level > 0
            if coarse.any():
                self._add_coarse(pos[coarse], hsml[coarse], amount[coarse], level[coarse])
                fine = np.flatnonzero(~coarse)
                pos, hsml, amount = pos[fine], hsml[fine], amount[fine]
                first, last, centred = first[fine], last[fine], centred[fine]
                n = fine.size
        if not self.whole:
            # Only the particles that touch the held rows: S values cost as much as
            # the deposit, and the other parts of the grid compute theirs.
            touching = np.flatnonzero(last >= first)
            if touching.size < n:
                pos, hsml, amount = pos[touching], hsml[touching], amount[touching]
                first, last, centred = first[touching], last[touching], centred[touching]
                n = touching.size
        self._counters["n_touching"] += n
        if n == 0:
            return
        # The whole grid in one block: the deposit finds each particle's S in the same
        # pass as its weights (as mapper.project does in core). S values are computed
        # apart, in a pass of their own, only where a particle's deposit is split
        # (slabs, row parts) or they are kept.
        fused = self.layout.n_slabs == 1 and self.whole and not self._keep_s
        s_values = None
        if self.method == "snsb" and not fused:
            s_values = snsb.s_values_checked(pos, hsml, self.target, self.kernel)
            s_zero = (s_values < snsb.S_MIN) & centred
            self._counters["amount_s_zero"] += float(amount[s_zero].sum())
            if self._keep_s and self._plan is None:
                self._keep_s_values(s_values)
        if self.layout.n_slabs == 1:
            # The grid is one block: deposit straight away (a resident pin is cheap).
            self._deposit_into(0, [(pos, hsml, amount, s_values)])
            return
        self._bucket(pos, hsml, amount, s_values, first, last)
        if self._bucket_bytes >= self.pass_bytes:
            self._pass()

    def _add_coarse(self, pos: np.ndarray, hsml: np.ndarray, amount: np.ndarray,
                    level: np.ndarray) -> None:
        # Deposit the particles of the coarse levels onto their lattices' held rows.
        plan = self._plan
        for lev in np.unique(level):
            members = np.flatnonzero(level == lev)
            lattice = plan.lattice(int(lev))
            if int(lev) not in self._coarse:
                r0, r1, wrap = plan.coarse_rows(lattice, self.rows)
                shape = (r1 - r0, *lattice.geometry.shape[1:])
                block_rows = max(1, self.layout.rows >> int(lev))
                field = ooc.ManagedArray(shape, np.float64, block_rows=block_rows,
                                         manager=self._manager)
                self._coarse[int(lev)] = (field, (r0, r1, wrap))
            field, (r0, _, _) = self._coarse[int(lev)]
            for b in range(field.n_blocks):
                a, z = field.block_bounds(b)
                with ooc.adhere_to(field.block(b)) as view:
                    plan.deposit_coarse(lattice, pos[members], hsml[members], amount[members],
                                        self.kernel, view, (r0 + a, r0 + z))

    def _coarse_rows_of(self, level: int, slab: tuple[int, int]) -> tuple:
        # The deposit of one coarse level on the lattice rows that a fine slab needs.
        field, (r0, r1, wrap) = self._coarse[level]
        lattice = self._plan.lattice(level)
        c0, c1, slab_wrap = self._plan.coarse_rows(lattice, slab)
        if wrap and not slab_wrap:
            # The whole periodic lattice is held: the slab's rows may wrap around it
            # (at most two runs of rows).
            parts = [field[local : local + stop - start]
                     for start, stop, local in multilevel.wrapped_runs(c0, c1, r1)]
            return np.concatenate(parts, axis=0), (c0, c1, False)
        return field[c0 - r0 : c1 - r0], (c0, c1, slab_wrap)

    def _finish_levels(self) -> None:
        # Carry every coarse level down into the slabs (once, at the end), band by band:
        # the prolongation's buffer and the corrections' copies of it (outside the
        # manager) are a few bands, not a slab, which is the whole grid in core. Every
        # fine cell gets the same values whatever the bands (the stencils are local).
        row_bytes = 8 * math.prod(self.shape[1:])
        band = max(1, int(_SLAB_FRACTION * self._manager.limit // row_bytes))
        for s in range(self.layout.n_slabs):
            i0, i1 = self.layout.bounds(s)
            with ooc.adhere_to(self._slabs[s]) as out:
                for b0 in range(i0, i1, band):
                    b1 = min(i1, b0 + band)
                    rows = (self.rows[0] + b0, self.rows[0] + b1)
                    coarse = {lev: self._coarse_rows_of(lev, rows) for lev in self._coarse}
                    self._plan.finish(out[b0 - i0 : b1 - i0], rows, coarse)
        for field, _ in self._coarse.values():
            field.free()
        self._coarse = {}

    def _keep_s_values(self, s_values: np.ndarray) -> None:
        block = ooc.ManagedPtr(s_values.shape, np.float64, manager=self._manager)
        with ooc.adhere_to(block) as view:
            view[:] = s_values
        self._s_blocks.append(block)

    def _ranges(self, pos: np.ndarray, hsml: np.ndarray) -> tuple:
        # Slabs each particle touches, and whether its centre lies in the held rows.
        coord = pos[:, self.geometry.axes[0]]
        reach = snsb.support_reach(hsml, self.method, np.asarray(self.geometry.cell))
        first, last = slab_ranges(
            coord,
            reach,
            origin=self.geometry.lower[0],
            cell=self.geometry.cell[0],
            layout=self.layout,
            periodic=self.periodic,
            start=self.rows[0],
            grid_cells=self.shape[0],
        )
        if self.whole:
            return first, last, np.ones(coord.shape[0], dtype=bool)
        n0 = self.shape[0]
        centre = np.floor((coord - self.geometry.lower[0]) / self.geometry.cell[0])
        centre = np.mod(centre, n0) if self.periodic else np.clip(centre, 0, n0 - 1)
        centred = (centre >= self.rows[0]) & (centre < self.rows[1])
        return first, last, centred

    def _bucket(
        self,
        pos: np.ndarray,
        hsml: np.ndarray,
        amount: np.ndarray,
        s_values: np.ndarray | None,
        first: np.ndarray,
        last: np.ndarray,
    ) -> None:
        offsets, members = members_of_ranges(first, last, self.layout.n_slabs)
        columns = [pos[:, 0], pos[:, 1], pos[:, 2], hsml, amount]
        if s_values is not None:
            columns.append(s_values)
        table = np.stack(columns)  # (n_columns, n): one row per quantity
        self._counters["bucketed_particles"] += int(offsets[-1])
        for s, bucket in enumerate(self._buckets):
            index = members[offsets[s] : offsets[s + 1]]
            if index.size == 0:
                continue
            bucket.pending.append(table[:, index])
            bucket.n_pending += index.size
            self._bucket_bytes += 8 * self._n_columns * index.size
            if bucket.n_pending >= self._bucket_block:
                self._seal(bucket)
        self._counters["peak_bucket_bytes"] = max(
            self._counters["peak_bucket_bytes"], self._bucket_bytes
        )

    def _seal(self, bucket: _Bucket) -> None:
        # Move the numpy tail of a bucket into one ooc block that may be swapped out.
        records = np.concatenate(bucket.pending, axis=1)
        step = self._bucket_block
        for start in range(0, records.shape[1], step):
            part = records[:, start : start + step]
            block = ooc.ManagedPtr(part.shape, np.float64, manager=self._manager)
            # Buckets are filled chunk by chunk but drained slab by slab: the ring's
            # order is not the order of use, and loading ahead along it would read
            # back many blocks that are evicted again before their slab's turn.
            block.readahead = False
            with ooc.adhere_to(block) as view:
                view[:] = part
            bucket.blocks.append((block, part.shape[1]))
        bucket.pending.clear()
        bucket.n_pending = 0

    def _unpack(self, records: np.ndarray) -> tuple:
        pos = np.ascontiguousarray(records[:3].T)
        hsml = np.ascontiguousarray(records[3])
        amount = np.ascontiguousarray(records[4])
        s_values = np.ascontiguousarray(records[5]) if self._n_columns == 6 else None
        return pos, hsml, amount, s_values

    def _deposit_into(self, slab: int, parts: Iterable[tuple]) -> None:
        i0, i1 = self.layout.bounds(slab)
        rows = (self.rows[0] + i0, self.rows[0] + i1)
        with ooc.adhere_to(self._slabs[slab]) as out:
            self._counters["slab_pins"] += 1
            for pos, hsml, amount, s_values in parts:
                snsb.deposit_checked(pos, hsml, amount, out, self.target, method=self.method,
                                     kernel=self.kernel, slab=rows, s_values=s_values)

    def _bucket_parts(self, bucket: _Bucket) -> Iterable[tuple]:
        # Sealed blocks are pinned one at a time (const: never written back), copied
        # into a batch and freed; a batch goes to the deposit once it holds
        # _DEPOSIT_BATCH particles, because every deposit call zeroes and reduces
        # thread-private copies of the slab (costly for small calls).
        batch: list[np.ndarray] = []
        n_batch = 0
        while bucket.blocks:
            block, n = bucket.blocks.pop(0)
            with ooc.adhere_to(block, const=True) as records:
                batch.append(np.array(records))
            _free(block)
            n_batch += n
            if n_batch >= _DEPOSIT_BATCH:
                yield self._unpack(np.concatenate(batch, axis=1))
                batch, n_batch = [], 0
        batch.extend(bucket.pending)
        bucket.pending.clear()
        bucket.n_pending = 0
        if batch:
            yield self._unpack(np.concatenate(batch, axis=1))

    def _pass(self) -> None:
        for s, bucket in enumerate(self._buckets):
            if bucket.blocks or bucket.pending:
                self._deposit_into(s, self._bucket_parts(bucket))
        self._bucket_bytes = 0
        self._counters["passes"] += 1

    # -- results ------------------------------------------------------------------

    def result(self) -> ooc.ManagedArray:
        """The finished grid, in core or out of core alike.

        Returns
        -------
        ooc.ManagedArray
            Shape ``self.held_shape`` (``self.shape`` unless ``rows`` was given), made
            of the slabs along axis 0 (one block when the held rows fit the budget,
            ``self.in_core``). Use it through its protocol: ``to_numpy()``,
            ``iter_blocks()``, ``sum()``, ``shape``, ``dtype``, ``free()``. Values are
            amount per unit volume (3D) or per unit area (projection); row ``i`` is row
            ``rows[0] + i`` of the full grid.
        """
        with snsb.scratch_limit(int(_SCRATCH_FRACTION * self._manager.limit)):
            return self._finish()

    def _finish(self) -> ooc.ManagedArray:
        if self._result is None:
            if self._bucket_bytes:
                self._pass()
            if self._coarse:
                self._finish_levels()
            self._result = self._grid
            self._slabs = []
            self._grid = None
        return self._result

    def to_zarr(self, path: Any, *, overwrite: bool = False, attributes: dict | None = None) -> Any:
        """Finish the grid and write it to a zarr v3 store slab by slab.

        Parameters
        ----------
        path : str or os.PathLike
            Destination store; it reads as complete only once fully written.
        overwrite : bool
            Replace an existing store.
        attributes : dict, optional
            Extra JSON attributes; the box, method, kernel and axis are always stored.

        Returns
        -------
        pathlib.Path
            The store written.
        """
        from sphooc.mapper.zarr_io import default_chunks, write_grid

        if not self.whole:
            raise InputError(
                f"to_zarr: this gridder holds rows {self.rows[0]}:{self.rows[1]} only "
                "(mapper.distributed.grid_to_zarr writes the parts of a grid)"
            )
        grid = self.result()
        meta = {**store_attributes(self.target, self.method, self.kernel),
                "levels": "auto" if self.levels is None else self.levels,
                "tolerance": self.tolerance, **(attributes or {})}
        chunks = default_chunks(self.shape, 8, rows=self.layout.rows)
        return write_grid(path, grid, chunks=chunks, attributes=meta, overwrite=overwrite)

    def s_values(self) -> np.ndarray:
        """S value of every particle added, in the order added (SNSB only).

        Returns
        -------
        numpy.ndarray
            Shape (n_particles,): the discrete kernel sum over the full grid (eq. VI-15).
        """
        if self.method != "snsb":
            raise InputError(f"s_values: method {self.method!r} has no S values")
        if not self._keep_s:
            raise InputError("s_values: construct the Gridder with keep_s_values=True")
        parts = []
        for block in self._s_blocks:
            with ooc.adhere_to(block, const=True) as view:
                parts.append(np.array(view))
        return np.concatenate(parts) if parts else np.zeros(0)

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the run.

        Returns
        -------
        dict
            ``n_chunks``, ``n_particles`` (particles added), ``n_touching`` (those
            whose support overlaps the held rows: S values were computed and deposits
            made for these alone), ``amount_added`` (sum of the amounts of the particles
            whose centre cell lies in the held rows, all of them for a whole-axis
            gridder; positions outside a non-periodic grid count to the nearest row, so
            the values of a partition of the rows sum to the stream's total),
            ``amount_s_zero`` (of those, the amount of SNSB particles with S < 1e-4, put
            in their nearest cell; counted where S values are computed in a pass of
            their own: out of core, for row parts and with ``keep_s_values``),
            ``passes``, ``slab_pins``, ``bucketed_particles`` (particle-slab
            memberships), ``peak_bucket_bytes``, ``rows`` (the held rows ``[start,
            stop)``), ``n_slabs``, ``slab_rows`` and ``in_core``.
        """
        return {
            **self._counters,
            "rows": self.rows,
            "n_slabs": self.layout.n_slabs,
            "slab_rows": self.layout.rows,
            "in_core": self.in_core,
        }

    # -- cleanup ------------------------------------------------------------------

    def close(self) -> None:
        """Free every block this gridder holds (slabs, buckets, S values)."""
        for bucket in self._buckets:
            for block, _ in bucket.blocks:
                _free(block)
            bucket.blocks.clear()
            bucket.pending.clear()
        for block in self._s_blocks:
            _free(block)
        for field, _ in self._coarse.values():
            field.free()
        self._coarse = {}
        if self._grid is not None:
            self._grid.free()
            self._grid = None
        self._slabs = []
        self._s_blocks = []
        self._bucket_bytes = 0
        for share in self._shares:
            share.release()

    def __enter__(self) -> Gridder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is not None:
            if self._result is not None:
                self._result.free()
            self._result = None
        self.close()


def store_attributes(target: Target, method: str, kernel: str) -> dict[str, Any]:
    """JSON attributes stored with every grid written to zarr: how it was made.

    ``box``, ``shape``, ``axis`` (None for a 3D grid), ``periodic`` (and ``rotation``
    when there is one) of the target, ``method`` and ``kernel``; ``projection_axis``
    repeats ``axis`` for readers of older stores.
    """
    return {
        **target.attributes(),
        "projection_axis": target.axis,
        "method": method,
        "kernel": kernel,
    }


def _check_rows(rows: Any, n0: int) -> tuple[int, int]:
    if rows is None:
        return 0, n0
    try:
        start, stop = (int(r) for r in rows)
    except (TypeError, ValueError):
        raise InputError(f"rows must be a (start, stop) pair of ints, got {rows!r}") from None
    if not 0 <= start < stop <= n0:
        raise InputError(f"rows must satisfy 0 <= start < stop <= {n0}, got {rows!r}")
    return start, stop


def _free(block: Any) -> None:
    block.free()


def _run(
    chunks: Any,
    *,
    progress: Any,
    **options: Any,
) -> Any:
    from sphooc.ooc.progress import as_progress

    reporter, owned = as_progress(progress, total=n_particles_hint(chunks), desc="mapping")
    # A reporter made here is closed here (its last line only when the map is done).
    with reporter if owned else contextlib.nullcontext(), Gridder(**options) as gridder:
        for chunk in iter_chunks(chunks):
            gridder.add_chunk(chunk)
            reporter.update(len(chunk[0]))
        # The slabs now belong to the result, which close() leaves alone.
        return gridder.result()


def map_chunks(
    chunks: Any,
    target: Target,
    *,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    manager: Any = None,
    progress: bool | None = None,
    **gridder_options: Any,
) -> Any:
    """Map a stream of particle chunks onto a :class:`mapper.Target`, in one pass.

    The one implementation behind :func:`grid_chunks` and :func:`project_chunks`: as
    :func:`mapper.map_particles` would in one go, with particles and grid beyond
    memory.

    Parameters
    ----------
    chunks : iterable or tuple
        An iterable of ``(positions, smoothing_lengths, amounts)`` triples, or one
        triple of big arrays (``ooc.ManagedArray``, h5py or zarr datasets) read block
        by block.
    target : mapper.Target
        The 3D grid or 2D projection.
    method, kernel
        As for :func:`mapper.grid`; ``method`` one of :attr:`Gridder.METHODS`.
    manager : ooc.MemoryManager, optional
        Memory manager (budget and swap); the process default when omitted.
    progress : bool or ooc.progress.Progress, optional
        Report particles done, rate and time left (a bar on a terminal, a line every
        15 s otherwise: :class:`ooc.progress.Progress`); quiet by default. A
        ``Progress`` given is counted on and left open.
    **gridder_options
        ``levels``, ``tolerance`` (as for :func:`mapper.grid`), ``slab_rows``,
        ``pass_bytes``, ``bucket_block``: see :class:`Gridder`.

    Returns
    -------
    ooc.ManagedArray
        Amount per unit volume (grid) or area (projection), shape ``target.shape``:
        one block when the grid fits the budget, else slabs along axis 0. Read it
        through ``to_numpy()``, ``iter_blocks()`` or ``sum()`` (see
        :meth:`Gridder.result`).
    """
    return _run(chunks, progress=progress, target=target, method=method, kernel=kernel,
                manager=manager, **gridder_options)


def grid_chunks(
    chunks: Any,
    *,
    box: Any,
    shape: Any,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    manager: Any = None,
    progress: bool | None = None,
    **gridder_options: Any,
) -> Any:
    """Grid a stream of particle chunks in 3D, as :func:`mapper.grid` would in one go.

    :func:`map_chunks` on ``Target.grid(box, shape, periodic=periodic)``.

    Parameters
    ----------
    chunks, method, kernel, manager, progress, **gridder_options
        As for :func:`map_chunks`.
    box, shape, periodic
        As for :func:`mapper.grid`.

    Returns
    -------
    ooc.ManagedArray
        Amount per unit volume, shape ``shape``, indexed ``[ix, iy, iz]`` (see
        :func:`map_chunks`).
    """
    return map_chunks(chunks, Target.grid(box, shape, periodic=periodic), method=method,
                      kernel=kernel, manager=manager, progress=progress, **gridder_options)


def project_chunks(
    chunks: Any,
    *,
    box: Any,
    shape: Any,
    axis: int = 2,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    manager: Any = None,
    progress: bool | None = None,
    **gridder_options: Any,
) -> Any:
    """Project a stream of particle chunks natively in 2D, as :func:`mapper.project`.

    :func:`map_chunks` on ``Target.projection(box, shape, axis=axis, periodic=periodic)``.

    Parameters
    ----------
    chunks, method, kernel, manager, progress, **gridder_options
        As for :func:`map_chunks`.
    box, shape, axis, periodic
        As for :func:`mapper.project` (``shape`` has 2 entries).

    Returns
    -------
    ooc.ManagedArray
        Amount per unit area over the two remaining axes in increasing order (see
        :func:`map_chunks`).
    """
    return map_chunks(chunks, Target.projection(box, shape, axis=axis, periodic=periodic),
                      method=method, kernel=kernel, manager=manager, progress=progress,
                      **gridder_options)
