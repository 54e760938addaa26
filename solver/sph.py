"""SPH density and smoothing-length estimates for particles that carry none.

Conventions follow Gadget: the smoothing length is the kernel support radius H
(``W(r, H) = w(r / H) / H**3``), the density is a gather sum that includes the particle
itself, and the neighbour number is the kernel-weighted one,
``N_ngb = (4 pi / 3) H_i**3 rho_i / m_i``. Three-dimensional positions only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sphooc.errors import InputError
from sphooc.solver import _tree
from sphooc.solver._checks import check_positions, check_radii, per_particle
from sphooc.solver.neighbours import KDTree
from sphooc.sph.kernels import get_kernel, kernel_dw, kernel_values, kernel_w
from sphooc.sph.threads import thread_share, threaded

__all__ = ["kernel_neighbour_numbers", "smoothing_lengths", "sph_density"]

# Queries are solved in chunks of this many particles, so the temporary neighbour lists
# stay bounded (about 100 neighbours x 8 bytes each per particle).
_CHUNK = 1 << 18
_VOLUME = 4.0 * math.pi / 3.0


def _check_masses(masses: np.ndarray | float, n: int) -> np.ndarray:
    return per_particle(masses, n, "masses", positive=True)


def _check_3d(points: np.ndarray) -> None:
    if points.shape[1] != 3:
        raise InputError(f"positions must be three-dimensional, got shape {points.shape}")


def sph_density(
    positions: np.ndarray,
    masses: np.ndarray | float,
    smoothing_lengths: np.ndarray | float,
    *,
    kernel: str = "cubic_spline",
    box_size: float | np.ndarray | None = None,
) -> np.ndarray:
    """Gather SPH density, self included: ``rho_i = sum_j m_j W(|x_i - x_j|, H_i)``.

    Parameters
    ----------
    positions : (n, 3) array_like
        Particle positions, length units.
    masses : (n,) array_like or float
        Particle masses, mass units.
    smoothing_lengths : (n,) array_like or float
        Kernel support radii H, length units.
    kernel : str
        Kernel name (see :mod:`sphooc.sph.kernels`), default Gadget's cubic spline.
    box_size : float or (3,) array_like or None
        Periodic box length(s); ``None`` for an open box.

    Returns
    -------
    (n,) float64
        Densities, mass / length**3.
    """
    points = check_positions(positions)
    _check_3d(points)
    n = points.shape[0]
    mass = _check_masses(masses, n)
    radii = check_radii(smoothing_lengths, n, "smoothing_lengths")
    if n == 0:
        return np.zeros(0)
    tree = KDTree.build(points, box_size=box_size)
    return tree.density(points, radii, mass, kernel)


def kernel_neighbour_numbers(
    densities: np.ndarray, masses: np.ndarray | float, smoothing_lengths: np.ndarray
) -> np.ndarray:
    """Gadget's kernel-weighted neighbour number ``(4 pi / 3) H**3 rho / m``.

    Parameters
    ----------
    densities : (n,) array_like
        Gather densities with support ``smoothing_lengths``, mass / length**3.
    masses : (n,) array_like or float
        Particle masses.
    smoothing_lengths : (n,) array_like
        Kernel support radii H, length units.

    Returns
    -------
    (n,) float64
    """
    hsml = np.asarray(smoothing_lengths, dtype=np.float64)
    return _VOLUME * hsml**3 * np.asarray(densities, dtype=np.float64) / masses


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _row_distances_share(
    offsets, indices, query_points, points, box, periodic, distances, thread, threads
):
    """Minimum-image distance from query row ``q`` to each of its listed particles."""
    share_lo, share_hi = thread_share(0, offsets.size - 1, thread, threads)
    for row in range(share_lo, share_hi):
        for k in range(offsets[row], offsets[row + 1]):
            j = indices[k]
            r2 = 0.0
            for axis in range(3):
                delta = query_points[row, axis] - points[j, axis]
                if periodic:
                    delta -= box[axis] * np.rint(delta / box[axis])
                r2 += delta * delta
            distances[k] = np.sqrt(r2)


_row_distances = threaded(_row_distances_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _solve_rows_share(
    kernel, offsets, indices, distances, masses, query_masses, radius, target, tolerance, hsml,
    thread, threads,
):
    """Solve ``(4 pi / 3) / m_i sum_j m_j w(r_ij / H) = target`` for H in (0, radius].

    The left side grows monotonically with H; Newton steps are kept inside a bisection
    bracket. Returns H per row in ``hsml``. ``kernel`` is the kernel's number
    (``Kernel.index``).
    """
    share_lo, share_hi = thread_share(0, offsets.size - 1, thread, threads)
    for row in range(share_lo, share_hi):
        start = offsets[row]
        stop = offsets[row + 1]
        scale = 4.0 * np.pi / 3.0 / query_masses[row]
        low = 0.0
        high = radius[row]
        h = high
        for _ in range(200):
            value = 0.0
            slope = 0.0
            for k in range(start, stop):
                q = distances[k] / h
                mass = masses[indices[k]]
                value += mass * kernel_w(kernel, 3, q)
                slope -= mass * kernel_dw(kernel, 3, q) * q / h
            value = scale * value - target
            slope *= scale
            if value < 0.0:
                low = h
            else:
                high = h
            if abs(value) <= tolerance * target or high - low <= tolerance * high:
                break
            step = h - value / slope if slope > 0.0 else -1.0
            h = step if low < step < high else 0.5 * (low + high)
        hsml[row] = h


_solve_rows = threaded(_solve_rows_share)


def smoothing_lengths(
    positions: np.ndarray,
    masses: np.ndarray | float,
    n_neighbours: float | None = None,
    *,
    kernel: str = "cubic_spline",
    box_size: float | np.ndarray | None = None,
    tolerance: float = 1e-6,
    initial: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Support radii H with Gadget's kernel-weighted neighbour number, and densities.

    Solves ``(4 pi / 3) H_i**3 rho_i(H_i) / m_i = n_neighbours`` per particle, with
    ``rho_i(H) = sum_j m_j W(|x_ij|, H)`` (self included), by Newton steps safeguarded
    by bisection.

    Parameters
    ----------
    positions : (n, 3) array_like
        Particle positions, length units.
    masses : (n,) array_like or float
        Particle masses, mass units.
    n_neighbours : float, optional
        Target kernel-weighted neighbour number; default the kernel's customary one
        (64 for the cubic spline).
    kernel : str
        Kernel name (see :mod:`sphooc.sph.kernels`).
    box_size : float or (3,) array_like or None
        Periodic box length(s); ``None`` for an open box.
    tolerance : float
        Relative tolerance: the solve stops when the neighbour number is within
        ``tolerance * n_neighbours`` or the bracket on H is below ``tolerance * H``.
    initial : (n,) array_like, optional
        First guesses for H (e.g. the last snapshot's), length units.

    Returns
    -------
    smoothing_lengths : (n,) float64
        Support radii H, length units.
    densities : (n,) float64
        Gather densities at those H, mass / length**3.

    Raises
    ------
    ValueError
        For bad positions, masses, box or a target below the self contribution
        (``4 pi / 3 * w(0)``, 10.7 for the cubic spline).
    """
    points = check_positions(positions)
    _check_3d(points)
    n = points.shape[0]
    mass = _check_masses(masses, n)
    kernel_index = get_kernel(kernel).index
    if n_neighbours is None:
        n_neighbours = get_kernel(kernel).default_neighbours
    self_number = _VOLUME * float(kernel_values(kernel, 0.0, 3))
    if not (np.isfinite(n_neighbours) and n_neighbours > self_number):
        raise InputError(
            f"n_neighbours must exceed the self contribution {self_number:.3g}, "
            f"got {n_neighbours!r}"
        )
    if not (0.0 < tolerance < 1.0):
        raise InputError(f"tolerance must lie in (0, 1), got {tolerance!r}")
    if n == 0:
        return np.zeros(0), np.zeros(0)
    tree = KDTree.build(points, box_size=box_size)
    if initial is None:
        # The smallest tree node holding a few times the target number of particles
        # gives a local density, hence a radius that mostly needs no correction.
        radius = np.empty(n)
        _tree.radius_guess(
            tree.order,
            tree.node_start,
            tree.node_stop,
            tree.node_low,
            tree.node_high,
            tree.depth,
            3,
            2.0 * float(n_neighbours),
            radius,
        )
        # That radius would hold twice the target; the count pass aims in between.
        radius *= 0.5 ** (1.0 / 3.0)
        extent = np.ptp(points, axis=0)
        volume = float(np.prod(np.where(extent > 0, extent, 1.0)))
        if tree.periodic:
            volume = float(np.prod(tree.box))
        fallback = (n_neighbours * volume / (_VOLUME * n)) ** (1.0 / 3.0)
        radius = np.where(np.isfinite(radius) & (radius > 0.0), radius, fallback)
    else:
        radius = check_radii(initial, n, "initial").copy()
    # A count-only pass is cheap: move the search radius until it holds between 1.2 and
    # 6 times the target (plain) neighbour number, bisecting geometrically once a radius
    # with too few and one with too many are known (clumpy data would oscillate).
    cap = 0.49 * float(tree.box.min()) if tree.periodic else np.inf
    radius = np.minimum(radius, cap)
    below = np.zeros(n)
    above = np.full(n, np.inf)
    # Rows are walked in tree order, so that consecutive queries share cached nodes.
    active = tree.order.copy()
    for _ in range(100):
        counts = tree.count(
            points[active], radius[active], query_order=np.arange(active.size)
        )
        too_few = counts < 1.2 * n_neighbours
        too_many = counts > 6.0 * n_neighbours
        if too_few.any() and np.all(radius[active[too_few]] >= cap):
            raise InputError("the requested neighbour number needs a support beyond half the box")
        unresolved = too_few | too_many
        active = active[unresolved]
        if active.size == 0:
            break
        too_few = too_few[unresolved]
        current = radius[active]
        below[active] = np.where(too_few, current, below[active])
        above[active] = np.where(too_few, above[active], current)
        factor = np.clip(np.cbrt(2.0 * n_neighbours / np.maximum(counts[unresolved], 1)), 0.5, 2.0)
        proposal = current * factor
        bracketed = np.isfinite(above[active]) & (below[active] > 0.0)
        outside = (proposal <= below[active]) | (proposal >= above[active])
        midpoint = np.sqrt(below[active] * np.where(bracketed, above[active], 1.0))
        radius[active] = np.minimum(np.where(bracketed & outside, midpoint, proposal), cap)
    hsml = np.empty(n)
    sorted_points = np.ascontiguousarray(tree.sorted_positions[np.argsort(tree.order)])
    pending = tree.order.copy()
    while pending.size:
        # A radius that the root turns out to exceed is widened and the row solved again.
        retry = []
        for start in range(0, pending.size, _CHUNK):
            rows = pending[start : start + _CHUNK]
            query = sorted_points[rows]
            offsets, indices = tree.lists(
                query, radius[rows], query_order=np.arange(rows.size), sort_rows=False
            )
            distances = np.empty(indices.size)
            _row_distances(
                offsets, indices, query, sorted_points, tree.box, tree.periodic, distances
            )
            solved = np.empty(rows.size)
            _solve_rows(
                kernel_index,
                offsets,
                indices,
                distances,
                mass,
                mass[rows],
                radius[rows],
                float(n_neighbours),
                tolerance,
                solved,
            )
            too_small = solved >= radius[rows] * (1.0 - tolerance)
            hsml[rows] = solved
            retry.append(rows[too_small])
        pending = np.concatenate(retry) if retry else np.zeros(0, dtype=np.int64)
        if np.any(radius[pending] >= cap):
            raise InputError("the requested neighbour number needs a support beyond half the box")
        # 1.3 times the radius about doubles the neighbours: roots just beyond the first
        # radius (the common case) need no search of eight times as many.
        radius[pending] = np.minimum(1.3 * radius[pending], cap)
    densities = tree.density(sorted_points, hsml, mass, kernel)
    return hsml, densities
