"""Public map-making entry points: grids, projections, weighted maps, S diagnostics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphooc.errors import InputError
from sphooc.mapper._checks import check_kernel, check_particles
from sphooc.mapper.multilevel import DEFAULT_TOLERANCE
from sphooc.mapper.snsb import (
    check_method,
    cut_and_counted,
    deposit_checked,
    s_values_checked,
)
from sphooc.mapper.target import Target, as_target

__all__ = [
    "DEFAULT_S_EDGES",
    "SFractions",
    "grid",
    "map_particles",
    "mass_fractions_by_s",
    "project",
    "s_values",
    "weighted_grid",
    "weighted_map",
    "weighted_project",
]


def _deposit_pair(
    pos: np.ndarray,
    hsml: np.ndarray,
    first: np.ndarray,
    second: np.ndarray | None,
    target: Target,
    method: str,
    kernel: str,
    s_always: bool,
    levels: int | str,
    tolerance: float,
) -> tuple[np.ndarray, np.ndarray | None]:
    # One or two deposits of the same particles, sharing the S values of single-level
    # SNSB (multi-level deposits compute theirs on each level, at bounded cost).
    s = None
    if method == "snsb" and levels == 1 and (second is not None or s_always):
        s = s_values_checked(pos, hsml, target, kernel)
    options = {"method": method, "kernel": kernel, "s_values": s, "levels": levels,
               "tolerance": tolerance}
    result = deposit_checked(pos, hsml, first, np.zeros(target.shape), target, **options)
    if second is None:
        return result, None
    return result, deposit_checked(pos, hsml, second, np.zeros(target.shape), target, **options)


def map_particles(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    target: Target,
    *,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    normalise: bool = False,
    volumes: np.ndarray | None = None,
    levels: int | str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Bin SPH particles onto a :class:`mapper.Target`: a 3D grid or a 2D projection.

    The one implementation behind :func:`grid` and :func:`project`.

    Parameters
    ----------
    positions, smoothing_lengths, amounts, method, kernel, normalise, volumes
        As for :func:`grid`.
    levels, tolerance
        As for :func:`grid`.
    target : mapper.Target
        The grid or projection (box, shape, axis, periodic, rotation).

    Returns
    -------
    numpy.ndarray of float64, shape ``target.shape``
        Amount per unit volume (grid) or area (projection).
    """
    method = check_method(method)
    kernel = check_kernel(kernel)
    extra = {"amounts": amounts}
    if normalise:
        if volumes is None:
            raise InputError("volumes (m_j / rho_j) are required when normalise=True")
        extra["volumes"] = volumes
    elif volumes is not None:
        raise InputError("volumes are only used with normalise=True")
    pos, hsml, arrays = check_particles(positions, smoothing_lengths, extra)
    result, unity = _deposit_pair(target.view(pos), hsml, arrays["amounts"],
                                  arrays.get("volumes"), target, method, kernel, s_always=False,
                                  levels=levels, tolerance=tolerance)
    return result if unity is None else _ratio(result, unity)


def _ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """``numerator / denominator`` where the denominator is positive, else zero."""
    result = np.zeros_like(numerator)
    np.divide(numerator, denominator, out=result, where=denominator > 0.0)
    return result


