"""Multi-level SPH binning: large kernels deposited on coarser levels, carried down exactly.

A particle whose support spans many cells costs ``(2 H / dx)^d`` kernel evaluations on
the target grid. Here it is deposited instead on a coarser level ``l`` of the grid
(cells ``2^l`` times larger along every axis), the level chosen so that its support
spans at least :func:`support_cells` cells there, and S-normalised on that level by
the single-level kernels of :mod:`mapper.snsb` (so it adds exactly its amount). Each
level is then carried down to the target grid in three conservative steps (see
:mod:`mapper._prolong`):

1. the point samples of the coarse deposit become cell averages (fourth-order
   correction ``1 + delta^2 / 24`` per axis, cross terms included);
2. a conservative tensor-product quartic prolongation (5 cells per axis) refines them
   by ``2^l`` per axis (the children of a coarse cell average exactly to it), with a sign-keeping
   limiter at the steep edges of kernels;
3. the fine cell averages become point samples again (``1 - delta^2 / 24``), which is
   what single-level SNSB deposits.

Every step keeps the sum, so the map's total and every particle's amount are those
of single-level SNSB (to rounding): exactly ``A_j`` for particles not cut by a face of
a non-periodic grid. Cost per particle is bounded (at most ``(4 K + 2)^d`` cells for
``K = support_cells``), plus a pass over the cells of each level used.

Levels and faces:

* periodic grids use levels ``l`` with ``2^l`` dividing every size (the coarse lattice
  wraps like the grid);
* non-periodic grids use a coarse lattice aligned with the lower faces and padded by
  :data:`GHOST` cells beyond every face (sizes need not be divisible by ``2^l``); what
  lands outside the grid is cropped. Particles cut by a face keep the single-level
  rule (kernel values, S := 1) approximately: the kernel's part outside is lost. A
  particle not cut whose coarse footprint would reach a face is moved down one level at
  a time until it does not, so that it keeps its exact amount.

The level rule follows from ``tolerance``, the target relative L1 difference of the
map from the single-level one (see :func:`support_cells` for the calibration).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sphooc.errors import InputError
from sphooc.mapper._checks import Geometry
from sphooc.mapper._prolong import child_weights, prolong_2d, prolong_3d, smooth_axis

__all__ = [
    "DEFAULT_TOLERANCE",
    "GHOST",
    "LEVEL_METHODS",
    "LevelPlan",
    "check_levels",
    "check_tolerance",
    "make_plan",
    "support_cells",
]

#: Default target relative L1 difference of a multi-level map from the single-level one.
DEFAULT_TOLERANCE: float = 1e-3
#: Cells per axis of the prolongation's stencil (a quartic reconstruction).
STENCIL: int = 5
#: Coarse cells padded beyond each face of a non-periodic grid on every coarse level:
#: the two stencils (average correction, prolongation) reach three cells.
GHOST: int = STENCIL // 2 + 1
#: The methods that deposit on several levels, and the single-level method that makes
#: their coarse deposits.
LEVEL_METHODS: dict[str, str] = {"snsb": "snsb", "sph": "sph", "broadened": "sph"}
# Coarse lattices keep at least this many cells per axis (periodic grids).
_MIN_COARSE_CELLS = 4

# Calibration of the level rule (see support_cells): the largest relative L1 difference
# from single-level SNSB of a lone particle with a support of K coarse cells, over
# sub-cell offsets, sizes K to 2K and levels, is about C * K**-ERROR_ORDER; C per kernel
# (the larger of the 2D and 3D fits, with a margin of about 1.3).
_ERROR_ORDER = 4.0
_ERROR_AT_ONE = {
    "cubic_spline": 8.0,
    "quintic_spline": 15.0,
    "wendland_c2": 11.5,
    "wendland_c4": 21.0,
    "wendland_c6": 25.0,
}
# Smallest support, in coarse cells, ever used (below it the stencils see the kernel
# as a few cells).
_MIN_SUPPORT_CELLS = 3.0


def check_tolerance(tolerance: object) -> float:
    """Return ``tolerance`` as a float in (0, 1), or raise naming it."""
    try:
        value = float(tolerance)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"tolerance must be a number in (0, 1), got {tolerance!r}") from None
    if not (0.0 < value < 1.0):
        raise InputError(f"tolerance must be a number in (0, 1), got {tolerance!r}")
    return value


def check_levels(levels: object) -> int | None:
    """Return ``levels`` as an int >= 1, or None for ``"auto"`` (as many as useful)."""
    if levels == "auto" or levels is None:
        return None
    if isinstance(levels, bool) or not isinstance(levels, int | np.integer):
        raise InputError(f"levels must be 'auto' or an int >= 1, got {levels!r}")
    if levels < 1:
        raise InputError(f"levels must be 'auto' or an int >= 1, got {levels!r}")
    return int(levels)


def support_cells(tolerance: float, ndim: int, kernel: str) -> float:
    """Smallest support radius, in cells of a level, at which a particle goes there.

    Calibrated by measurement (``bench/mapper_multilevel.py --calibrate``): lone
    particles at random sub-cell offsets, deposited on one coarse level with supports
    of ``K`` to ``2 K`` cells and carried down, differ from single-level SNSB by at most
    about ``C K^-4`` in relative L1, ``C`` from 8 (cubic spline) to 25 (Wendland C6,
    the most peaked kernel; 3D needs up to 1.5 times more than 2D). A map's relative
    L1 difference is at most the amount-weighted mean of its particles', so
    ``K = (C / tolerance)^(1/4)`` (at least 3) meets ``tolerance``: about 9.5 cells at
    1e-3 and 5.3 at 1e-2 for the cubic spline.

    Parameters
    ----------
    tolerance : float
        Target relative L1 difference from the single-level map.
    ndim : int
        2 (projection) or 3 (grid); the calibration holds for both.
    kernel : str
        SPH kernel name.

    Returns
    -------
    float
        ``K``, in cells of the level.
    """
    del ndim  # one calibration serves both (measured in 2D and 3D)
    cells = (_ERROR_AT_ONE[kernel] / tolerance) ** (1.0 / _ERROR_ORDER)
    return max(_MIN_SUPPORT_CELLS, cells)


@dataclass(frozen=True, slots=True)
class Lattice:
    """The coarse lattice of one level.

    Attributes
    ----------
    level : int
        ``l``: cells are ``factor = 2^l`` fine cells per axis.
    geometry : Geometry
        The lattice as the single-level deposit kernels see it.
    origin : tuple of int
        Fine index of the first fine cell of lattice cell 0, per axis (``-GHOST *
        factor`` on non-periodic grids, 0 on periodic ones).
    """

    level: int
    geometry: Geometry
    origin: tuple[int, ...]

    @property
    def factor(self) -> int:
        """Fine cells per coarse cell along each axis."""
        return 1 << self.level


@dataclass(frozen=True, slots=True)
class LevelPlan:
    """Which level each particle is deposited on, and how levels are carried down.

    Attributes
    ----------
    geometry : Geometry
        The target grid (level 0).
    method : str
        The binning method (a key of :data:`LEVEL_METHODS`).
    support : float
        ``K``: a particle goes to the coarsest level where its support spans at least
        ``K`` cells.
    max_level : int
        The coarsest level used (0: single level).
    methods : Mapping
        The registry of single-level methods (:data:`mapper.snsb.METHODS`) whose
        deposits make every level (passed in: this module sits below the registry).
    """

    geometry: Geometry
    method: str
    support: float
    max_level: int
    methods: Mapping[str, Any]

    def lattice(self, level: int) -> Lattice:
        """The coarse lattice of ``level`` (>= 1)."""
        g = self.geometry
        f = 1 << level
        if g.periodic:
            shape = tuple(n // f for n in g.shape)
            origin = (0,) * g.ndim
            lower = g.lower
        else:
            shape = tuple(-(-n // f) + 2 * GHOST for n in g.shape)
            origin = (-GHOST * f,) * g.ndim
            lower = tuple(lo - GHOST * f * c for lo, c in zip(g.lower, g.cell, strict=True))
        cell = tuple(f * c for c in g.cell)
        geometry = Geometry(lower, cell, shape, g.periodic, g.axes, g.los)
        return Lattice(level, geometry, origin)

    def support_radii(self, hsml: np.ndarray) -> np.ndarray:
        """The support radii the method deposits with (broadened ones widened)."""
        if self.method == "broadened":
            return hsml + self.geometry.half_diagonal
        return hsml

    def levels_of(self, pos: np.ndarray, hsml: np.ndarray) -> np.ndarray:
        """Level of every particle, shape (N,), int64 (0: the target grid itself).

        Parameters
        ----------
        pos : numpy.ndarray, shape (N, 3)
            Positions in the target's frame (length units).
        hsml : numpy.ndarray, shape (N,)
            Support radii as given (before broadening).
        """
        g = self.geometry
        radius = self.support_radii(hsml)
        cells = radius / max(g.cell)
        with np.errstate(divide="ignore"):
            level = np.floor(np.log2(cells / self.support))
        level = np.clip(level, 0, self.max_level).astype(np.int64)
        if g.periodic or self.max_level == 0:
            return level
        # Fine-cell coordinates of the particles along the grid axes.
        u = [(pos[:, a] - lo) / c for a, lo, c in zip(g.axes, g.lower, g.cell, strict=True)]
        h = [radius / c for c in g.cell]
        cut = np.zeros(pos.shape[0], dtype=bool)
        for ua, ha, n in zip(u, h, g.shape, strict=True):
            cut |= (ua - ha < 0.0) | (ua + ha > n)
        # Not cut: keep the coarse footprint (cells whose centre lies in the support,
        # widened by the correction's stencil) inside cells wholly inside the grid.
        for lev in range(self.max_level, 0, -1):
            f = float(1 << lev)
            check = (level == lev) & ~cut
            if not check.any():
                continue
            outside = np.zeros(check.sum(), dtype=bool)
            for ua, ha, n in zip(u, h, g.shape, strict=True):
                uc = ua[check] / f
                hc = ha[check] / f
                first = np.ceil(uc - hc - 0.5) - 1
                last = np.floor(uc + hc - 0.5) + 1
                outside |= (first < 0) | (last > n // (1 << lev) - 1)
            index = np.flatnonzero(check)[outside]
            level[index] = lev - 1
        return level

    def reach(self, hsml: np.ndarray, level: np.ndarray) -> np.ndarray:
        """Distance along grid axis 0 beyond which a particle changes nothing (length).

        Its support, plus the stencils of the coarse level (half a cell, one cell for
        the average correction, two for the prolongation: 4 coarse cells with margin)
        and one fine cell for the last correction.
        """
        dx = self.geometry.cell[0]
        radius = self.support_radii(hsml)
        extra = np.where(level > 0, (GHOST + 1.0) * np.exp2(level) * dx + dx, 0.0)
        return radius + extra

    # -- rows of a slab -------------------------------------------------------------

    def buffer_rows(self, slab: tuple[int, int]) -> tuple[int, int]:
        """Fine rows (unwrapped) of the prolongation buffer of ``slab``: one row more each
        side for the last correction, unless the slab is the whole axis."""
        n0 = self.geometry.shape[0]
        if slab == (0, n0):
            return 0, n0
        if self.geometry.periodic:
            return slab[0] - 1, slab[1] + 1
        return max(slab[0] - 1, 0), min(slab[1] + 1, n0)

    def parent_rows(self, lattice: Lattice, slab: tuple[int, int]) -> tuple[int, int]:
        """Lattice rows ``[lo, hi]`` (unwrapped) whose children lie in the slab's buffer."""
        b0, b1 = self.buffer_rows(slab)
        f = lattice.factor
        return (b0 - lattice.origin[0]) // f, (b1 - 1 - lattice.origin[0]) // f

    def coarse_rows(self, lattice: Lattice, slab: tuple[int, int]) -> tuple[int, int, bool]:
        """Lattice rows ``[r0, r1)`` to deposit for ``slab``, and whether that is the whole
        periodic lattice (then ``r0 = 0``, ``r1 = m0``, rows wrap)."""
        lo, hi = self.parent_rows(lattice, slab)
        m0 = lattice.geometry.shape[0]
        r0, r1 = lo - GHOST, hi + GHOST + 1
        if self.geometry.periodic:
            if r1 - r0 >= m0:
                return 0, m0, True
            return r0, r1, False
        return max(r0, 0), min(r1, m0), False

    # -- the steps ------------------------------------------------------------------

    def deposit_coarse(
        self,
        lattice: Lattice,
        pos: np.ndarray,
        hsml: np.ndarray,
        amounts: np.ndarray,
        kernel: str,
        out: np.ndarray,
        rows: tuple[int, int],
    ) -> None:
        """Add the point-sampled, S-normalised deposit of particles on lattice rows.

        ``out`` has shape ``(r1 - r0, *lattice.shape[1:])`` for ``rows = (r0, r1)``
        (unwrapped; at most the whole lattice); the single-level method of
        :data:`LEVEL_METHODS` deposits it.
        """
        deposit = self.methods[LEVEL_METHODS[self.method]].deposit
        radius = self.support_radii(hsml)
        r0 = rows[0]
        for start, stop, local in wrapped_runs(*rows, lattice.geometry.shape[0]):
            deposit(pos, radius, amounts, out[start - r0 : stop - r0], lattice.geometry,
                    kernel, (local, local + stop - start), None)

    def finish(
        self,
        out: np.ndarray,
        slab: tuple[int, int],
        coarse: dict[int, tuple[np.ndarray, tuple[int, int, bool]]],
    ) -> None:
        """Carry coarse deposits down and add them to rows ``slab`` of the target grid.

        Parameters
        ----------
        out : numpy.ndarray, shape (i1 - i0, ...)
            Rows ``[i0, i1)`` of the target grid (added to).
        slab : (int, int)
            Those rows.
        coarse : dict
            ``level -> (deposit, (r0, r1, wrap))``: the point-sampled deposits of
            :meth:`deposit_coarse` on the rows :meth:`coarse_rows` named (they are not
            changed).
        """
        if not coarse:
            return
        g = self.geometry
        b0, b1 = self.buffer_rows(slab)
        plane = tuple(g.shape[1:]) + (1,) * (3 - g.ndim)
        buffer = np.zeros((b1 - b0, *plane))
        for level, (field, (r0, _, wrap)) in sorted(coarse.items()):
            lattice = self.lattice(level)
            averages = _averages(field.reshape(field.shape[0], *lattice_plane(lattice)),
                                 wrap, g.periodic)
            lo, hi = self.parent_rows(lattice, slab)
            m0 = lattice.geometry.shape[0]
            weights = child_weights(lattice.factor, STENCIL)
            if g.ndim == 2:
                prolong_2d(averages, r0, wrap, m0, g.periodic, lattice.factor,
                           lattice.origin[0], lattice.origin[1], lo, hi, weights, buffer, b0,
                           g.shape[1])
            else:
                prolong_3d(averages, r0, wrap, m0, g.periodic, lattice.factor,
                           lattice.origin[0], lattice.origin[1], lattice.origin[2], lo, hi,
                           weights, buffer, b0, g.shape[1], g.shape[2])
        whole = (b0, b1) == (0, g.shape[0])
        points = _smooth(buffer, -1.0 / 24.0, whole and g.periodic, g.periodic)
        rows = points[slab[0] - b0 : slab[1] - b0]
        out += rows.reshape(out.shape)


