"""Power spectra of gridded fields and kinetic power spectra of snapshots (seed VI-4.3).

Convention: for a field f on an ``n^3`` grid of a box of side L (volume V, cell volume
dV), ``f_k = dV * FFT(f)`` approximates the continuous Fourier transform and
``P(k) = <|f_k|^2> / V`` averaged over the modes of a spherical shell in k, so that
``<f^2> = integral d^3k / (2 pi)^3 P(k)``. ``energy = 4 pi k^2 P(k) / (2 pi)^3`` is the
shell-integrated spectrum (``integral energy dk = <f^2>``); a Kolmogorov velocity field
has ``P(k) ~ k^(-11/3)``, ``energy ~ k^(-5/3)``.

Mass-assignment windows (NGP, CIC, TSC; ``p = 1, 2, 3``) are deconvolved by dividing by
``W(k)^2 = prod_i sinc(k_i dx / 2)^(2p)``; a Poisson shot noise is removed with its
aliased form ``(V / N) * C(k)`` (Jing 2005) before the deconvolution.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import astropy.units as u
import numpy as np

from sphooc.analysis._fft_slabs import mode_rows
from sphooc.errors import InputError
from sphooc.mapper.windows import WINDOW_DEGREES
from sphooc.ooc.atomic import atomic_output

__all__ = [
    "WINDOW_FOURIER_ORDERS",
    "PowerSpectrum",
    "kinetic_power_spectrum",
    "power_spectrum",
]

#: Fourier order p of each mass-assignment window, W(k) = sinc(k dx / 2)^p per axis: one
#: more than the degree of its polynomial in :data:`sphooc.mapper.windows.WINDOW_DEGREES`.
WINDOW_FOURIER_ORDERS: dict[str, int] = {
    name: degree + 1 for name, degree in WINDOW_DEGREES.items()
}


@dataclass(frozen=True, slots=True)
class PowerSpectrum:
    """A spherically binned power spectrum.

    Attributes
    ----------
    k : numpy.ndarray or Quantity
        Mean wavenumber of the modes in each bin, shape (n_bins,), 1 / length
        (angular: ``k = 2 pi / wavelength``).
    power : numpy.ndarray or Quantity
        P(k), shape (n_bins,), field unit squared times volume.
    n_modes : numpy.ndarray
        Independent Fourier modes per bin, shape (n_bins,), int64.
    k_low, k_high : numpy.ndarray or Quantity
        Edges of each bin, shape (n_bins,) (bins holding no mode are left out).
    shot_noise : float
        Poisson shot-noise level V / N that was removed (0 when none).
    """

    k: Any
    power: Any
    n_modes: np.ndarray
    k_low: Any
    k_high: Any
    shot_noise: float = 0.0

    @property
    def energy(self) -> Any:
        """Shell-integrated spectrum ``4 pi k^2 P(k) / (2 pi)^3``, shape (n_bins,)."""
        return 4.0 * np.pi * self.k**2 * self.power / (2.0 * np.pi) ** 3

    def write_csv(self, path: Any) -> None:
        """Write ``k, power, energy, n_modes`` columns (with units in the header).

        Written atomically: a failure leaves no partial file, an old file unchanged.
        """
        k_unit = str(getattr(self.k, "unit", ""))
        p_unit = str(getattr(self.power, "unit", ""))
        e_unit = str(getattr(self.energy, "unit", ""))
        table = np.column_stack(
            [np.asarray(getattr(a, "value", a), dtype=np.float64)
             for a in (self.k, self.power, self.energy, self.n_modes)]
        )
        with atomic_output(path) as temporary:
            np.savetxt(
                temporary, table, delimiter=",", fmt=["%.8e", "%.8e", "%.8e", "%d"],
                header=f"k [{k_unit}],power [{p_unit}],energy [{e_unit}],n_modes",
                comments="",
            )


def _strip(value: Any, name: str) -> tuple[np.ndarray, u.UnitBase | None]:
    if isinstance(value, u.Quantity):
        return np.asarray(value.value), value.unit
    return np.asarray(value), None


def _aliased_shot_factor(k_axes: list[np.ndarray], cell: float, order: int) -> np.ndarray:
    """Sum over aliases of W^2 for a Poisson sample (Jing 2005, closed forms)."""
    factor = 1.0
    for k in k_axes:
        s2 = np.sin(0.5 * k * cell) ** 2
        if order == 1:
            term = np.ones_like(s2)
        elif order == 2:
            term = 1.0 - 2.0 / 3.0 * s2
        else:
            term = 1.0 - s2 + 2.0 / 15.0 * s2**2
        factor = factor * term
    return factor


#: Bytes the in-memory spectrum holds per grid cell (the grid, its FFT, the mode
#: powers and wavenumbers) and per particle (positions, smoothing lengths, volumes,
#: velocities and their checked copies), measured at 64^3 to 256^3.
_BYTES_PER_CELL = 40
_BYTES_PER_PARTICLE = 120


def _fits_in_memory(manager: Any, n_particles: int, resolution: int) -> bool:
    """Whether the in-memory spectrum's arrays fit the budget of ``manager``."""
    needed = _BYTES_PER_CELL * int(resolution) ** 3 + _BYTES_PER_PARTICLE * int(n_particles)
    return needed <= int(manager.limit)


