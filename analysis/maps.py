"""Maps and grids of snapshot fields: the streaming glue between snapshots and mapper.

``project(species, "Density")`` gives the surface density, ``project(species,
"Temperature")`` the mass-weighted mean temperature along the line of sight; ``grid``
does the same on a 3D grid. Particles are streamed chunk by chunk from the snapshot
through :func:`mapper.map_chunks` onto a :class:`mapper.Target`, so neither the
particles nor (for grids) the result need to fit the memory budget.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import astropy.units as u
import numpy as np

from sphooc.analysis._view import (
    check_rotation,
    los_rotation,
    nearest_images,
    rotate_about,
    unwrap_about,
)
from sphooc.errors import InputError, UnknownNameError
from sphooc.mapper.gridder import map_chunks
from sphooc.mapper.slices import slice_plane
from sphooc.mapper.target import Target

__all__ = ["Map", "box_of", "check_mapped_field", "grid", "project", "slice"]

_AXES = {"x": 0, "y": 1, "z": 2, 0: 0, 1: 1, 2: 2}


@dataclass(frozen=True)
class Map:
    """A 2D map or 3D grid of a field, with its geometry and units.

    Attributes
    ----------
    values : astropy.units.Quantity or ooc.ManagedArray
        The map, shape (n_a, n_b) for projections (axes in increasing order) or
        (nx, ny, nz) for grids, physical units; an ``ooc.ManagedArray`` of values in
        ``unit`` when a grid is larger than the memory budget. Read a map the same way
        in both cases through its protocol (that of ``ooc.BlockArray``):
        :meth:`to_numpy`, :meth:`iter_blocks`, :meth:`sum`, :attr:`shape`,
        :attr:`dtype`, :attr:`unit`, :attr:`in_core`.
    field : str
        The field mapped; ``"Density"`` means mass per area (or volume).
    box : numpy.ndarray
        ``[[x0, x1], [y0, y1], [z0, z1]]`` in code units (comoving) of Coordinates.
    axis : int or None
        Line of sight of a projection, None for a 3D grid.
    length_unit : astropy.units.Quantity
        One code length in physical units (for the axes of a figure).
    unit : astropy.units.UnitBase
        Unit of ``values`` (Msun/kpc^2 or Msun/kpc^3 for density, else the field's).
    method, kernel : str
        How the map was made.
    mass_error : float
        Relative difference between the mass on the map and the mass of the particles
        (periodic images, for a region of a periodic box) whose centres lie in the box
        (density maps only, in core and out of core; NaN for other fields).
    rotation : numpy.ndarray or None
        For a rotated view, the 3x3 matrix whose rows are the view's axes in simulation
        coordinates; ``box`` and ``axis`` are then in the view's frame.
    info : dict
        Facts of the source: ``snapshot`` (path), ``redshift``, ``time``,
        ``scale_factor``, ``hubble``, ``cosmological``, ``box_size`` (code units or
        None), ``n_particles``, ``periodic`` (whether the kernels wrapped).
    """

    values: Any
    field: str
    box: np.ndarray
    axis: int | None
    length_unit: u.Quantity
    unit: u.UnitBase
    method: str
    kernel: str
    mass_error: float = float("nan")
    rotation: Any = None
    info: dict[str, Any] = field(default_factory=dict)

    # -- the result protocol (ooc.BlockArray), the same in core and out of core --------
    @property
    def in_core(self) -> bool:
        """Whether ``values`` is an in-memory Quantity (else an ``ooc.ManagedArray``)."""
        return isinstance(self.values, u.Quantity)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the map: (n_a, n_b) or (nx, ny, nz)."""
        return tuple(self.values.shape)

    @property
    def dtype(self) -> np.dtype:
        """Element type of the values (float64)."""
        return np.dtype(self.values.dtype)

    @property
    def block_rows(self) -> int | None:
        """Rows per block of out-of-core values (None in core): zarr chunks tile them."""
        return None if self.in_core else int(self.values.block_rows)

    def to_numpy(self) -> np.ndarray:
        """The values in :attr:`unit` as one numpy array (a copy; it must fit in RAM)."""
        if self.in_core:
            return np.array(self.values.value)
        return self.values.to_numpy()

    def iter_blocks(self, const: bool = True) -> Iterator[tuple[int, int, np.ndarray]]:
        """``(start, stop, rows)`` of the values in :attr:`unit`, block by block.

        One block holding the whole map in core, the slabs along axis 0 out of core;
        each array is valid until the next is asked for (see
        ``ooc.ManagedArray.iter_blocks``). With ``const`` the arrays are read-only.
        """
        if not self.in_core:
            yield from self.values.iter_blocks(const=const)
            return
        rows = self.values.value.view()
        rows.flags.writeable = not const and self.values.value.flags.writeable
        yield 0, rows.shape[0], rows

    def sum(self) -> u.Quantity:
        """Sum of the values over all cells (in :attr:`unit`), block by block."""
        total = sum(float(block.sum()) for _, _, block in self.iter_blocks(const=True))
        return u.Quantity(total, self.unit)

    def free(self) -> None:
        """Release the out-of-core values now (nothing to do in core)."""
        if not self.in_core:
            self.values.free()

    def plot(self, ax: Any = None, **options: Any) -> tuple[Any, Any]:
        """Draw the projection on matplotlib axes (a new figure when omitted).

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Axes to draw on.
        **options
            ``log``, ``vmin``, ``vmax``, ``cmap``, ``title``, ``max_pixels``,
            ``colorbar`` of :func:`analysis.plot.plot_map`.

        Returns
        -------
        image : matplotlib.image.AxesImage
        colorbar : matplotlib.colorbar.Colorbar or None
        """
        from sphooc.analysis.plot import plot_map

        return plot_map(self, ax, **options)

    def _repr_png_(self) -> bytes | None:
        """PNG of the projection for Jupyter (None for 3D grids and out-of-core maps)."""
        if self.axis is None or not hasattr(self.values, "unit"):
            return None
        import io

        from sphooc.analysis.plot import _pyplot

        plt = _pyplot()
        image, _ = self.plot(max_pixels=512)
        buffer = io.BytesIO()
        image.figure.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
        plt.close(image.figure)
        return buffer.getvalue()

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(a0, a1, b0, b1)`` of a projection in physical units of ``length_unit``."""
        if self.axis is None:
            raise InputError("extent is defined for projections only")
        a, b = (i for i in range(3) if i != self.axis)
        scale = self.length_unit.value
        return (
            self.box[a, 0] * scale, self.box[a, 1] * scale,
            self.box[b, 0] * scale, self.box[b, 1] * scale,
        )


def _parse_axis(axis: int | str) -> int:
    try:
        return _AXES[axis]
    except (KeyError, TypeError):
        raise InputError(f"axis must be x, y, z or 0, 1, 2, got {axis!r}") from None


def box_of(species: Any) -> np.ndarray:
    """The region to map by default: the periodic box, else the particles' extent.

    The extent includes each particle's kernel support (where smoothing lengths exist),
    so that no particle's mass spills over the edge of the map.

    Parameters
    ----------
    species : analysis.Species
        Particles to map.

    Returns
    -------
    numpy.ndarray of float64, shape (3, 2)
        ``[[x0, x1], [y0, y1], [z0, z1]]`` in code units of Coordinates.
    """
    if _whole_box(species):
        return np.stack([np.zeros(3), np.asarray(species.box_size, dtype=np.float64)], axis=1)
    return _box_around(species, *_extent(species))


def _whole_box(species: Any) -> bool:
    """Whether the default region is the periodic box (no selection to bound)."""
    return bool(species.periodic and species.box_size is not None and not species.filters)


def _extent(species: Any) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest reach ``r -+ H`` of the particles per axis (inf, -inf: none)."""
    low = np.full(3, np.inf)
    high = np.full(3, -np.inf)
    names = ["Coordinates"] + (["SmoothingLength"] if "SmoothingLength" in species else [])
    for chunk in species.iter_chunks(names):
        positions = chunk["Coordinates"]
        if not len(positions):
            continue
        support = chunk.get("SmoothingLength", np.zeros(len(positions)))[:, None]
        low = np.minimum(low, (positions - support).min(axis=0))
        high = np.maximum(high, (positions + support).max(axis=0))
    return low, high


def _box_around(species: Any, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The region of :func:`box_of` from the particles' extent."""
    if not np.all(np.isfinite(low)):
        raise InputError(f"snapshot {species.path}: no particles of type {species.number} to map")
    # A little margin so that particles on the upper face count (the box is half open).
    margin = 1e-9 * np.maximum(high - low, 1.0)
    return np.stack([low, high + margin], axis=1)


def _region(species: Any, box: Any, center: Any, default: Any = None) -> np.ndarray:
    """The region mapped: ``box`` checked, or ``default()`` (:func:`box_of` the species)."""
    if box is None:
        return box_of(species) if default is None else default()
    region = np.asarray(box, dtype=np.float64)
    if region.shape not in ((3, 2), (6,)):
        raise InputError(f"box must be ((x0, x1), (y0, y1), (z0, z1)), got shape {region.shape}")
    region = region.reshape(3, 2)
    if not np.all(np.isfinite(region)) or np.any(region[:, 1] <= region[:, 0]):
        raise InputError(
            f"box: every upper bound must exceed its lower bound, got {region.tolist()}"
        )
    if center is not None and np.asarray(center).shape != (3,):
        raise InputError(f"center must be a 3-vector, got {center!r}")
    return region


def _header_info(species: Any) -> dict[str, Any]:
    """Header facts a figure or FITS file states about its source."""
    box_size = species.box_size
    cosmology = species.cosmology
    # The run's cosmology as plain numbers (None without one), for FITS keywords.
    parameters = None if cosmology is None else {
        "H0": float(cosmology.H0.to_value("km/(s Mpc)")),
        "Om0": float(cosmology.Om0),
        "Ode0": float(cosmology.Ode0),
        "Ob0": None if cosmology.Ob0 is None else float(cosmology.Ob0),
    }
    return {
        "snapshot": str(species.path),
        "redshift": float(species.redshift),
        "time": float(species.time),
        "scale_factor": float(species.scale_factor),
        "hubble": float(species.hubble),
        "cosmological": bool(species.cosmological),
        "box_size": None if box_size is None else box_size.tolist(),
        "cosmology": parameters,
    }


def _unit_of(species: Any, name: str) -> u.Quantity:
    """Physical value of 1.0 code unit of a field."""
    return species[name].quantity_of(np.ones(1))[0]


def _chunks(
    species: Any, value_field: str | None, inside: list[float] | None = None,
    region: np.ndarray | None = None, periodic: bool = False, view: Any = None,
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Stream ``(positions, H, amounts)``: masses, or masses times ``value_field``.

    ``view(positions)`` gives the positions mapped, ``(images, source)`` as
    :func:`analysis._view.nearest_images` (periodic images, rotations). With ``inside``
    given, also add up (in ``inside[0]``) the mass of the images whose centres lie in
    ``region`` (all of them when ``periodic``), in the same pass.
    """
    names = ["Coordinates", "SmoothingLength", "Masses"]
    if value_field is not None:
        names.append(value_field)
    for chunk in species.iter_chunks(names):
        masses = np.asarray(chunk["Masses"], dtype=np.float64)
        positions = chunk["Coordinates"]
        hsml = chunk["SmoothingLength"]
        amounts = masses if value_field is None else masses * chunk[value_field]
        if view is not None:
            positions, source = view(positions)
            if source is not None:
                masses, hsml, amounts = masses[source], hsml[source], amounts[source]
        if inside is not None:
            keep = np.ones(len(positions), dtype=bool)
            # A periodic map covers the whole box: every particle belongs on it.
            for i in () if periodic else range(3):
                keep &= (positions[:, i] >= region[i, 0]) & (positions[:, i] < region[i, 1])
            inside[0] += float(np.sum(masses[keep]))
        yield positions, hsml, amounts


def _joined(chunks: Iterator[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, ...]:
    """The chunks of :func:`_chunks` as one ``(positions, H, amounts)`` triple."""
    pieces = list(chunks)
    if not pieces:
        return np.empty((0, 3)), np.empty(0), np.empty(0)
    return tuple(np.concatenate([np.asarray(p[i]) for p in pieces]) for i in range(3))


def _rows_for_map(
    view: Any, value_field: str | None, region: np.ndarray, periodic: bool, transformed: bool,
    rotation: np.ndarray | None, center: np.ndarray | None,
) -> tuple[Any, ...]:
    """What a Dask worker maps of its rows: the in-process chunks, joined.

    Returns ``(positions, H, masses[, masses * value_field], mass_inside)``, the same
    particles and images that :func:`_mapped` streams in this process.
    """
    transform = _view_of(view, region, rotation, center)[0] if transformed else None
    inside = [0.0]
    positions, hsml, masses = _joined(_chunks(view, None, inside, region, periodic, transform))
    if value_field is None:
        return positions, hsml, masses, inside[0]
    weighted = _joined(_chunks(view, value_field, view=transform))[2]
    return positions, hsml, masses, weighted, inside[0]


def _scan_rows(view: Any, extent: bool) -> tuple[int, np.ndarray, np.ndarray]:
    """A Dask worker's count of its selected rows and (with ``extent``) their extent."""
    low, high = _extent(view) if extent else (np.full(3, np.inf), np.full(3, -np.inf))
    return len(view), low, high


def _view_of(
    species: Any, region: np.ndarray, rotation: np.ndarray | None, center: np.ndarray | None,
) -> tuple[Any, bool]:
    """The per-chunk position transform of a map of ``region``, and whether it wraps.

    Periodic snapshots: a region exactly one box wide on every axis (and not rotated)
    is mapped periodically (kernels wrap across it); any other region takes the images
    of :func:`analysis._view.nearest_images`. A rotated view unwraps the particles
    about its centre first, then turns them.
    """
    box_size = species.box_size if species.periodic else None
    widths = region[:, 1] - region[:, 0]
    if rotation is not None:
        centre = region.mean(axis=1) if center is None else center

        def rotated(positions: np.ndarray) -> tuple[np.ndarray, None]:
            if box_size is not None:
                positions = unwrap_about(positions, centre, box_size)
            return rotate_about(positions, rotation, centre), None

        return rotated, False
    if box_size is None:
        return None, False
    if np.allclose(widths, box_size, rtol=1e-12, atol=0.0):
        return None, True
    return (lambda positions: nearest_images(positions, region, box_size)), False


def check_mapped_field(species: Any, field_name: str) -> None:
    """Check, before any particle is read, that ``field_name`` can be mapped.

    Parameters
    ----------
    species : analysis.Species
        The particles.
    field_name : str
        ``"Density"`` or a scalar field of ``species``.

    Raises
    ------
    sphooc.errors.UnknownNameError
        When the field does not exist (an expression given for a field name included),
        naming the file and the fields there are.
    sphooc.errors.InputError
        When the field is not scalar (a vector such as Velocities).
    """
    if field_name == "Density":
        return
    if not isinstance(field_name, str) or field_name not in species:
        species._spec(str(field_name))  # raises the error naming file and fields
    field_shape = tuple(species[field_name].shape)
    if len(field_shape) != 1:
        raise InputError(
            f"snapshot {species.path}: field {field_name!r} of particle type "
            f"{species.number} has shape {field_shape}; only a scalar field (one value "
            "per particle) can be mapped"
        )


def _mapped(
    species: Any,
    field_name: str,
    *,
    axis: int | None,
    resolution: int | tuple[int, ...],
    box: Any,
    method: str,
    kernel: str | None,
    manager: Any,
    progress: Any,
    rotation: np.ndarray | None = None,
    center: Any = None,
    client: Any = None,
    levels: int | str = "auto",
    tolerance: float = 1e-3,
) -> Map:
    # On Dask the workers count a selection (below); here it is counted in place.
    n_particles = None if client is not None else len(species)
    if n_particles == 0:
        raise InputError(f"snapshot {species.path}: no particles of type {species.number} to map")
    for name in ("Coordinates", "SmoothingLength", "Masses"):
        if name not in species:
            advice = ("estimate smoothing lengths with analysis.sph first"
                      if name == "SmoothingLength" else "the file gives no such field")
            raise UnknownNameError(
                f"snapshot {species.path}: particle type {species.number} has no {name!r}, "
                f"which mapping needs ({advice})"
            )
    check_mapped_field(species, field_name)
    default_region = None
    if client is not None:
        from sphooc.analysis import _dask_snapshot

        names = ["Coordinates", "SmoothingLength", "Masses"]
        plan = _dask_snapshot.plan_rows(
            species, names if field_name == "Density" else [*names, field_name])
        n_particles, default_region = _scan_on_dask(client, plan, species, box)
    region = _region(species, box, center, default_region)
    if center is not None:
        center = np.asarray(center, dtype=np.float64)
    if box is None and rotation is None:
        # The default region holds every particle as it is (the periodic box, or the
        # selection's extent with its kernel support): no images to take.
        view = None
        periodic = bool(species.periodic and not species.filters)
    else:
        view, periodic = _view_of(species, region, rotation, center)
    kernel_name = kernel or species.kernel or "cubic_spline"
    target = Target(region, resolution, axis, periodic)
    ndim = target.ndim
    if manager is None:
        manager = species.manager  # the snapshot's budget, else (None) the default

    is_density = field_name == "Density"
    # One pass for a density, two (mass, then mass times the field) for other fields;
    # on Dask the workers deposit (no report here).
    reporter, owned = _reporter(None if client is not None else progress,
                                (n_particles or 0) * (1 if is_density else 2),
                                "project" if axis is not None else "grid", ndim, kernel_name)

    def run(chunks: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Any:
        return map_chunks(chunks, target, method=method, kernel=kernel_name, manager=manager,
                          progress=reporter, levels=levels, tolerance=tolerance)
    length = _unit_of(species, "Coordinates")
    mass = _unit_of(species, "Masses")
    per_cell = length ** ndim
    if not is_density and field_name not in species:
        # Before any work: raises the KeyError naming the file and field.
        species[field_name]
    mass_in_region = [0.0]
    with reporter if owned else contextlib.nullcontext():
        if client is None:
            total = run(_chunks(species, None, mass_in_region, region, periodic, view))
            weighted = None if is_density else run(_chunks(species, field_name, view=view))
        else:
            # The same chunks, read and deposited by the workers, each its own rows.
            rows = partial(_rows_for_map, value_field=None if is_density else field_name,
                           region=region, periodic=periodic, transformed=view is not None,
                           rotation=rotation, center=center)
            maps, (mass_in_region[0],) = _dask_snapshot.map_rows(
                client, plan, rows, target, method=method, kernel=kernel_name,
                amounts=["Masses"] if is_density else ["Masses", f"Masses * {field_name}"],
                n_values=1, manager=manager, levels=levels, tolerance=tolerance)
            total, weighted = maps[0], None if is_density else maps[1]
    if is_density:
        code_unit = (mass / per_cell).decompose()
        values = total
    else:
        code_unit = _unit_of(species, field_name)
        values = _ratio(weighted, total)
    mass_error = float("nan")
    if is_density:
        # In core or out of core alike: the grid's sum, block by block.
        inside = mass_in_region[0]
        mapped = float(values.sum() * target.cell_size)
        mass_error = (mapped - inside) / inside if inside > 0 else float("nan")
    unit = _display_unit(field_name, code_unit, ndim)
    factor = float(code_unit.to_value(unit))
    if values.n_blocks == 1:
        # The grid fitted the budget (the gridder kept it as one block): its buffer
        # leaves the manager as it is, so the map is never held twice.
        grid_values = values.take()
        grid_values *= factor  # in place: no second copy of a large map
        values = u.Quantity(grid_values, unit, copy=False)
    else:
        # Out of core: convert slab by slab, in place.
        for _, _, block in values.iter_blocks(const=False):
            block *= factor
    return Map(values=values, field=field_name, box=region, axis=axis,
               length_unit=length.to(u.kpc), unit=unit, method=method,
               kernel=kernel_name, mass_error=mass_error, rotation=rotation,
               info={"n_particles": n_particles, "periodic": periodic,
                     **_header_info(species)})


def _scan_on_dask(client: Any, plan: Any, species: Any, box: Any) -> tuple[int, Any]:
    """Count a selection, and find its default region, on the workers.

    Returns the particle count and, where the region comes from the particles'
    extent, a function giving it (else None). Raises as :func:`_mapped` does when
    nothing is selected. Nothing is read for a whole particle type in a given box.
    """
    from sphooc.analysis import _dask_snapshot

    extent = box is None and not _whole_box(species)
    if not species.filters and not extent:
        return plan.count, None
    scans = _dask_snapshot.run_rows(client, plan, partial(_scan_rows, extent=extent))
    count = sum(int(n) for n, _, _ in scans)
    if count == 0:
        raise InputError(f"snapshot {species.path}: no particles of type {species.number} to map")
    if not extent:
        return count, None
    low = np.min([low for _, low, _ in scans], axis=0)
    high = np.max([high for _, _, high in scans], axis=0)
    return count, lambda: _box_around(species, low, high)


def _reporter(progress: Any, total: int, desc: str, ndim: int,
              kernel: str) -> tuple[Any, bool]:
    """The progress reporter of a map (counting particles over every pass), and
    whether it is made here (and closed here)."""
    from sphooc.mapper.jit_cache import deposit_kernels_cached
    from sphooc.ooc.progress import as_progress

    reporter, owned = as_progress(progress, total=total, desc=desc)
    if owned and reporter.enabled and not deposit_kernels_cached(ndim, kernel):
        reporter.note(f"{desc}: compiling the binning kernels for this machine (once: "
                      "later runs load them from numba's cache)")
    return reporter, owned


def _ratio(numerator: Any, denominator: Any) -> Any:
    # Gridder results (in core or not): divide block by block in place.
    for (start, stop, top), (_, _, bottom) in zip(
        numerator.iter_blocks(const=False), denominator.iter_blocks(const=True), strict=True
    ):
        np.divide(top, bottom, out=top, where=bottom > 0)
        top[bottom <= 0] = 0.0
        del start, stop
    denominator.free()
    return numerator


def _display_unit(field_name: str, code_unit: u.Quantity, ndim: int) -> u.UnitBase:
    if field_name == "Density":
        return u.Msun / u.kpc**ndim
    from sphooc.analysis.plot import natural_unit

    return natural_unit(code_unit.unit)


def project(
    species: Any,
    field: str = "Density",
    *,
    axis: int | str = "z",
    resolution: int | tuple[int, int] = 512,
    box: Any = None,
    method: str = "snsb",
    kernel: str | None = None,
    manager: Any = None,
    progress: Any = None,
    rotation: Any = None,
    los: Any = None,
    up: Any = None,
    center: Any = None,
    client: Any = None,
    levels: int | str = "auto",
    tolerance: float = 1e-3,
) -> Map:
    """Project a field of one particle type along an axis, streaming the particles.

    Parameters
    ----------
    species : analysis.Species
        The particles (a species view or a selection of one), e.g. ``snap.gas``.
    field : str
        ``"Density"`` for the surface density (mass per area), any other field for
        its mass-weighted mean along the line of sight.
    axis : {"x", "y", "z", 0, 1, 2}
        Line of sight.
    resolution : int or (int, int)
        Pixels along the two remaining axes.
    box : array_like, optional
        ``((x0, x1), (y0, y1), (z0, z1))`` in code units of Coordinates (in the view's
        frame when rotated); the periodic box (or the particles' extent) when omitted.
        Particles count when their centre lies inside the box's extent along ``axis``.
        In a periodic snapshot a box may cross or lie beyond the box edges: each
        particle is mapped from its periodic image nearest the box (every image whose
        centre lies in it, along an axis where the box is wider than the period).
    method : str
        ``"snsb"`` (mass-conserving), ``"sph"``, ``"broadened"``, ``"ngp"``, ``"cic"``
        or ``"tsc"``.
    kernel : str, optional
        SPH kernel; the snapshot's (cubic spline for Gadget) when omitted.
    manager : ooc.MemoryManager, optional
        Memory budget for the streaming; when omitted, the snapshot's (``load(...,
        manager=m)``), else the process default.
    progress : bool or ooc.progress.Progress, optional
        Report particles done, rate and time left on stderr (a bar on a terminal,
        else a line every 15 s, ``$SPHOOC_PROGRESS_INTERVAL``); quiet by default.
    rotation : array_like, optional
        3x3 orthonormal matrix whose rows are the view's axes in simulation
        coordinates: positions become ``R (r - center) + center`` before the
        projection along ``axis`` of the view (periodic snapshots are unwrapped about
        ``center`` first). Mass stays exact per particle.
    los : array_like, optional
        Line of sight ``(x, y, z)`` instead of ``rotation`` (``axis`` must then be z):
        the view of :func:`analysis._view.los_rotation`, whose vertical axis is ``up``
        (default the simulation's z axis, or y when looking within 1 degree of z) and
        horizontal axis ``up x los``.
    up : array_like, optional
        The direction that points up on a ``los`` map.
    center : array_like, optional
        Centre of the rotation, code units (default: the box's centre).
    client : distributed.Client or str, optional
        Make the map on a Dask cluster: a client, or a scheduler address
        (``"tcp://host:8786"``, connected to for this call). Each worker reads its own
        row ranges of the snapshot file(s), applies the selection and deposits them;
        only partial maps travel. The result equals the in-process one to rounding
        (no progress bar is shown there).
        Selections by region, field expression or catalogue rows work; fields made in
        this process (SPH estimates) and custom filters are refused with an
        :class:`sphooc.errors.InputError`.
    levels : int or "auto"
        Grid levels of the kernel methods (see :func:`mapper.grid`): ``1`` is the
        exact single-level map, ``"auto"`` deposits large kernels on coarser levels
        (bounded cost per particle, exact mass).
    tolerance : float
        Target relative L1 difference from the single-level map (default 1e-3).

    Returns
    -------
    Map
        ``values`` in Msun/kpc^2 (density) or the field's physical unit, indexed
        ``[a, b]`` over the two remaining axes in increasing order (of the view's axes
        when rotated).

    Raises
    ------
    TimeoutError
        When no Dask scheduler answers at the ``client`` address (dask's
        ``distributed.comm.timeouts.connect``), naming the address.
    """
    from sphooc.analysis._dask_snapshot import connected

    rotation = _rotation_of(rotation, los, up, axis)
    with connected(client) as live:
        return _mapped(species, field, axis=_parse_axis(axis), resolution=resolution,
                       box=box, method=method, kernel=kernel, manager=manager,
                       progress=progress, rotation=rotation, center=center, client=live,
                       levels=levels, tolerance=tolerance)


def _rotation_of(rotation: Any, los: Any, up: Any, axis: Any) -> np.ndarray | None:
    """The view's rotation from ``rotation=`` or ``los=`` (one at most), checked."""
    if los is not None:
        if rotation is not None:
            raise InputError("give rotation or los, not both")
        if _parse_axis(axis) != 2:
            raise InputError("with los=, the line of sight is the view's z axis: leave axis='z'")
        return los_rotation(los, up)
    if up is not None:
        raise InputError("up= orients a los= view; give los too")
    return None if rotation is None else check_rotation(rotation)


def grid(
    species: Any,
    field: str = "Density",
    *,
    resolution: int | tuple[int, int, int] = 128,
    box: Any = None,
    method: str = "snsb",
    kernel: str | None = None,
    manager: Any = None,
    progress: Any = None,
    client: Any = None,
    levels: int | str = "auto",
    tolerance: float = 1e-3,
) -> Map:
    """Grid a field of one particle type in 3D, streaming the particles.

    Parameters
    ----------
    species : analysis.Species
        The particles, e.g. ``snap.gas``.
    field : str
        ``"Density"`` for mass per volume, any other field for its mass-weighted mean.
    resolution : int or (int, int, int)
        Cells per axis.
    box, method, kernel, manager, progress, client, levels, tolerance
        As for :func:`project` (on Dask, a grid larger than the budget is gathered
        slab by slab).

    Returns
    -------
    Map
        ``values`` in Msun/kpc^3 (density) or the field's unit, indexed ``[ix, iy, iz]``;
        an ``ooc.ManagedArray`` (values in ``Map.unit``) when the grid does not fit
        the memory budget.
    """
    from sphooc.analysis._dask_snapshot import connected

    with connected(client) as live:
        return _mapped(species, field, axis=None, resolution=resolution, box=box,
                       method=method, kernel=kernel, manager=manager, progress=progress,
                       client=live, levels=levels, tolerance=tolerance)


def slice(
    species: Any,
    field: str = "Density",
    *,
    axis: int | str = "z",
    position: float | None = None,
    resolution: int | tuple[int, int] = 512,
    box: Any = None,
    rotation: Any = None,
    los: Any = None,
    up: Any = None,
    center: Any = None,
    kernel: str | None = None,
    manager: Any = None,
) -> Any:
    """SPH-interpolated values of a field on a plane through the particles.

    Parameters
    ----------
    species : analysis.Species
        Particles with ``Coordinates``, ``SmoothingLength``, ``Masses`` (and
        ``Density`` for fields other than Density), e.g. ``snap.gas``.
    field : str
        ``"Density"`` for the SPH density ``sum_j m_j W``; any other field ``f`` for
        ``sum_j m_j f_j / rho_j W``.
    axis : {"x", "y", "z", 0, 1, 2}
        Normal of the plane (of the view's frame when rotated).
    position : float, optional
        Coordinate of the plane along ``axis``, code units (default: the box's centre).
    resolution : int or (int, int)
        Pixels along the two other axes, in increasing order.
    box : array_like, optional
        ``((x0, x1), (y0, y1), (z0, z1))`` in code units; the in-plane extent is taken
        from it (the periodic box, or the particles' extent, when omitted). In a
        periodic snapshot it may cross the box edges (periodic images as for
        :func:`analysis.maps.project`).
    rotation, los, up, center
        A rotated view, as for :func:`analysis.maps.project`.
    kernel : str, optional
        SPH kernel; the snapshot's when omitted.
    manager : ooc.MemoryManager, optional
        Budget the image must fit (the process default when omitted).

    Returns
    -------
    analysis.maps.Map
        ``values`` in Msun/kpc^3 (density) or the field's natural unit, indexed
        ``[a, b]``; ``info["slice"]`` holds ``position``.
    """
    from sphooc import ooc
    from sphooc.analysis.plot import natural_unit

    normal = _parse_axis(axis)
    matrix = _rotation_of(rotation, los, up, axis)
    if len(species) == 0:
        raise InputError(f"snapshot {species.path}: no particles of type {species.number}")
    needed = ["Coordinates", "SmoothingLength", "Masses"]
    if field != "Density":
        needed += ["Density", field]
    for name in needed:
        if name not in species:
            raise UnknownNameError(
                f"snapshot {species.path}: particle type {species.number} has no {name!r}, "
                "which a slice needs"
            )
    region = _region(species, box, center)
    centre = region.mean(axis=1) if center is None else np.asarray(center, dtype=np.float64)
    plane = float(region[normal].mean() if position is None else position)
    if not np.isfinite(plane):
        raise InputError(f"position must be finite, got {position!r}")
    a, b = (i for i in range(3) if i != normal)
    shape = (resolution,) * 2 if np.isscalar(resolution) else tuple(resolution)
    if len(shape) != 2 or min(shape) < 1:
        raise InputError(f"resolution must be one or two positive ints, got {resolution!r}")
    budget = int((manager if manager is not None else ooc.get_manager()).limit)
    if 8 * shape[0] * shape[1] > budget:
        raise InputError(
            f"resolution {shape}: the slice image ({8 * shape[0] * shape[1] / 2**20:.0f} MiB) "
            f"does not fit the memory budget ({budget / 2**20:.0f} MiB)"
        )
    box_size = species.box_size if species.periodic else None
    # A plane one box wide on both axes wraps; the default extent of a selection holds
    # its particles as they are; any other region of a periodic box takes images.
    whole_plane = matrix is None and box_size is not None and bool(
        np.allclose(region[[a, b], 1] - region[[a, b], 0], box_size[[a, b]], rtol=1e-12,
                    atol=0.0))
    images = matrix is None and box_size is not None and not whole_plane and box is not None
    image = np.zeros(shape)
    names = ["Coordinates", "SmoothingLength", "Masses"]
    if field != "Density":
        names += ["Density", field]
    for chunk in species.iter_chunks(names):
        positions = np.asarray(chunk["Coordinates"], dtype=np.float64)
        hsml = np.asarray(chunk["SmoothingLength"], dtype=np.float64)
        weights = np.asarray(chunk["Masses"], dtype=np.float64)
        if field != "Density":
            weights = weights * chunk[field] / chunk["Density"]
        if matrix is not None:
            if box_size is not None:
                positions = unwrap_about(positions, centre, box_size)
            positions = rotate_about(positions, matrix, centre)
        elif images:
            positions, source = nearest_images(positions, _thin(region, normal, plane),
                                               box_size)
            if source is not None:
                hsml, weights = hsml[source], weights[source]
        slice_plane(positions, hsml, weights, box=region[[a, b]], shape=shape, axis=normal,
                    position=plane, kernel=kernel or species.kernel or "cubic_spline",
                    periodic=whole_plane,
                    period=None if box_size is None else float(box_size[normal]), out=image)
    length = _unit_of(species, "Coordinates")
    mass = _unit_of(species, "Masses")
    if field == "Density":
        code_unit = mass / length**3
        unit = u.Msun / u.kpc**3
    else:
        code_unit = _unit_of(species, field) * (mass / (_unit_of(species, "Density")
                                                        * length**3)).decompose()
        unit = natural_unit(code_unit.unit)
    factor = float(code_unit.to_value(unit))
    return Map(values=u.Quantity(image * factor, unit, copy=False), field=field, box=region,
               axis=normal, length_unit=length.to(u.kpc), unit=unit, method="slice",
               kernel=kernel or species.kernel or "cubic_spline", rotation=matrix,
               info={"n_particles": len(species), "periodic": whole_plane, "slice": plane,
                     **_header_info(species)})


def _thin(region: np.ndarray, normal: int, plane: float) -> np.ndarray:
    """The region whose nearest images a slice takes: the plane itself along the normal."""
    thin = region.copy()
    thin[normal] = (plane, plane)
    return thin
