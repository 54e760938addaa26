"""Radial profiles: spherical and cylindrical bins, mass- or volume-weighted, densities.

All functions take plain arrays or astropy Quantities (positions, centre and radii in
one length unit; units are carried through to the result). Distances wrap in a periodic
box when ``box_size`` is given. Bins are log-spaced by default.

``density_profile`` divides the mass in each shell by the shell volume. With smoothing
lengths it spreads every particle's mass over the shells its kernel overlaps, by the
exact fraction of the kernel inside each sphere, and renormalises so that each particle
contributes exactly its mass (the S-normalisation of SNSB applied to radial shells);
particles whose kernel reaches past the outer edge are cut without renormalising.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import astropy.constants as const
import astropy.units as u
import numpy as np
from numba import njit

from sphooc.errors import InputError
from sphooc.ooc.atomic import atomic_output
from sphooc.sph.kernels import get_kernel, kernel_values, kernel_w_call

__all__ = [
    "PIECE_SHELL_INTEGRALS",
    "Profile",
    "circular_velocity",
    "density_profile",
    "halo_profile",
    "radial_bins",
    "radial_distances",
    "radial_profile",
]

#: Bound on the work of one call of the compiled kernel spread of a density profile, in
#: kernel-mass integrals (particles times shell edges, about 0.1 s). Python handles
#: signals (Ctrl-C, SIGTERM) only between two compiled calls, so the particles are
#: spread in pieces of at most this much work.
PIECE_SHELL_INTEGRALS: int = 1 << 17


@dataclass(frozen=True, slots=True)
class Profile:
    """A binned radial profile.

    Attributes
    ----------
    edges : numpy.ndarray or Quantity
        Bin edges, shape (n_bins + 1,), length.
    radii : numpy.ndarray or Quantity
        Bin centres (geometric mean of the edges for log bins, else arithmetic), shape
        (n_bins,).
    values : numpy.ndarray or Quantity
        The profile, shape (n_bins,) (or (n_bins, k) for vector fields); NaN where a bin
        holds no particle (mean profiles only).
    counts : numpy.ndarray
        Particles per bin, shape (n_bins,), int64.
    """

    edges: Any
    radii: Any
    values: Any
    counts: np.ndarray

    def write_csv(self, path: Any, name: str = "value") -> None:
        """Write ``r_low, r_high, r, value(s), count`` columns with units in the header.

        Written atomically: a failure leaves no partial file, an old file unchanged.
        """
        def plain(a: Any) -> np.ndarray:
            return np.asarray(getattr(a, "value", a), dtype=np.float64)

        edges, values = plain(self.edges), plain(self.values)
        values = values.reshape(values.shape[0], -1)
        r_unit = str(getattr(self.edges, "unit", ""))
        v_unit = str(getattr(self.values, "unit", ""))
        names = [name] if values.shape[1] == 1 else [f"{name}_{i}" for i in range(values.shape[1])]
        table = np.column_stack([edges[:-1], edges[1:], plain(self.radii), values, self.counts])
        header = ",".join(
            [f"r_low [{r_unit}]", f"r_high [{r_unit}]", f"r [{r_unit}]"]
            + [f"{n} [{v_unit}]" for n in names] + ["count"]
        )
        with atomic_output(path) as temporary:
            np.savetxt(temporary, table, delimiter=",", header=header, comments="",
                       fmt=["%.8e"] * (3 + values.shape[1]) + ["%d"])


def _strip(value: Any) -> tuple[np.ndarray, u.UnitBase | None]:
    if isinstance(value, u.Quantity):
        return np.asarray(value.value), value.unit
    return np.asarray(value), None


def _length_values(value: Any, unit: u.UnitBase | None, name: str) -> np.ndarray:
    """Values of a length in ``unit`` (the positions' unit), or plain if unitless."""
    if isinstance(value, u.Quantity):
        if unit is None:
            raise InputError(f"{name} has a unit but the positions have none")
        return np.asarray(value.to_value(unit), dtype=np.float64)
    if unit is not None and value is not None:
        raise InputError(f"{name} needs a unit (the positions are in {unit})")
    return None if value is None else np.asarray(value, dtype=np.float64)


def radial_distances(
    positions: Any,
    centre: Any,
    *,
    box_size: Any = None,
    cylindrical: bool = False,
    axis: int = 2,
) -> Any:
    """Distances from a centre, wrapped to the nearest periodic image.

    Parameters
    ----------
    positions : array-like or Quantity
        Shape (n, 3), length.
    centre : array-like or Quantity
        Shape (3,), same length unit.
    box_size : float or Quantity, optional
        Side of the periodic box; no wrapping when omitted.
    cylindrical : bool
        Distance from the axis through ``centre`` along ``axis`` instead.
    axis : int
        The cylinder axis (0, 1 or 2).

    Returns
    -------
    numpy.ndarray or Quantity
        Shape (n,), in the unit of ``positions``.
    """
    values, unit = _strip(positions)
    if values.ndim != 2 or values.shape[1] != 3:
        raise InputError(f"positions must have shape (n, 3), got {values.shape}")
    centre_values = _length_values(centre, unit, "centre")
    if centre_values is None or centre_values.shape != (3,):
        raise InputError("centre must have shape (3,)")
    delta = values.astype(np.float64) - centre_values
    box = _length_values(box_size, unit, "box_size")
    if box is not None:
        box = np.broadcast_to(box, (3,))
        delta -= box * np.round(delta / box)
    if cylindrical:
        if axis not in (0, 1, 2):
            raise InputError(f"axis must be 0, 1 or 2, got {axis}")
        delta[:, axis] = 0.0
    distance = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    return distance * unit if unit is not None else distance


def radial_bins(
    r_min: Any, r_max: Any, n_bins: int = 20, *, log: bool = True
) -> Any:
    """Bin edges between ``r_min`` and ``r_max``.

    Parameters
    ----------
    r_min, r_max : float or Quantity
        Inner and outer edge (``r_min > 0`` for log bins).
    n_bins : int
        Number of bins.
    log : bool
        Log-spaced (default) or linear.

    Returns
    -------
    numpy.ndarray or Quantity
        Shape (n_bins + 1,).
    """
    unit = r_max.unit if isinstance(r_max, u.Quantity) else None
    lo = float(r_min.to_value(unit) if isinstance(r_min, u.Quantity) else r_min)
    hi = float(r_max.to_value(unit) if unit is not None else r_max)
    if n_bins < 1:
        raise InputError(f"n_bins must be >= 1, got {n_bins}")
    if not hi > lo or (log and not lo > 0) or lo < 0:
        raise InputError(f"need 0 {'<' if log else '<='} r_min < r_max, got {lo}, {hi}")
    edges = np.geomspace(lo, hi, n_bins + 1) if log else np.linspace(lo, hi, n_bins + 1)
    return edges * unit if unit is not None else edges


def _edges(bins: Any, r_unit: u.UnitBase | None, distances: np.ndarray, log: bool) -> np.ndarray:
    if np.ndim(bins) == 0:
        positive = distances[distances > 0]
        if positive.size == 0:
            raise InputError("no particle away from the centre to bin")
        lo = positive.min() if log else 0.0
        return np.asarray(radial_bins(lo, positive.max() * (1 + 1e-12), int(bins), log=log))
    edges = _length_values(bins, r_unit, "bins")
    if edges.ndim != 1 or edges.shape[0] < 2 or np.any(np.diff(edges) <= 0):
        raise InputError("bins must be an increasing 1-D array of at least two edges")
    return edges


def _centres(edges: np.ndarray, log: bool) -> np.ndarray:
    if log and edges[0] > 0:
        return np.sqrt(edges[:-1] * edges[1:])
    return 0.5 * (edges[:-1] + edges[1:])


def radial_profile(
    positions: Any,
    values: Any,
    centre: Any,
    *,
    bins: Any = 20,
    log: bool = True,
    weights: Any = None,
    box_size: Any = None,
    cylindrical: bool = False,
    axis: int = 2,
) -> Profile:
    """Weighted mean of a field in radial bins.

    Parameters
    ----------
    positions : array-like or Quantity
        Shape (n, 3), length.
    values : array-like or Quantity
        The field, shape (n,) or (n, k).
    centre : array-like or Quantity
        Shape (3,).
    bins : int or array-like or Quantity
        Number of bins (from the innermost to the outermost particle) or edges.
    log : bool
        Log-spaced bins when ``bins`` is a number; geometric bin centres.
    weights : array-like, optional
        Per-particle weights, shape (n,): masses for a mass-weighted profile, volumes
        ``m / rho`` for a volume-weighted one; equal weights when omitted.
    box_size : float or Quantity, optional
        Periodic box side.
    cylindrical : bool
        Bin by distance from the axis through ``centre`` along ``axis``.
    axis : int
        Cylinder axis.

    Returns
    -------
    Profile
        ``values`` is the weighted mean per bin (NaN in empty bins), in the unit of
        ``values``.
    """
    distances = radial_distances(positions, centre, box_size=box_size,
                                 cylindrical=cylindrical, axis=axis)
    r, r_unit = _strip(distances)
    field, field_unit = _strip(values)
    if field.shape[0] != r.shape[0]:
        raise InputError(
            f"values have {field.shape[0]} rows but positions {r.shape[0]}"
        )
    w = np.ones(r.shape[0]) if weights is None else np.asarray(_strip(weights)[0], np.float64)
    if w.shape != r.shape:
        raise InputError(f"weights must have shape {r.shape}, got {w.shape}")
    edges = _edges(bins, r_unit, r, log)
    which = np.searchsorted(edges, r, side="right") - 1
    inside = (which >= 0) & (which < edges.shape[0] - 1)
    n_bins = edges.shape[0] - 1
    which, w_in = which[inside], w[inside]
    flat = field.reshape(field.shape[0], -1)[inside].astype(np.float64)
    total_w = np.bincount(which, weights=w_in, minlength=n_bins)
    sums = np.stack(
        [np.bincount(which, weights=w_in * flat[:, j], minlength=n_bins)
         for j in range(flat.shape[1])], axis=1,
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(total_w[:, None] > 0, sums / total_w[:, None], np.nan)
    mean = mean.reshape((n_bins, *field.shape[1:]))
    counts = np.bincount(which, minlength=n_bins).astype(np.int64)
    centres = _centres(edges, log)
    if r_unit is not None:
        edges, centres = edges * r_unit, centres * r_unit
    if field_unit is not None:
        mean = mean * field_unit
    return Profile(edges, centres, mean, counts)


#: Intervals of the table of the kernel's radial moment; a multiple of 6, so that the
#: kernels' breaks (1/3, 1/2, 2/3) are nodes and every interval is one polynomial piece.
_MOMENT_INTERVALS = 6 * 1024


@cache
def _moment_table(name: str) -> np.ndarray:
    """``G(q_i) = integral_0^q_i w(s) s ds`` (3D-normalised kernel) at ``q_i = i / N``.

    Gauss-Legendre with 8 nodes per interval is exact for the piecewise polynomials of
    every kernel (degree <= 12 in ``s``); (N + 1,) float64, read-only.
    """
    nodes, weights = np.polynomial.legendre.leggauss(8)
    width = 1.0 / _MOMENT_INTERVALS
    s = (np.arange(_MOMENT_INTERVALS)[:, None] + 0.5 * (nodes[None, :] + 1.0)) * width
    pieces = 0.5 * width * ((kernel_values(name, s, 3) * s) @ weights)
    table = np.concatenate([[0.0], np.cumsum(pieces)])
    table.setflags(write=False)
    return table


@njit(cache=True, inline="always")
def _moment(kernel: int, table: np.ndarray, q: float) -> float:
    # Cubic Hermite interpolation of G with its exact derivative G'(q) = w(q) q: the
    # error, h^4 / 384 times the fourth derivative of G, is at rounding level here.
    if q <= 0.0:
        return 0.0
    n = table.shape[0] - 1
    if q >= 1.0:
        return table[n]
    x = q * n
    i = min(int(x), n - 1)
    t = x - i
    h = 1.0 / n
    q0 = i * h
    q1 = q0 + h
    d0 = kernel_w_call(kernel, 3, q0) * q0 * h
    d1 = kernel_w_call(kernel, 3, q1) * q1 * h
    t2 = t * t
    t3 = t2 * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * table[i] + (t3 - 2.0 * t2 + t) * d0
            + (3.0 * t2 - 2.0 * t3) * table[i + 1] + (t3 - t2) * d1)


@njit(cache=True)
def _kernel_mass_inside(kernel: int, moments: np.ndarray, radius: float, d: float, h: float,
                        nodes: np.ndarray, node_weights: np.ndarray) -> float:
    """Fraction of a kernel (number ``kernel``, support h) at distance d inside a sphere.

    ``moments`` is the kernel's :func:`_moment_table`.
    """
    if radius <= 0.0:
        return 0.0
    if radius >= d + h:
        return 1.0
    if d >= radius + h:
        return 0.0
    lo = max(0.0, d - h)
    hi = min(radius, d + h)
    if d < 1e-12 * h:
        # Centred kernel: the enclosed fraction is the kernel's own cumulative mass.
        lo, hi = 0.0, min(radius, h)
    # The integrand has a kink at r = d (|r - d| below): integrate on either side of it.
    cut = min(max(d, lo), hi)
    total = 0.0
    for first, last in ((lo, cut), (cut, hi)):
        half = 0.5 * (last - first)
        if half <= 0.0:
            continue
        mid = 0.5 * (last + first)
        part = 0.0
        for k in range(nodes.shape[0]):
            r = mid + half * nodes[k]
            if d < 1e-12 * h:
                w = kernel_w_call(kernel, 3, r / h)
                part += node_weights[k] * 4.0 * np.pi * r * r * w / h**3
            else:
                a = abs(r - d) / h
                b = min((r + d) / h, 1.0)
                if b > a:
                    inner = _moment(kernel, moments, b) - _moment(kernel, moments, a)
                    part += node_weights[k] * 2.0 * np.pi * r / d * inner / h
        total += part * half
    return total


@njit(cache=True)
def _spread_masses(kernel, moments, distances, hsml, masses, edges, nodes, node_weights, out):
    n_bins = edges.shape[0] - 1
    fractions = np.empty(n_bins + 1)
    for j in range(distances.shape[0]):
        d = distances[j]
        h = hsml[j]
        for b in range(n_bins + 1):
            fractions[b] = _kernel_mass_inside(kernel, moments, edges[b], d, h, nodes,
                                               node_weights)
        # S-normalise kernels wholly inside the binned range; cut the others.
        fully_inside = d + h <= edges[-1] and d - h >= edges[0]
        norm = fractions[n_bins] - fractions[0] if fully_inside else 1.0
        if norm <= 0.0:
            continue
        for b in range(n_bins):
            out[b] += masses[j] * (fractions[b + 1] - fractions[b]) / norm


def density_profile(
    positions: Any,
    masses: Any,
    centre: Any,
    *,
    bins: Any = 20,
    log: bool = True,
    smoothing_lengths: Any = None,
    box_size: Any = None,
    cylindrical: bool = False,
    axis: int = 2,
    height: Any = None,
    kernel: str = "cubic_spline",
) -> Profile:
    """Density in spherical shells (or cylindrical rings) from the mass they hold.

    Parameters
    ----------
    positions, centre, bins, log, box_size, cylindrical, axis :
        As for :func:`radial_profile`.
    masses : float or array-like or Quantity
        Particle masses, scalar or shape (n,).
    smoothing_lengths : array-like or Quantity, optional
        Kernel support radii (spherical profiles only): spread each particle over the
        shells its kernel overlaps, mass-conserving (see the module notes).
    height : float or Quantity, optional
        Cylindrical profiles: the height of the cylinders (volume density); when
        omitted the result is a surface density (mass per ring area).
    kernel : str
        The SPH kernel of ``smoothing_lengths`` (a snapshot's ``species.kernel``; one of
        :data:`sphooc.sph.kernels.KERNEL_NAMES`); default Gadget's cubic spline.

    Returns
    -------
    Profile
        Mass per shell volume (or ring area), mass / length^3 (or / length^2).
    """
    distances = radial_distances(positions, centre, box_size=box_size,
                                 cylindrical=cylindrical, axis=axis)
    r, r_unit = _strip(distances)
    mass_values, mass_unit = _strip(masses)
    mass_values = np.broadcast_to(mass_values.astype(np.float64), r.shape)
    edges = _edges(bins, r_unit, r, log)
    n_bins = edges.shape[0] - 1
    if smoothing_lengths is not None:
        if cylindrical:
            raise InputError("kernel-spread profiles are spherical only")
        h = _length_values(smoothing_lengths, r_unit, "smoothing_lengths")
        if h.shape != r.shape or np.any(~(h > 0)):
            raise InputError("smoothing_lengths must be positive with one per particle")
        index = get_kernel(kernel).index
        nodes, node_weights = np.polynomial.legendre.leggauss(24)
        shell_mass = np.zeros(n_bins)
        moments = _moment_table(kernel)
        mass_values = np.ascontiguousarray(mass_values)
        # In pieces of bounded work, so that a signal acts between two calls; the shells
        # add the particles in the same order as one call would.
        step = max(1, PIECE_SHELL_INTEGRALS // (n_bins + 1))
        for a in range(0, r.shape[0], step):
            b = a + step
            _spread_masses(index, moments, r[a:b], h[a:b], mass_values[a:b], edges, nodes,
                           node_weights, shell_mass)
    else:
        shell_mass = np.histogram(r, bins=edges, weights=mass_values)[0]
    counts = np.histogram(r, bins=edges)[0].astype(np.int64)
    if cylindrical:
        measure = np.pi * np.diff(edges**2)
        if height is not None:
            measure = measure * _length_values(height, r_unit, "height")
    else:
        measure = 4.0 / 3.0 * np.pi * np.diff(edges**3)
    density = shell_mass / measure
    centres = _centres(edges, log)
    if r_unit is not None or mass_unit is not None:
        length = r_unit or u.dimensionless_unscaled
        power = 3 if (not cylindrical or height is not None) else 2
        density = density * (mass_unit or u.dimensionless_unscaled) / length**power
        edges, centres = edges * length, centres * length
    return Profile(edges, centres, density, counts)


def circular_velocity(
    positions: Any,
    masses: Any,
    centre: Any,
    radii: Any,
    *,
    box_size: Any = None,
    gravitational_constant: float | None = None,
) -> Any:
    """Circular velocity ``sqrt(G M(<r) / r)`` at the given radii.

    Parameters
    ----------
    positions, centre, box_size :
        As for :func:`radial_distances`.
    masses : float or array-like or Quantity
        Particle masses.
    radii : array-like or Quantity
        Where to evaluate, shape (k,), > 0.
    gravitational_constant : float, optional
        G in the units of the inputs, for unitless inputs; with Quantities astropy's G
        is used and the result is in km/s.

    Returns
    -------
    numpy.ndarray or Quantity
        Shape (k,).
    """
    distances = radial_distances(positions, centre, box_size=box_size)
    r, r_unit = _strip(distances)
    mass_values, mass_unit = _strip(masses)
    mass_values = np.broadcast_to(mass_values.astype(np.float64), r.shape)
    where = _length_values(radii, r_unit, "radii")
    if where is None or np.any(~(np.atleast_1d(where) > 0)):
        raise InputError("radii must be positive")
    order = np.argsort(r)
    cumulative = np.concatenate([[0.0], np.cumsum(mass_values[order])])
    enclosed = cumulative[np.searchsorted(r[order], np.atleast_1d(where), side="right")]
    if r_unit is not None and mass_unit is not None:
        velocity = np.sqrt(const.G * enclosed * mass_unit / (np.atleast_1d(where) * r_unit))
        return velocity.to(u.km / u.s)
    if gravitational_constant is None:
        raise InputError("gravitational_constant is required for inputs without units")
    return np.sqrt(gravitational_constant * enclosed / np.atleast_1d(where))


def halo_profile(
    halo: Any,
    field: str = "density",
    *,
    species: str = "gas",
    bins: int = 20,
    inner_fraction: float = 0.01,
    weight: str = "mass",
    comoving: bool = False,
    length_unit: str = "kpc",
) -> Profile:
    """Radial profile of a field about a halo selected with ``snap.halo(i)``.

    Parameters
    ----------
    halo : Snapshot
        A ``snap.halo(i)`` selection (its :attr:`~analysis.Snapshot.halo_region` gives
        the centre and radius).
    field : str
        ``"density"`` for the mass density of ``species`` in spherical shells, or a
        field name (``"Temperature"``) for its weighted mean per shell.
    species : str
        Species to profile.
    bins : int
        Log-spaced bins from ``inner_fraction`` of the halo radius to the radius.
    inner_fraction : float
        Inner edge over the halo radius.
    weight : {"mass", "volume", "none"}
        Weighting of mean profiles.
    comoving : bool
        Comoving lengths and densities instead of physical ones (as for fields).
    length_unit : str
        Unit of the radii.

    Returns
    -------
    Profile
        ``edges`` and ``radii`` in ``length_unit``; ``values`` a Quantity (Msun per cubic
        ``length_unit`` for densities, the field's unit for means).

    Raises
    ------
    InputError
        ``halo`` is not a ``snap.halo(i)`` selection, it holds no particles of
        ``species``, or an unknown ``weight``.
    """
    from sphooc.errors import InputError

    region = getattr(halo, "halo_region", None)
    if region is None:
        raise InputError("halo_profile takes a snap.halo(i) selection (it knows its centre)")
    if weight not in ("mass", "volume", "none"):
        raise InputError(f"weight must be 'mass', 'volume' or 'none', got {weight!r}")
    view = halo.view(species)
    if len(view) == 0:
        raise InputError(f"halo {region.index} holds no {species} particles")
    coordinates = view["Coordinates"]
    positions = coordinates.to(length_unit, comoving=comoving)
    centre = coordinates.quantity_of(region.centre[None, :], comoving=comoving)[0]
    radius = coordinates.quantity_of(np.array([region.radius]), comoving=comoving)[0]
    centre, radius = centre.to(length_unit), radius.to(length_unit)
    box = halo.box_size_quantity
    if box is not None and halo.periodic:
        box = coordinates.quantity_of(np.asarray(halo.box_size)[:1], comoving=comoving)[0]
        box = box.to(length_unit)
    else:
        box = None
    edges = radial_bins(inner_fraction * radius, radius, bins)
    masses = view["Masses"].to("Msun")
    if field == "density":
        return density_profile(positions, masses, centre, bins=edges, box_size=box)
    values = view[field].to(comoving=comoving)
    weights = None
    if weight == "mass":
        weights = masses.value
    elif weight == "volume":
        weights = view["Volume"].to(f"{length_unit}3", comoving=comoving).value
    return radial_profile(positions, values, centre, bins=edges, weights=weights, box_size=box)