def grid(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    *,
    box: object,
    shape: int | tuple[int, int, int],
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    normalise: bool = False,
    volumes: np.ndarray | None = None,
    levels: int | str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Bin SPH particles onto a regular 3D grid.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle positions (length units), float32 or float64, finite.
    smoothing_lengths : array_like, shape (N,)
        Kernel support radii H (length units; Gadget's convention), > 0.
    amounts : array_like, shape (N,)
        Extensive per-particle amounts: mass for density, ``m_j / rho_j * A_j`` in general.
    box : ((x0, x1), (y0, y1), (z0, z1))
        The region gridded (length units).
    shape : int or (int, int, int)
        Cells per axis.
    method : str
        ``"snsb"`` (default), ``"sph"``, ``"broadened"``, ``"ngp"``, ``"cic"``,
        ``"tsc"`` or ``"reference"`` (slow; tests). See :mod:`mapper.snsb`.
    kernel : str
        SPH kernel, one of :data:`mapper.KERNEL_NAMES`.
    periodic : bool
        Treat the box as periodic: kernels wrap across it and every particle counts.
    normalise : bool
        Divide by the unity field ``I = sum_j V_j W_j`` (eq. VI-14, Price 2007),
        binned with the same method; requires ``volumes``. Cells no particle reaches
        are zero.
    volumes : array_like, shape (N,), optional
        Particle volumes ``m_j / rho_j`` for ``normalise=True``.
    levels : int or "auto"
        Grid levels of the ``"snsb"``, ``"sph"`` and ``"broadened"`` maps
        (:mod:`mapper.multilevel`): a particle whose support spans many cells is
        deposited on a coarser level and carried down exactly in mass, so its cost is
        bounded. ``1``: the exact single-level map; ``"auto"`` (default): as many
        levels as useful; an int: at most that many.
    tolerance : float
        Target relative L1 difference of the multi-level map from the single-level
        one (default 1e-3); larger is faster.

    Returns
    -------
    numpy.ndarray of float64, shape (nx, ny, nz)
        Amount per unit volume, indexed ``[ix, iy, iz]``, cell centres at
        ``x0 + (i + 0.5) dx``.

    Raises
    ------
    ValueError
        On NaN or infinite input, non-positive smoothing lengths, mismatched lengths,
        an empty particle set, an unknown kernel or method, or a box of zero width.
    """
    return map_particles(positions, smoothing_lengths, amounts,
                         Target.grid(box, shape, periodic=periodic), method=method,
                         kernel=kernel, normalise=normalise, volumes=volumes, levels=levels,
                         tolerance=tolerance)


def project(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    *,
    box: object,
    shape: int | tuple[int, int],
    axis: int = 2,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    normalise: bool = False,
    volumes: np.ndarray | None = None,
    levels: int | str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Project SPH particles along ``axis`` onto a 2D map with projected kernels.

    Computed natively in 2D (eq. VI-23, VI-24), not through a 3D grid. Particles count
    when their centre lies in ``[lo, hi)`` of the box along ``axis`` (all of them when
    ``periodic``).

    Parameters
    ----------
    positions, smoothing_lengths, amounts, box, method, kernel, periodic, normalise, volumes
        As for :func:`grid`; with ``normalise`` the result is a column-weighted mean.
    levels, tolerance
        As for :func:`grid`.
    shape : int or (int, int)
        Pixels along the two remaining axes, in increasing axis order.
    axis : int
        The line of sight: 0, 1 or 2.

    Returns
    -------
    numpy.ndarray of float64, shape (n_a, n_b)
        Amount per unit area (e.g. surface density) over the remaining axes ``a < b``,
        e.g. indexed ``[ix, iy]`` for ``axis=2``.

    Raises
    ------
    ValueError
        As for :func:`grid`, and for an axis not in (0, 1, 2).
    """
    return map_particles(positions, smoothing_lengths, amounts,
                         Target.projection(box, shape, axis=axis, periodic=periodic),
                         method=method, kernel=kernel, normalise=normalise, volumes=volumes,
                         levels=levels, tolerance=tolerance)


def weighted_map(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    weights: np.ndarray,
    values: np.ndarray,
    target: Target,
    *,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    levels: int | str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Weighted mean of an intensive quantity on a :class:`mapper.Target`.

    The one implementation behind :func:`weighted_grid` and :func:`weighted_project`.

    Parameters
    ----------
    positions, smoothing_lengths, weights, values, method, kernel
        As for :func:`weighted_grid`.
    levels, tolerance
        As for :func:`grid`.
    target : mapper.Target
        The grid or projection.

    Returns
    -------
    numpy.ndarray of float64, shape ``target.shape``
        The weighted mean in the units of ``values``; zero where no particle reaches.
    """
    pos, hsml, arrays = check_particles(
        positions, smoothing_lengths, {"weights": weights, "values": values}
    )
    method = check_method(method)
    kernel = check_kernel(kernel)
    numerator, denominator = _deposit_pair(
        target.view(pos), hsml, arrays["weights"] * arrays["values"], arrays["weights"],
        target, method, kernel, s_always=True, levels=levels, tolerance=tolerance,
    )  # fmt: skip
    return _ratio(numerator, denominator)


def weighted_grid(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    weights: np.ndarray,
    values: np.ndarray,
    *,
    box: object,
    shape: int | tuple[int, int, int],
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    levels: int | str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Weighted mean of an intensive quantity on a 3D grid.

    ``sum_j w_j A_j W~_j / sum_j w_j W~_j`` per cell, with ``W~`` the method's
    (S-normed) kernel: mass-weighted with ``weights = masses`` (e.g. temperature),
    the unity-normalised field (eq. VI-14) with ``weights = m_j / rho_j``.

    Parameters
    ----------
    positions, smoothing_lengths, box, shape, method, kernel, periodic, levels, tolerance
        As for :func:`grid`.
    weights : array_like, shape (N,)
        Per-particle weights (e.g. masses), finite.
    values : array_like, shape (N,)
        The intensive quantity per particle (e.g. temperature), finite.

    Returns
    -------
    numpy.ndarray of float64, shape (nx, ny, nz)
        The weighted mean in the units of ``values``; zero in cells that no particle
        reaches.
    """
    return weighted_map(positions, smoothing_lengths, weights, values,
                        Target.grid(box, shape, periodic=periodic), method=method,
                        kernel=kernel, levels=levels, tolerance=tolerance)


def weighted_project(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    weights: np.ndarray,
    values: np.ndarray,
    *,
    box: object,
    shape: int | tuple[int, int],
    axis: int = 2,
    method: str = "snsb",
    kernel: str = "cubic_spline",
    periodic: bool = False,
    levels: int | str = "auto",
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Weighted mean of an intensive quantity along the line of sight (2D map).

    As :func:`weighted_grid` with the projected kernels of :func:`project`; with
    ``weights = masses`` this is the mass-weighted column mean (e.g. of temperature).

    Returns
    -------
    numpy.ndarray of float64, shape (n_a, n_b)
        The weighted mean in the units of ``values``; zero where no particle reaches.
    """
    return weighted_map(positions, smoothing_lengths, weights, values,
                        Target.projection(box, shape, axis=axis, periodic=periodic),
                        method=method, kernel=kernel, levels=levels, tolerance=tolerance)


def s_values(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    *,
    box: object = None,
    shape: int | tuple[int, ...] | None = None,
    axis: int | None = None,
    kernel: str = "cubic_spline",
    periodic: bool = False,
    target: Target | None = None,
) -> np.ndarray:
    """Per-particle S values (eq. VI-15) on a 3D grid (``axis=None``) or a 2D map.

    Parameters
    ----------
    positions, smoothing_lengths, box, kernel, periodic
        As for :func:`grid`.
    shape : int or tuple of int
        3 ints for a grid, 2 for a projection.
    axis : int or None
        ``None`` for the 3D grid, else the projection axis.
    target : mapper.Target, optional
        The grid or projection, instead of ``box``, ``shape``, ``axis``, ``periodic``.

    Returns
    -------
    numpy.ndarray of float64, shape (N,)
        The discrete kernel sums (dimensionless); 0 for particles that fall through the
        grid and for those not counted in a projection.
    """
    target = as_target(target, box, shape, axis=axis, periodic=periodic)
    kernel = check_kernel(kernel)
    pos, hsml, _ = check_particles(positions, smoothing_lengths, {})
    return s_values_checked(target.view(pos), hsml, target, kernel)


#: Default S-range edges, after figure VI.5: fallen through (S < 1e-4), S < 0.5,
#: 0.5-0.99, within 1 % of one, 1.01-2, S > 2.
DEFAULT_S_EDGES: tuple[float, ...] = (0.0, 1e-4, 0.5, 0.99, 1.01, 2.0, np.inf)


@dataclass(frozen=True, slots=True)
class SFractions:
    """Fractions of the total amount by S range (figure VI.5).

    Attributes
    ----------
    edges : numpy.ndarray, shape (B + 1,)
        S-range edges; bin ``b`` is ``edges[b] <= S < edges[b + 1]``.
    fractions : numpy.ndarray, shape (B,)
        Fraction of the counted amount in each S range (particles not cut by the grid).
    cut_fraction : float
        Fraction of the counted amount in particles cut by a grid face (S := 1).
    total : float
        The counted amount (sum over counted particles).
    """

    edges: np.ndarray
    fractions: np.ndarray
    cut_fraction: float
    total: float


def mass_fractions_by_s(
    positions: np.ndarray,
    smoothing_lengths: np.ndarray,
    amounts: np.ndarray,
    *,
    box: object = None,
    shape: int | tuple[int, ...] | None = None,
    axis: int | None = None,
    kernel: str = "cubic_spline",
    periodic: bool = False,
    edges: tuple[float, ...] = DEFAULT_S_EDGES,
    target: Target | None = None,
) -> SFractions:
    """Fractions of the amount (mass) carried by particles in ranges of S.

    Parameters
    ----------
    positions, smoothing_lengths, amounts, box, shape, axis, kernel, periodic, target
        As for :func:`s_values`; ``amounts`` are the per-particle masses.
    edges : sequence of float
        Increasing S-range edges.

    Returns
    -------
    SFractions
        Fractions per range; ranges and cut particles together sum to one.
    """
    target = as_target(target, box, shape, axis=axis, periodic=periodic)
    kernel = check_kernel(kernel)
    pos, hsml, arrays = check_particles(positions, smoothing_lengths, {"amounts": amounts})
    pos = target.view(pos)
    edge_array = np.asarray(edges, dtype=np.float64)
    if edge_array.ndim != 1 or edge_array.size < 2 or np.any(np.diff(edge_array) <= 0):
        raise InputError(f"edges must be increasing, got {edges!r}")
    s = s_values_checked(pos, hsml, target, kernel)
    cut, counted = cut_and_counted(pos, hsml, target.geometry)
    mass = arrays["amounts"]
    total = float(mass[counted].sum())
    if total == 0.0:
        raise InputError("amounts of the counted particles sum to zero")
    normal = counted & ~cut
    index = np.searchsorted(edge_array, s[normal], side="right") - 1
    inside = (index >= 0) & (index < edge_array.size - 1)
    binned = np.bincount(index[inside], weights=mass[normal][inside],
                         minlength=edge_array.size - 1)
    return SFractions(edge_array, binned / total, float(mass[counted & cut].sum()) / total,
                      total)