def power_spectrum(
    grid: Any,
    box_size: Any,
    *,
    bins: int | np.ndarray | None = None,
    log_bins: bool = False,
    window: str | None = None,
    n_particles: int | None = None,
    contrast: bool = False,
) -> PowerSpectrum:
    """Power spectrum of a periodic cubic grid, in memory or out of core.

    Parameters
    ----------
    grid : numpy.ndarray, Quantity or ooc.ManagedArray
        Field values at cell centres, shape (n, n, n). An ``ooc.ManagedArray`` (a grid
        beyond memory, e.g. from :func:`mapper.grid_chunks`) is transformed by slabs and
        pencils within its manager's budget (see :mod:`analysis._fft_slabs`); the
        spectrum equals the in-memory one to rounding.
    box_size : float or Quantity
        Side of the (periodic) box the grid covers, length.
    bins : int or numpy.ndarray, optional
        Number of k-bins between the fundamental ``2 pi / L`` and the Nyquist
        wavenumber ``pi n / L``, or explicit edges (in 1 / the length unit of
        ``box_size``). Default: one bin per fundamental, ``n // 2`` bins.
    log_bins : bool
        Logarithmically spaced bins (when ``bins`` is a number).
    window : {"ngp", "cic", "tsc"}, optional
        Mass-assignment window to deconvolve.
    n_particles : int, optional
        Number of particles the grid was deposited from: the aliased Poisson shot noise
        of ``n_particles`` is subtracted (meaningful for density contrasts).
    contrast : bool
        Use ``grid / mean - 1`` (the density contrast) instead of ``grid``.

    Returns
    -------
    PowerSpectrum
        k, P(k), modes per bin; Quantities when ``grid`` or ``box_size`` carry units.

    Raises
    ------
    ValueError
        A grid that is not cubic, a non-positive box, an unknown window, or
        ``contrast`` with a zero mean.
    """
    from sphooc import ooc

    managed = isinstance(grid, ooc.ManagedArray)
    if managed:
        values, value_unit, shape = None, None, tuple(grid.shape)
    else:
        values, value_unit = _strip(grid, "grid")
        shape = values.shape
    box_value, box_unit = _strip(box_size, "box_size")
    box = float(box_value)
    if len(shape) != 3 or len(set(shape)) != 1:
        raise InputError(f"grid must be a cubic 3-D array, got shape {shape}")
    if not box > 0:
        raise InputError(f"box_size must be positive, got {box}")
    if values is not None and not np.all(np.isfinite(values)):
        raise InputError("grid contains non-finite values")
    if window is not None and window not in WINDOW_FOURIER_ORDERS:
        raise InputError(f"window must be one of {sorted(WINDOW_FOURIER_ORDERS)}, got {window!r}")
    if n_particles is not None and n_particles <= 0:
        raise InputError(f"n_particles must be positive, got {n_particles}")
    n = shape[0]
    cell = box / n
    volume = box**3
    shells = _Shells(_edges(bins, log_bins, n, box))
    k_full = 2.0 * np.pi * np.fft.fftfreq(n, d=cell)
    k_half = 2.0 * np.pi * np.fft.rfftfreq(n, d=cell)
    shot = 0.0 if n_particles is None else volume / n_particles
    # rfft stores half the modes: the others are complex conjugates, same power.
    weight = np.full(k_half.shape[0], 2.0)
    weight[0] = 1.0
    if n % 2 == 0:
        weight[-1] = 1.0

    def add(modes: np.ndarray, kx: np.ndarray, ky: Any, kz: np.ndarray) -> None:
        power = np.abs(modes * cell**3) ** 2 / volume
        if n_particles is not None:
            order = WINDOW_FOURIER_ORDERS[window] if window is not None else 1
            power -= shot * _aliased_shot_factor([kx, ky, kz], cell, order)
        if window is not None:
            order = WINDOW_FOURIER_ORDERS[window]
            w2 = (np.sinc(kx * cell / (2 * np.pi)) * np.sinc(ky * cell / (2 * np.pi))
                  * np.sinc(kz * cell / (2 * np.pi))) ** (2 * order)
            power /= w2
        k_norm = np.sqrt(kx**2 + ky**2 + kz**2)
        shells.add(k_norm, power, np.broadcast_to(weight, power.shape))

    if not managed:
        field = values.astype(np.float64)
        if contrast:
            mean = field.mean()
            if mean == 0:
                raise InputError("contrast=True needs a grid with a non-zero mean")
            field = field / mean - 1.0
            value_unit = None
        modes = np.fft.rfftn(field)
        del field
        add(modes, k_full[:, None, None], k_full[None, :, None], k_half[None, None, :])
        del modes
    else:
        mean = float(grid.sum()) / n**3 if contrast else 1.0
        if contrast and mean == 0:
            raise InputError("contrast=True needs a grid with a non-zero mean")

        def prepare(plane: np.ndarray) -> np.ndarray:
            if not np.all(np.isfinite(plane)):
                raise InputError("grid contains non-finite values")
            if contrast:
                plane /= mean
                plane -= 1.0
            return plane

        for iy, row in mode_rows(grid, prepare):
            add(row, k_full[:, None], k_full[iy], k_half[None, :])

    k_mean, p_mean, n_modes, low, high = shells.result()
    k_out: Any = k_mean
    p_out: Any = p_mean
    if box_unit is not None or value_unit is not None:
        length = box_unit if box_unit is not None else u.dimensionless_unscaled
        k_out, low, high = k_mean / length, low / length, high / length
        p_out = p_mean * (value_unit or u.dimensionless_unscaled) ** 2 * length**3
    return PowerSpectrum(k_out, p_out, n_modes, low, high, shot)