def wrapped_runs(start: int, stop: int, period: int) -> list[tuple[int, int, int]]:
    """Unwrapped rows ``[start, stop)`` of a periodic lattice as runs that do not wrap.

    Parameters
    ----------
    start, stop : int
        Unwrapped row range (``stop - start`` at most ``period``).
    period : int
        Rows of the lattice.

    Returns
    -------
    list of (int, int, int)
        ``(run_start, run_stop, local)``: unwrapped rows ``[run_start, run_stop)`` are
        the lattice's rows ``[local, local + run_stop - run_start)``; at most two runs.
    """
    runs = []
    while start < stop:
        local = start % period
        end = min(stop, start + (period - local))
        runs.append((start, end, local))
        start = end
    return runs


def lattice_plane(lattice: Lattice) -> tuple[int, ...]:
    """Shape of one lattice row as a 2-D plane (``(m1, 1)`` in 2D, ``(m1, m2)`` in 3D)."""
    shape = lattice.geometry.shape[1:]
    return (*shape, 1) if len(shape) == 1 else tuple(shape)


def _smooth(field: np.ndarray, coef: float, periodic0: bool, periodic_rest: bool) -> np.ndarray:
    # (1 + coef delta_0^2)(1 + coef delta_1^2)(1 + coef delta_2^2) field, conservative.
    src = np.ascontiguousarray(field)
    for axis in range(3):
        if src.shape[axis] == 1:
            continue
        dst = np.empty_like(src)
        smooth_axis(src, dst, axis, periodic0 if axis == 0 else periodic_rest, coef)
        src = dst
    return src


