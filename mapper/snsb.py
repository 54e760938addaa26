"""SPH-kernel binning in 3D and native 2D: classical, broadened and S-normed (SNSB).

Methods (a registry of functions with one signature, see :data:`METHODS`):

* ``"sph"``: classical SPH binning, kernel values at the cell centres (eq. VI-12);
* ``"broadened"``: the same with every support radius enlarged by half a cell diagonal
  (sqrt(3)/2 d in 3D, sqrt(2)/2 d in 2D), so every kernel reaches a cell centre;
* ``"snsb"``: the S-normed SPH binning (eq. VI-15 to VI-22). ``S_j`` is the discrete
  sum of ``dV W(r_k - r_j, H_j)`` over all cell centres ``k`` of the full grid; each
  particle deposits ``A_j W / S_j``, so it adds exactly ``A_j`` to the grid. Particles
  with ``S_j < 1e-4`` (those falling through the grid) go whole to the cell containing
  them (eq. VI-21); particles whose support is cut by a face of a non-periodic grid
  keep ``S_j := 1`` (plain kernel values), except that one whose centre lies in the box
  and whose S is below 1e-4 also goes whole to its cell rather than vanish;
* ``"ngp"``, ``"cic"``, ``"tsc"``: the window functions of :mod:`mapper.windows`;
* ``"reference"``: a slow, obviously correct numpy SNSB for tests (small grids only).

Slab deposition, for grids that do not fit in memory (streaming along grid axis 0):
:func:`deposit` adds the rows ``[i0, i1)`` of the full-grid result into a caller's
array of shape ``(i1 - i0, ny[, nz])``. The S values always refer to the full grid, so
the sum over slabs equals the full result to rounding; pass the S values from
:func:`compute_s_values` to avoid recomputing them for every slab.

In 2D (``axis`` given) the grid spans the two remaining axes in increasing order, the
kernels are the projected ones of :mod:`sphooc.mapper.kernels2d`, results are per unit area,
and particles count when their centre lies in ``[lo, hi)`` of the box along ``axis``
(every particle when periodic).
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numba
import numpy as np

from sphooc.errors import InputError
from sphooc.mapper import _deposit2d, _deposit3d, multilevel, windows
from sphooc.mapper._checks import (
    Geometry,
    check_kernel,
    check_out,
    check_particles,
    check_periodic_positions,
    check_slab,
)
from sphooc.mapper._deposit2d import MODE_SNSB, MODE_SPH, S_MIN, call_kernel
from sphooc.mapper.kernels2d import projected_kernel_values
from sphooc.mapper.target import Target, as_target
from sphooc.sph.kernels import kernel_values

__all__ = [
    "METHODS",
    "SCRATCH_BYTES",
    "STREAMING_METHODS",
    "S_MIN",
    "MethodInfo",
    "check_method",
    "compute_s_values",
    "cut_and_counted",
    "deposit",
    "deposit_checked",
    "level_plan",
    "method_help",
    "s_values_checked",
    "scratch_limit",
    "support_reach",
]

#: Bound on the thread-private scratch images of one call, in bytes; larger grids are
#: deposited in bands of rows along axis 0, each band scanning the particles again.
SCRATCH_BYTES: int = 256 * 2**20

# A tighter bound set by :func:`scratch_limit` for the calls made within it (the
# gridder sets it from its manager's budget); None: SCRATCH_BYTES alone.
_scratch_bound: contextvars.ContextVar[int | None] = contextvars.ContextVar(
    "sphooc_mapper_scratch_bound", default=None
)


@contextlib.contextmanager
def scratch_limit(nbytes: int) -> Iterator[None]:
    """Bound the thread-private scratch of the deposits called within the block.

    The scratch images (one per thread, outside any memory manager) of a deposit are
    at most ``min(nbytes, SCRATCH_BYTES)``; larger grids are deposited band by band,
    each band scanning the particles again. Used by :class:`mapper.gridder.Gridder`,
    which bounds the scratch by a quarter of its manager's budget so that a command
    under a small budget does not allocate twice its grid beside it.

    Parameters
    ----------
    nbytes : int
        Bound in bytes (at least one row of one plane per thread is always allowed).
    """
    token = _scratch_bound.set(int(nbytes))
    try:
        yield
    finally:
        _scratch_bound.reset(token)

#: Bound on the work of one call of a compiled binning kernel, in kernel evaluations
#: (window weights for NGP/CIC/TSC) per thread (about 0.1 s). Python handles signals
#: (Ctrl-C, SIGTERM) only between calls, so the particles are binned in pieces of at
#: most this much work; a single particle is never split.
PIECE_EVALUATIONS: int = 1 << 24

Method = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray, Geometry, str, tuple[int, int],
     np.ndarray | None],
    None,
]


def _params_2d(geometry: Geometry) -> tuple:
    use_los = geometry.los is not None
    los_axis, los_lo, los_hi = geometry.los if use_los else (0, 0.0, 0.0)
    return (
        geometry.axes[0], geometry.axes[1], geometry.lower[0], geometry.lower[1],
        geometry.cell[0], geometry.cell[1], geometry.shape[0], geometry.shape[1],
        geometry.periodic, use_los, los_axis, los_lo, los_hi,
    )  # fmt: skip


def _params_3d(geometry: Geometry) -> tuple:
    return (*geometry.lower, *geometry.cell, *geometry.shape, geometry.periodic)


def _bands(geometry: Geometry, slab: tuple[int, int], threads: int) -> list[tuple[int, int]]:
    plane = int(np.prod(geometry.shape[1:]))
    bound = _scratch_bound.get()
    limit = SCRATCH_BYTES if bound is None else min(bound, SCRATCH_BYTES)
    rows = max(1, limit // (8 * threads * plane))
    return [(r, min(r + rows, slab[1])) for r in range(slab[0], slab[1], rows)]


def _accumulate(
    run: Callable[[np.ndarray, tuple[int, int]], None],
    out: np.ndarray,
    geometry: Geometry,
    slab: tuple[int, int],
    threads: int,
    touched: tuple[int, int] | None = None,
) -> None:
    """Run a compiled deposit band by band into thread-private scratch, then reduce.

    ``touched`` (rows ``[lo, hi)`` that the particles' supports reach) narrows each band
    to those rows: the scratch zeroed and added up is then the particles' footprint,
    not the whole band (a chunk of a space-filling-curve ordered snapshot covers a
    small part of a big map).
    """
    plane_shape = geometry.shape[1:]
    for band in _bands(geometry, slab, threads):
        if touched is not None:
            band = (max(band[0], touched[0]), min(band[1], touched[1]))
            if band[0] >= band[1]:
                continue
        rows = band[1] - band[0]
        scratch = np.zeros(threads * rows * int(np.prod(plane_shape)))
        run(scratch, band)
        images = scratch.reshape(threads, rows, *plane_shape)
        target = out[band[0] - slab[0] : band[1] - slab[0]]
        for image in images:
            target += image


def touched_rows(pos: np.ndarray, hsml: np.ndarray, geometry: Geometry) -> tuple[int, int]:
    """Rows ``[lo, hi)`` of the grid (along its first axis) that the supports reach.

    A margin of one row on either side covers the rounding of the kernels' cell
    extents. Where a periodic support wraps around the grid, all rows.

    Parameters
    ----------
    pos : numpy.ndarray, shape (N, 3)
        Checked positions (length units), in the grid's frame.
    hsml : numpy.ndarray, shape (N,)
        Support radii as deposited (length units).
    geometry : Geometry
        The grid.

    Returns
    -------
    (int, int)
        ``0 <= lo <= hi <= n0``; ``lo == hi`` when there are no particles.
    """
    n0 = geometry.shape[0]
    if pos.shape[0] == 0:
        return 0, 0
    coord = pos[:, geometry.axes[0]]
    origin, cell = geometry.lower[0], geometry.cell[0]
    lo = math.floor((float(np.min(coord - hsml)) - origin) / cell) - 1
    hi = math.ceil((float(np.max(coord + hsml)) - origin) / cell) + 1
    if geometry.periodic and (lo < 0 or hi > n0):
        return 0, n0
    return max(0, min(lo, n0)), max(0, min(hi, n0))


def pieces(hsml: np.ndarray, geometry: Geometry, threads: int) -> list[tuple[int, int]]:
    """Particle ranges ``[start, stop)`` of at most :data:`PIECE_EVALUATIONS` per thread.

    The work of a particle is the number of cells its support's bounding box covers
    (at most the whole grid), ``(2 H / dx + 2) ** ndim``.

    Parameters
    ----------
    hsml : numpy.ndarray, shape (N,)
        Kernel support radii (length units).
    geometry : Geometry
        The grid.
    threads : int
        Threads of one kernel call (the bound is per thread).

    Returns
    -------
    list of (int, int)
        Consecutive ranges covering ``range(N)``.
    """
    n = hsml.shape[0]
    per_axis = np.minimum(2.0 * hsml / min(geometry.cell) + 2.0, float(max(geometry.shape)))
    work = np.cumsum(per_axis**geometry.ndim)
    limit = float(PIECE_EVALUATIONS) * max(int(threads), 1)
    if n == 0 or work[-1] <= limit:
        return [(0, n)]
    ranges = []
    start = 0
    while start < n:
        done = work[start - 1] if start else 0.0
        stop = max(int(np.searchsorted(work, done + limit, side="right")), start + 1)
        ranges.append((start, stop))
        start = stop
    return ranges


def _part(array: np.ndarray | None, start: int, stop: int) -> np.ndarray | None:
    return None if array is None else array[start:stop]


def _raw_s_values(
    pos: np.ndarray, hsml: np.ndarray, geometry: Geometry, kernel: str
) -> np.ndarray:
    s_out = np.zeros(pos.shape[0])
    threads = numba.get_num_threads()
    ones = np.ones(pos.shape[0])
    full = (0, geometry.shape[0])
    compiled, params = _compiled(geometry, kernel)
    for a, b in pieces(hsml, geometry, threads):
        call_kernel(compiled, pos[a:b], hsml[a:b], ones[a:b], None, s_out[a:b], None, params,
                    full, MODE_SNSB, threads)
    return s_out


def _compiled(geometry: Geometry, kernel: str) -> tuple[Callable[..., None], tuple]:
    """The compiled binning kernel for the grid's dimension and its grid parameters."""
    if geometry.ndim == 2:
        return _deposit2d.deposit_kernel_2d(kernel), _params_2d(geometry)
    return _deposit3d.deposit_kernel_3d(kernel), _params_3d(geometry)


def _kernel_method(mode: int, broaden: bool) -> Method:
    def method(
        pos: np.ndarray,
        hsml: np.ndarray,
        amounts: np.ndarray,
        out: np.ndarray,
        geometry: Geometry,
        kernel: str,
        slab: tuple[int, int],
        s_values: np.ndarray | None,
    ) -> None:
        if broaden:
            hsml = hsml + geometry.half_diagonal
        threads = numba.get_num_threads()
        if mode == MODE_SNSB and s_values is None and len(_bands(geometry, slab, threads)) > 1:
            s_values = _raw_s_values(pos, hsml, geometry, kernel)
        s_in = s_values if mode == MODE_SNSB else None
        compiled, params = _compiled(geometry, kernel)
        ranges = pieces(hsml, geometry, threads)

        def run(scratch: np.ndarray, band: tuple[int, int]) -> None:
            for a, b in ranges:
                call_kernel(compiled, pos[a:b], hsml[a:b], amounts[a:b], _part(s_in, a, b),
                            None, scratch, params, band, mode, threads)

        _accumulate(run, out, geometry, slab, threads, touched_rows(pos, hsml, geometry))

    return method


def _window_method(name: str) -> Method:
    order = windows.WINDOW_DEGREES[name]

    def method(
        pos: np.ndarray,
        hsml: np.ndarray,
        amounts: np.ndarray,
        out: np.ndarray,
        geometry: Geometry,
        kernel: str,
        slab: tuple[int, int],
        s_values: np.ndarray | None,
    ) -> None:
        threads = numba.get_num_threads()
        # A window touches (order + 1)^ndim cells per particle: pieces of bounded work,
        # as for the kernel methods, so that a signal acts between two calls.
        step = max(1, PIECE_EVALUATIONS * threads // (order + 1) ** geometry.ndim)
        n = pos.shape[0]

        def run(scratch: np.ndarray, band: tuple[int, int]) -> None:
            for a in range(0, n, step) if n else ():
                b = min(n, a + step)
                if geometry.ndim == 2:
                    windows.deposit_window_2d(pos[a:b], amounts[a:b], scratch, order,
                                              *_params_2d(geometry), band[0], band[1])
                else:
                    windows.deposit_window_3d(pos[a:b], amounts[a:b], scratch, order,
                                              *_params_3d(geometry), band[0], band[1])

        _accumulate(run, out, geometry, slab, threads)

    return method


def _kernel_on_grid(
    cell_units: np.ndarray, h_cells: np.ndarray, geometry: Geometry, kernel: str, hsml: float
) -> np.ndarray:
    """W at every cell centre of the full grid, summed over periodic images (reference)."""
    total = np.zeros(geometry.shape)
    shifts = [[0]] * geometry.ndim
    if geometry.periodic:
        shifts = [
            list(range(-int(np.ceil(h / n)) - 1, int(np.ceil(h / n)) + 2))
            for h, n in zip(h_cells, geometry.shape, strict=True)
        ]
    grids = np.meshgrid(*[np.arange(n) + 0.5 for n in geometry.shape], indexing="ij")
    for image in np.array(np.meshgrid(*shifts, indexing="ij")).reshape(geometry.ndim, -1).T:
        q2 = sum(
            ((g - (c + s * n)) / h) ** 2
            for g, c, s, n, h in zip(grids, cell_units, image, geometry.shape, h_cells,
                                     strict=True)
        )
        q = np.sqrt(q2)
        if geometry.ndim == 3:
            total += kernel_values(kernel, q, 3) / hsml**3
        else:
            total += projected_kernel_values(kernel, q) / hsml**2
    return total


def reference(
    pos: np.ndarray,
    hsml: np.ndarray,
    amounts: np.ndarray,
    out: np.ndarray,
    geometry: Geometry,
    kernel: str,
    slab: tuple[int, int],
    s_values: np.ndarray | None,
    *,
    normalised: bool = True,
) -> None:
    """Slow, obviously correct SNSB (or classical SPH with ``normalised=False``).

    Evaluates every kernel on the whole grid with numpy, one particle at a time; meant
    for tests on small grids. Same signature and conventions as the other methods.
    """
    full = np.zeros(geometry.shape)
    lower = np.array(geometry.lower)
    cell = np.array(geometry.cell)
    shape = np.array(geometry.shape)
    dv = geometry.cell_volume
    for p in range(pos.shape[0]):
        if geometry.los is not None and not geometry.periodic:
            axis, lo, hi = geometry.los
            if not lo <= pos[p, axis] < hi:
                continue
        u = (pos[p, list(geometry.axes)] - lower) / cell
        if geometry.periodic:
            u = np.mod(u, shape)
            u[u >= shape] = 0.0
        h = hsml[p] / cell
        weights = _kernel_on_grid(u, h, geometry, kernel, hsml[p])
        s = weights.sum() * dv
        cut = not geometry.periodic and bool(np.any(u - h < 0) or np.any(u + h > shape))
        inside = bool(np.all(u >= 0) and np.all(u <= shape))
        if normalised and s < S_MIN and inside:
            index = tuple(np.minimum(u.astype(int), shape - 1))
            full[index] += amounts[p] / dv
        elif normalised and not cut:
            full += amounts[p] * weights / s
        else:
            full += amounts[p] * weights
    out += full[slab[0] : slab[1]]


@dataclass(frozen=True, slots=True)
class MethodInfo:
    """A registered binning method and what it guarantees.

    Attributes
    ----------
    name : str
        The registry key (``method=`` everywhere).
    deposit : callable
        ``deposit(pos, hsml, amounts, out, geometry, kernel, slab, s_values)``: adds the
        method's result for rows ``slab`` into ``out`` (checked float64 inputs).
    summary : str
        One line for help texts.
    dimensions : tuple of int
        Map dimensions it supports (2: projections, 3: grids).
    mass_conserving : bool
        Every particle counted by the map adds exactly its amount (to rounding) on any
        grid, however coarse or fine.
    uses_kernel : bool
        It evaluates the SPH kernel (``kernel=`` matters, smoothing lengths are used).
    streaming : bool
        Fast enough for any size: accepted by :class:`mapper.Gridder` and the dask and
        zarr drivers (the slow ``"reference"`` is not).
    uses_s_values : bool
        It normalises each particle by its S value (eq. VI-15), which a streaming
        driver computes once over the full grid and carries with the particle.
    reach_cells : float
        How far it deposits, in cells: beyond the support H (times the largest cell
        side) for the kernel methods, from the particle (times the cell side along
        grid axis 0) for the windows. The slab drivers hand a particle to every slab
        within this reach (:func:`support_reach`).
    levels : int
        Grid levels it deposits on by itself (1: the target grid alone). The kernel
        methods of :data:`mapper.multilevel.LEVEL_METHODS` add coarser levels on top
        when asked (``levels=`` of the entry points, :mod:`mapper.multilevel`).
    """

    name: str
    deposit: Method
    summary: str
    dimensions: tuple[int, ...] = (2, 3)
    mass_conserving: bool = False
    uses_kernel: bool = True
    streaming: bool = True
    uses_s_values: bool = False
    reach_cells: float = 0.0
    levels: int = 1


_REGISTRY = (
    MethodInfo("snsb", _kernel_method(MODE_SNSB, broaden=False),
               "S-normed SPH binning: mass-conserving (default)",
               mass_conserving=True, uses_s_values=True),
    MethodInfo("sph", _kernel_method(MODE_SPH, broaden=False),
               "classical SPH binning, kernel values at the cell centres"),
    # Broadening adds half a cell diagonal (VI-3.2): at most sqrt(3)/2 of the largest
    # cell side; the windows reach half, one and one and a half cells.
    MethodInfo("broadened", _kernel_method(MODE_SPH, broaden=True),
               "SPH binning with supports widened by half a cell diagonal",
               reach_cells=float(np.sqrt(3.0) / 2.0)),
    MethodInfo("ngp", _window_method("ngp"), "nearest grid point window",
               mass_conserving=True, uses_kernel=False, reach_cells=0.5),
    MethodInfo("cic", _window_method("cic"), "cloud-in-cell (linear) window",
               mass_conserving=True, uses_kernel=False, reach_cells=1.0),
    MethodInfo("tsc", _window_method("tsc"), "triangular-shaped cloud (quadratic) window",
               mass_conserving=True, uses_kernel=False, reach_cells=1.5),
    MethodInfo("reference", reference, "slow, obviously correct numpy SNSB (tests only)",
               mass_conserving=True, streaming=False, uses_s_values=True),
)  # fmt: skip

#: The binning methods by name, with their metadata (:class:`MethodInfo`).
METHODS: dict[str, MethodInfo] = {info.name: info for info in _REGISTRY}

#: The methods the streaming drivers (:class:`mapper.Gridder`, dask, zarr) accept.
STREAMING_METHODS: tuple[str, ...] = tuple(n for n, i in METHODS.items() if i.streaming)


def check_method(method: object, *, streaming: bool = False) -> str:
    """Return ``method`` after checking that it is a registered binning method.

    Parameters
    ----------
    method : object
        The name given.
    streaming : bool
        Accept only the methods of :data:`STREAMING_METHODS`.
    """
    names = STREAMING_METHODS if streaming else tuple(METHODS)
    if not isinstance(method, str) or method not in names:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(names)}")
    return method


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
    info = METHODS.get(method) if isinstance(method, str) else None
    if info is None:
        raise InputError(f"method: unknown gridding method {method!r}")
    cell_sizes = np.asarray(cell_sizes, dtype=np.float64)
    if info.uses_kernel:
        hsml = np.asarray(smoothing_lengths, dtype=np.float64)
        if info.reach_cells == 0.0:
            return hsml
        return hsml + info.reach_cells * float(cell_sizes.max())
    return np.full(len(smoothing_lengths), info.reach_cells * float(cell_sizes[0]))


def method_help(*, streaming: bool = True) -> str:
    """``"snsb (S-normed ..., default), sph (...), ..."``: the methods, for help texts."""
    return ", ".join(
        f"{info.name} ({info.summary})"
        for info in METHODS.values()
        if info.streaming or not streaming
    )


def deposit_checked(
    pos: np.ndarray,
    hsml: np.ndarray,
    amounts: np.ndarray,
    out: np.ndarray,
    target: Target,
    *,
    method: str,
    kernel: str,
    slab: tuple[int, int] | None = None,
    s_values: np.ndarray | None = None,
    levels: int | str | None = 1,
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> np.ndarray:
    """:func:`deposit` of particles already checked by the public entry point.

    ``pos``, ``hsml`` and ``amounts`` are the float64 arrays that
    :func:`mapper._checks.check_particles` returned, positions in the target's frame
    (:meth:`Target.view`), ``method`` and ``kernel`` checked names; ``out``, ``slab``,
    ``levels`` and ``tolerance`` are checked here (cheap). ``levels=1`` (the default
    here) is the single-level map; with more, ``s_values`` serve the particles left
    on the target grid.
    """
    geometry = target.geometry
    rows = check_slab(slab, geometry)
    out = check_out(out, geometry, rows)
    check_periodic_positions(pos, geometry)
    plan = level_plan(geometry, method, multilevel.check_levels(levels),
                      multilevel.check_tolerance(tolerance), kernel)
    if pos.shape[0] == 0:
        return out
    if s_values is not None:
        s_values = np.ascontiguousarray(s_values, dtype=np.float64)
        if s_values.shape != hsml.shape or not np.all(np.isfinite(s_values)):
            raise InputError(f"s_values must be finite with shape {hsml.shape}")
    if plan is None:
        METHODS[method].deposit(pos, hsml, amounts, out, geometry, kernel, rows, s_values)
    else:
        multilevel.deposit_levels(plan, pos, hsml, amounts, out, kernel, rows, s_values)
    return out


def level_plan(
    geometry: Geometry, method: str, levels: int | None, tolerance: float, kernel: str
) -> multilevel.LevelPlan | None:
    """:func:`mapper.multilevel.make_plan` over this registry (None: one level)."""
    return multilevel.make_plan(geometry, method, levels, tolerance, kernel, METHODS)


def s_values_checked(
    pos: np.ndarray, hsml: np.ndarray, target: Target, kernel: str, *, broadened: bool = False
) -> np.ndarray:
    """:func:`compute_s_values` of checked particles (as for :func:`deposit_checked`)."""
    geometry = target.geometry
    check_periodic_positions(pos, geometry)
    if broadened:
        hsml = hsml + geometry.half_diagonal
    if pos.shape[0] == 0:
        return np.zeros(0)
    return _raw_s_values(pos, hsml, geometry, kernel)


def deposit(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    out: np.ndarray,
    *,
    box: object = None,
    shape: int | tuple[int, ...] | None = None,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    axis: int | None = None,
    slab: tuple[int, int] | None = None,
    s_values: np.ndarray | None = None,
    target: Target | None = None,
    levels: int | str = "auto",
    tolerance: float = multilevel.DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Add the binned particles' contribution to rows ``slab`` of a grid into ``out``.

    The low-level entry point behind :func:`mapper.grid` and :func:`mapper.project`,
    for streaming drivers that hold only a slab of the grid (along grid axis 0) or add
    particle chunk after chunk: depositing every slab ``(i0, i1)`` of a partition of
    ``range(n0)`` gives the full-grid result to rounding (<= 1e-12 relative).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle positions (length units); float32 or float64.
    smoothing_lengths : array_like, shape (N,)
        Kernel support radii H (length units), > 0.
    amounts : array_like, shape (N,)
        Extensive per-particle amounts (mass, or ``m_j / rho_j * A_j``).
    out : numpy.ndarray of float64, shape (i1 - i0, ny, nz) or (i1 - i0, ny)
        Receives (is added to) amount per unit volume (3D) or area (2D) of the rows
        ``[i0, i1)`` of the full grid, indexed ``[i - i0, j, k]``.
    box : ((x0, x1), (y0, y1), (z0, z1))
        The box (length units); cell centres at ``x0 + (i + 0.5) dx``.
    shape : int or tuple of int
        Cells per axis of the full grid: 3 ints in 3D, 2 ints (the remaining axes in
        increasing order) in 2D; an int means the same along every axis.
    method : str
        One of :data:`METHODS`.
    kernel : str
        SPH kernel name (ignored by the window methods).
    periodic : bool
        Wrap kernels (and positions) across the box.
    axis : int or None
        ``None`` for a 3D grid; 0, 1 or 2 for the native 2D projection along that axis.
    slab : (int, int) or None
        Rows ``[i0, i1)`` along grid axis 0 that ``out`` holds; ``None`` for all.
    s_values : numpy.ndarray, shape (N,), optional
        Raw S values of these particles on the full grid from :func:`compute_s_values`
        (same target and kernel); computed here when omitted. Used by ``"snsb"`` only.
    target : mapper.Target, optional
        The grid or projection, instead of ``box``, ``shape``, ``axis`` and
        ``periodic``.
    levels : int or "auto"
        Grid levels of the ``"snsb"``, ``"sph"`` and ``"broadened"`` deposits
        (:mod:`mapper.multilevel`): 1 is the exact single-level map, ``"auto"`` uses
        as many as useful, an int at most that many. The slabs of a partition still
        sum to the full-grid result when every slab gets every particle that reaches
        it (:meth:`multilevel.LevelPlan.reach`).
    tolerance : float
        Target relative L1 difference of the multi-level map from the single-level one.

    Returns
    -------
    numpy.ndarray
        ``out``.

    Raises
    ------
    ValueError
        On bad input, naming the argument. An empty particle set is allowed here (it
        adds nothing).
    """
    target = as_target(target, box, shape, axis=axis, periodic=periodic)
    method = check_method(method)
    kernel = check_kernel(kernel)
    pos, hsml, arrays = check_particles(
        positions, smoothing_lengths, {"amounts": amounts}, allow_empty=True
    )
    return deposit_checked(target.view(pos), hsml, arrays["amounts"], out, target,
                           method=method, kernel=kernel, slab=slab, s_values=s_values,
                           levels=levels, tolerance=tolerance)


def compute_s_values(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    *,
    box: object = None,
    shape: int | tuple[int, ...] | None = None,
    kernel: str = "cubic_spline",
    periodic: bool = False,
    axis: int | None = None,
    broadened: bool = False,
    target: Target | None = None,
) -> np.ndarray:
    """Raw S values (eq. VI-15) of the particles on the full grid.

    Parameters
    ----------
    positions, smoothing_lengths, box, shape, kernel, periodic, axis, target
        As for :func:`deposit`.
    broadened : bool
        S of the broadened kernels instead (a diagnostic of ``method="broadened"``).

    Returns
    -------
    numpy.ndarray, shape (N,)
        ``S_j = sum_k dV W(r_k - r_j, H_j)`` over the grid's cell centres
        (dimensionless; 1 for a perfectly resolved kernel). For particles cut by the
        grid's faces only the cells inside count; particles that do not count in a
        projection (centre outside the box along ``axis``) get 0.
    """
    target = as_target(target, box, shape, axis=axis, periodic=periodic)
    kernel = check_kernel(kernel)
    pos, hsml, _ = check_particles(positions, smoothing_lengths, {}, allow_empty=True)
    return s_values_checked(target.view(pos), hsml, target, kernel, broadened=broadened)


def cut_and_counted(
    positions: np.ndarray, smoothing_lengths: np.ndarray, geometry: Geometry
) -> tuple[np.ndarray, np.ndarray]:
    """Which particles have their support cut by a grid face, and which count at all.

    Returns
    -------
    cut : numpy.ndarray of bool, shape (N,)
        Support reaches outside a non-periodic grid (S := 1 for these).
    counted : numpy.ndarray of bool, shape (N,)
        The particle takes part (in a projection: its centre lies in the box's extent
        along the line of sight).
    """
    n = positions.shape[0]
    counted = np.ones(n, dtype=bool)
    if geometry.periodic:
        return np.zeros(n, dtype=bool), counted
    if geometry.los is not None:
        axis, lo, hi = geometry.los
        counted = (positions[:, axis] >= lo) & (positions[:, axis] < hi)
    cut = np.zeros(n, dtype=bool)
    for grid_axis, column in enumerate(geometry.axes):
        lo = geometry.lower[grid_axis]
        hi = lo + geometry.cell[grid_axis] * geometry.shape[grid_axis]
        x = positions[:, column]
        cut |= (x - smoothing_lengths < lo) | (x + smoothing_lengths > hi)
    return cut, counted