def _edges(bins: int | np.ndarray | None, log_bins: bool, n: int, box: float) -> np.ndarray:
    """Edges of the k-bins of an n^3 grid of a box of side ``box`` (see power_spectrum)."""
    fundamental = 2.0 * np.pi / box
    nyquist = np.pi * n / box
    if bins is None:
        return fundamental * (np.arange(n // 2 + 1) + 0.5)
    if np.ndim(bins) == 0:
        count = int(bins)
        if count < 1:
            raise InputError(f"bins must be >= 1, got {count}")
        if log_bins:
            return np.geomspace(fundamental * 0.999, nyquist, count + 1)
        return np.linspace(fundamental * 0.5, nyquist, count + 1)
    edges = np.asarray(bins, dtype=np.float64)
    if edges.ndim != 1 or edges.shape[0] < 2 or np.any(np.diff(edges) <= 0):
        raise InputError("bins must be an increasing 1-D array of at least two edges")
    return edges


class _Shells:
    """Weighted sums of modes in spherical shells of k, added chunk by chunk."""

    def __init__(self, edges: np.ndarray) -> None:
        self.edges = edges
        n_bins = edges.shape[0] - 1
        self.counts = np.zeros(n_bins)
        self.sum_k = np.zeros(n_bins)
        self.sum_p = np.zeros(n_bins)

    def add(self, k_norm: np.ndarray, power: np.ndarray, weight: np.ndarray) -> None:
        """Add modes: ``|k|``, P and conjugate weights of the same shape."""
        n_bins = self.counts.shape[0]
        which = np.digitize(k_norm.ravel(), self.edges) - 1
        inside = (which >= 0) & (which < n_bins)
        which = which[inside]
        w = weight.ravel()[inside]
        self.counts += np.bincount(which, weights=w, minlength=n_bins)
        self.sum_k += np.bincount(which, weights=w * k_norm.ravel()[inside], minlength=n_bins)
        self.sum_p += np.bincount(which, weights=w * power.ravel()[inside], minlength=n_bins)

    def result(self) -> tuple[np.ndarray, ...]:
        """Mean k, mean P, modes, low and high edges of the bins holding modes."""
        filled = self.counts > 0
        counts = self.counts[filled]
        # Pairs of conjugate modes count once: the field is real.
        n_modes = np.round(counts / 2.0 + 0.5 * (counts % 2)).astype(np.int64)
        return (self.sum_k[filled] / counts, self.sum_p[filled] / counts, n_modes,
                self.edges[:-1][filled], self.edges[1:][filled])


def kinetic_power_spectrum(
    snapshot: Any,
    resolution: int = 256,
    *,
    method: str = "snsb",
    unity: bool = False,
    species: str = "gas",
    kernel: str | None = None,
    bins: int | np.ndarray | None = None,
    log_bins: bool = False,
    comoving: bool = False,
    progress: Any = None,
) -> PowerSpectrum:
    """Kinetic power spectrum of a snapshot's velocities gridded with a mapper method.

    Each velocity component is gridded as ``sum_j V_j v_j W(x - x_j)`` (the SPH estimate
    of the velocity field, ``V_j = m_j / rho_j``); with ``unity=True`` it is divided by
    the gridded ``sum_j V_j W(x - x_j)``, so that a constant field maps to a constant
    field (Price 2007; the right panel of seed figure VI.7). The spectrum returned is
    the sum over the three components.

    Parameters
    ----------
    snapshot : Snapshot
        A periodic snapshot with Coordinates, Velocities, Masses, Density and
        SmoothingLength for ``species``.
    resolution : int
        Cells per side.
    method : str
        A :func:`mapper.grid` method (``"snsb"``, ``"sph"``, ``"ngp"``, ``"cic"``,
        ``"tsc"``, ...); NGP/CIC/TSC windows are deconvolved.
    unity : bool
        Apply the unity normalisation.
    species : str
        Particle species to use.
    kernel : str, optional
        SPH kernel; the snapshot's when omitted.
    bins, log_bins :
        As for :func:`power_spectrum`.
    comoving : bool
        Comoving wavenumbers and volumes (1/kpc and kpc^3 comoving) instead of physical
        ones; velocities stay physical peculiar velocities.
    progress : bool or ooc.progress.Progress, optional
        Report particles gridded, rate and time left on stderr (see
        :class:`ooc.progress.Progress`); quiet by default.

    Returns
    -------
    PowerSpectrum
        ``k`` in 1/kpc and ``power`` in (km/s)^2 kpc^3 (physical velocities and
        lengths, or comoving lengths with ``comoving=True``); ``energy`` is the
        shell-integrated kinetic spectrum, whose integral is ``<v^2>`` (the sum over the
        three components).
    """
    from sphooc import ooc

    if not getattr(snapshot, "periodic", False) or snapshot.box_size is None:
        raise InputError("the kinetic power spectrum needs a periodic snapshot with a box size")
    view = snapshot.view(species)
    if len(view) == 0:
        raise InputError(f"the snapshot has no {species} particles")

    manager = getattr(snapshot, "manager", None) or ooc.get_manager()
    box_side = float(np.asarray(snapshot.box_size).ravel()[0])
    kernel = kernel or getattr(snapshot, "kernel", None) or "cubic_spline"
    box = ((0.0, box_side),) * 3
    window = method if method in WINDOW_FOURIER_ORDERS else None
    from sphooc.ooc.progress import as_progress

    # Particles gridded, over the three components (and the unity field out of core).
    in_memory = _fits_in_memory(manager, len(view), resolution)
    passes = 3 + (1 if unity and not in_memory else 0)
    reporter, owned = as_progress(progress, total=passes * len(view), desc="power")
    with reporter if owned else contextlib.nullcontext():
        if in_memory:
            components = _components_in_memory(snapshot, view, species, box, resolution,
                                               method, kernel, unity, reporter)
        else:
            components = _components_out_of_core(snapshot, view, species, box, resolution,
                                                 method, kernel, unity, manager, reporter)
        total = None
        spectrum = None
        for component in components:
            spectrum = power_spectrum(component, box_side, bins=bins, log_bins=log_bins,
                                      window=window)
            if isinstance(component, ooc.ManagedArray):
                component.free()
            total = spectrum.power if total is None else total + spectrum.power
    # Physical length per comoving code length, for k and P(k).
    side = view["Coordinates"].quantity_of(np.array([box_side]), comoving=comoving)[0]
    scale = float((side / box_side).to_value(u.kpc))
    return PowerSpectrum(
        spectrum.k / scale / u.kpc, total * scale**3 * (u.km / u.s) ** 2 * u.kpc**3,
        spectrum.n_modes, spectrum.k_low / scale / u.kpc, spectrum.k_high / scale / u.kpc,
        0.0,
    )


def _check_finite(snapshot: Any, species: str, name: str, values: np.ndarray) -> None:
    if not np.all(np.isfinite(values)):
        raise InputError(f"snapshot {getattr(snapshot, 'path', '')}: field {name} of the "
                         f"{species} particles contains NaN or infinite values")


def _components_in_memory(snapshot: Any, view: Any, species: str, box: tuple, resolution: int,
                          method: str, kernel: str, unity: bool,
                          reporter: Any) -> Iterator[np.ndarray]:
    """The three gridded velocity components, with every particle read at once."""
    from sphooc import mapper

    positions = np.asarray(view["Coordinates"], dtype=np.float64)
    hsml = np.asarray(view["SmoothingLength"], dtype=np.float64)
    volume = np.asarray(view["Masses"], dtype=np.float64) / np.asarray(
        view["Density"], dtype=np.float64
    )
    velocities = view["Velocities"].to("km/s").value
    for name, values in (("Coordinates", positions), ("SmoothingLength", hsml),
                         ("Masses / Density", volume), ("Velocities", velocities)):
        _check_finite(snapshot, species, name, values)
    for axis in range(3):
        component = mapper.grid(
            positions, hsml, volume * velocities[:, axis], box=box, shape=resolution,
            method=method, kernel=kernel, periodic=True, normalise=unity,
            volumes=volume if unity else None,
        )
        reporter.update(len(positions))
        yield component


def _components_out_of_core(snapshot: Any, view: Any, species: str, box: tuple,
                            resolution: int, method: str, kernel: str, unity: bool,
                            manager: Any, reporter: Any) -> Iterator[Any]:
    """The three gridded velocity components as managed grids, streaming the particles
    (one pass per component, and one for the unity field)."""
    from sphooc.mapper.gridder import map_chunks
    from sphooc.mapper.target import Target

    target = Target.grid(box, resolution, periodic=True)
    velocities = view["Velocities"]

    def chunks(axis: int | None) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        names = ["Coordinates", "SmoothingLength", "Masses", "Density"]
        if axis is not None:
            names.append("Velocities")
        for chunk in view.iter_chunks(names):
            positions = np.asarray(chunk["Coordinates"], dtype=np.float64)
            hsml = np.asarray(chunk["SmoothingLength"], dtype=np.float64)
            volume = np.asarray(chunk["Masses"], dtype=np.float64) / np.asarray(
                chunk["Density"], dtype=np.float64)
            for name, values in (("Coordinates", positions), ("SmoothingLength", hsml),
                                 ("Masses / Density", volume)):
                _check_finite(snapshot, species, name, values)
            if axis is None:
                yield positions, hsml, volume
                continue
            v = velocities.quantity_of(np.asarray(chunk["Velocities"])[:, axis]).to_value(
                u.km / u.s)
            _check_finite(snapshot, species, "Velocities", v)
            yield positions, hsml, volume * v

    def run(axis: int | None) -> Any:
        return map_chunks(chunks(axis), target, method=method, kernel=kernel, manager=manager,
                          progress=reporter)

    weights = run(None) if unity else None
    try:
        for axis in range(3):
            component = run(axis)
            if weights is not None:
                # As mapper.grid(normalise=True): zero where no particle reaches.
                for (_, _, top), (_, _, bottom) in zip(
                        component.iter_blocks(const=False), weights.iter_blocks(const=True),
                        strict=True):
                    np.divide(top, bottom, out=top, where=bottom > 0.0)
                    top[~(bottom > 0.0)] = 0.0
            yield component
    finally:
        if weights is not None:
            weights.free()