def _averages(field: np.ndarray, wrap: bool, periodic: bool) -> np.ndarray:
    # Point samples of the coarse deposit -> cell averages (to fourth order).
    return _smooth(field, 1.0 / 24.0, wrap, periodic)


def _max_level(geometry: Geometry) -> int:
    if geometry.periodic:
        level = 0
        while all(n % (2 << level) == 0 and n // (2 << level) >= _MIN_COARSE_CELLS
                  for n in geometry.shape):
            level += 1
        return level
    return max(0, math.ceil(math.log2(max(geometry.shape))))


def make_plan(
    geometry: Geometry,
    method: str,
    levels: int | None,
    tolerance: float,
    kernel: str,
    methods: Mapping[str, Any],
) -> LevelPlan | None:
    """The level plan of a map, or None when it is made on one level.

    Parameters
    ----------
    geometry : Geometry
        The target grid.
    method : str
        The binning method; only those of :data:`LEVEL_METHODS` use levels.
    levels : int or None
        Most levels to use (None: as many as useful; 1: the single-level map).
    tolerance : float
        Target relative L1 difference from the single-level map.
    kernel : str
        SPH kernel name (the level rule depends on its shape).
    methods : Mapping
        The single-level registry, :data:`mapper.snsb.METHODS`.
    """
    if method not in LEVEL_METHODS or levels == 1:
        return None
    top = _max_level(geometry)
    if levels is not None:
        top = min(top, levels - 1)
    if top == 0:
        return None
    return LevelPlan(geometry, method, support_cells(tolerance, geometry.ndim, kernel), top,
                     methods)


def deposit_levels(
    plan: LevelPlan,
    pos: np.ndarray,
    hsml: np.ndarray,
    amounts: np.ndarray,
    out: np.ndarray,
    kernel: str,
    slab: tuple[int, int],
    s_values: np.ndarray | None,
) -> None:
    """Deposit checked particles on their levels and add rows ``slab`` into ``out``.

    Parameters
    ----------
    plan : LevelPlan
        From :func:`make_plan`.
    pos, hsml, amounts : numpy.ndarray
        Checked float64 particles, positions in the target's frame.
    out : numpy.ndarray
        Rows ``slab`` of the target grid, shape ``(i1 - i0, ...)`` (added to).
    kernel : str
        SPH kernel name.
    slab : (int, int)
        Rows of the target grid that ``out`` holds.
    s_values : numpy.ndarray or None
        S values of the particles on the target grid (used for level 0 only).
    """
    level = plan.levels_of(pos, hsml)
    fine = np.flatnonzero(level == 0)
    if fine.size:
        s_fine = None if s_values is None else s_values[fine]
        plan.methods[plan.method].deposit(pos[fine], hsml[fine], amounts[fine], out,
                                          plan.geometry, kernel, slab, s_fine)
    coarse: dict[int, tuple[np.ndarray, tuple[int, int, bool]]] = {}
    for lev in range(1, plan.max_level + 1):
        members = np.flatnonzero(level == lev)
        if members.size == 0:
            continue
        lattice = plan.lattice(lev)
        r0, r1, wrap = plan.coarse_rows(lattice, slab)
        if r1 <= r0:
            continue
        field = np.zeros((r1 - r0, *lattice.geometry.shape[1:]))
        plan.deposit_coarse(lattice, pos[members], hsml[members], amounts[members], kernel,
                            field, (r0, r1))
        coarse[lev] = (field, (r0, r1, wrap))
    plan.finish(out, slab, coarse)
