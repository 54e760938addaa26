"""Selecting halos from a snapshot: by catalogue offsets, or a sphere about a centre.

Lengths here are in the snapshot's code units (comoving, length / h, as Gadget stores
them, and as the catalogue columns of the same run are); Quantities are converted.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import astropy.units as u
import numpy as np

from sphooc.analysis.filters import Filter
from sphooc.analysis.regions import Sphere
from sphooc.errors import BadIndexError, InputError, UnknownNameError

__all__ = [
    "HaloRegion",
    "HaloSphere",
    "RowFilter",
    "group_particles",
    "halo_region",
    "select_halo",
    "shrinking_sphere_centre",
    "spherical_overdensity",
]

_SO_NAME = re.compile(r"^Group_R_(Crit|Mean)(\d+)$")


class RowFilter(Filter):
    """Keeps given stored rows per particle type (ranges or index arrays); no data read.

    Parameters
    ----------
    rows : dict of int to slice or numpy.ndarray
        Rows of the stored arrays to keep, per type; other types keep nothing.
    """

    def __init__(self, rows: dict[int, slice | np.ndarray]):
        self.rows = rows

    def applies_to(self, view: Any) -> bool:
        return getattr(view, "number", None) in self.rows

    def mask(self, view: Any) -> np.ndarray:
        keep = self.rows[view.number]
        stored = view.rows
        if isinstance(keep, slice):
            if stored is None:
                mask = np.zeros(len(view), dtype=bool)
                mask[keep] = True
                return mask
            return (stored >= keep.start) & (stored < keep.stop)
        keep = np.asarray(keep, dtype=np.int64)
        if stored is None:
            mask = np.zeros(len(view), dtype=bool)
            mask[keep] = True
            return mask
        return np.isin(stored, keep)

    def field_names(self, view: Any) -> list[str]:
        return []

    def on_rows(self, start: int, stop: int, data: Any) -> RowFilter:
        # The kept rows that fall in start:stop, counted from start.
        shifted: dict[int, slice | np.ndarray] = {}
        for number, keep in self.rows.items():
            if isinstance(keep, slice):
                lo = min(max(keep.start - start, 0), stop - start)
                hi = min(max(keep.stop - start, lo), stop - start)
                shifted[number] = slice(lo, hi)
            else:
                keep = np.asarray(keep, dtype=np.int64)
                shifted[number] = keep[(keep >= start) & (keep < stop)] - start
        return RowFilter(shifted)

    def __repr__(self) -> str:
        return f"RowFilter({self.rows!r})"


@dataclass(frozen=True, slots=True)
class HaloRegion:
    """The sphere a halo selection uses.

    Attributes
    ----------
    index : int
        Group number in the catalogue.
    centre : numpy.ndarray
        Shape (3,), code units (comoving).
    radius : float
        Code units (comoving).
    mass : float or None
        Mass inside the radius where known (spherical-overdensity masses), code units.
    length_unit, mass_unit : FieldUnit or None
        Units of the snapshot's Coordinates and Masses (None for plain numbers).
    scale_factor, hubble : float
        Of the snapshot, for :meth:`quantity`.
    """

    index: int
    centre: np.ndarray
    radius: float
    mass: float | None = None
    length_unit: Any = None
    mass_unit: Any = None
    scale_factor: float = 1.0
    hubble: float = 1.0

    def sphere(self) -> HaloSphere:
        """The selection region (a :class:`HaloSphere` carrying this region)."""
        return HaloSphere(self)

    def quantity(self, name: str, unit: Any = None, *, comoving: bool = False) -> u.Quantity:
        """``centre``, ``radius`` or ``mass`` as an astropy Quantity, physical by default.

        Parameters
        ----------
        name : {"centre", "radius", "mass"}
            Which value.
        unit : str or astropy unit, optional
            Target unit (``"kpc"``, ``"Msun"``); the code unit in cgs when omitted.
        comoving : bool
            Leave the scale factor out, as for snapshot fields.

        Returns
        -------
        astropy.units.Quantity
            Shape (3,) for the centre, scalar otherwise.

        Raises
        ------
        InputError
            When the region has no units, or no mass.
        """
        from sphooc.analysis.units import to_quantity

        if name not in ("centre", "radius", "mass"):
            raise UnknownNameError(f"a halo region has centre, radius and mass, not {name!r}")
        field_unit = self.mass_unit if name == "mass" else self.length_unit
        value = getattr(self, name)
        if field_unit is None or value is None:
            raise InputError(f"halo {self.index}: no {name} with units in this region")
        return to_quantity(np.asarray(value, dtype=np.float64), field_unit, self.scale_factor,
                           self.hubble, unit, comoving)


class HaloSphere(Sphere):
    """The sphere of a halo: a :class:`Sphere` that keeps its :class:`HaloRegion`.

    ``snap.halo(i).halo_region`` finds it again among a selection's filters.

    Parameters
    ----------
    region : HaloRegion
        The halo's centre and radius (code units) and their units.
    """

    def __init__(self, region: HaloRegion):
        super().__init__(region.centre, region.radius)
        self.region = region

    def __repr__(self) -> str:
        return (f"HaloSphere(halo {self.region.index}, centre={self.centre!r}, "
                f"radius={self.radius!r})")


def _catalogue_of(snapshot: Any, catalogue: Any) -> Any:
    catalogue = catalogue if catalogue is not None else getattr(snapshot, "catalogue", None)
    if catalogue is None:
        raise InputError(
            f"snapshot {snapshot.path} has no halo catalogue: load it with "
            "sphooc.load(path, catalogue=...) or pass catalogue="
        )
    return catalogue


def _is_fof(catalogue: Any) -> bool:
    return hasattr(catalogue, "group_ids")


def _check_match(snapshot: Any, catalogue: Any, species: str) -> None:
    if _is_fof(catalogue):
        view = snapshot.view(species)
        if len(catalogue.group_ids) != len(view):
            raise InputError(
                f"the FoF catalogue has {len(catalogue.group_ids)} particles but snapshot "
                f"{snapshot.path} has {len(view)} {species} particles: not the matching "
                "snapshot"
            )
        box = snapshot.box_size
        if catalogue.box_size and box is not None and not np.isclose(
            catalogue.box_size, float(box[0]), rtol=1e-6
        ):
            raise InputError(
                f"the FoF catalogue has box size {catalogue.box_size:g} but snapshot "
                f"{snapshot.path} has {float(box[0]):g}"
            )
        return
    box = snapshot.box_size
    if getattr(catalogue, "format", "gadget-hdf5") not in _SNAPSHOT_UNITS:
        _check_box_in_units(snapshot, catalogue, species)
        return
    counts = {t: snapshot.data.types[t].count for t in snapshot.data.types}
    catalogue.check_snapshot(counts, None if box is None else float(box[0]))


def _check_box_in_units(snapshot: Any, catalogue: Any, species: str) -> None:
    """Compare the boxes of a snapshot and a catalogue in its own length unit."""
    centre = getattr(catalogue, "default_centre", None)
    if not catalogue.box_size or snapshot.box_size is None or centre not in catalogue.groups:
        return
    from sphooc.analysis.units import to_quantity

    hubble = catalogue.hubble if catalogue.hubble is not None else snapshot.hubble
    side = to_quantity(np.array([catalogue.box_size]), catalogue.groups[centre].field_unit,
                       catalogue.scale_factor, hubble)
    code = float(_code_values(snapshot, side, species)[0])
    if not np.isclose(code, float(snapshot.box_size[0]), rtol=1e-4):
        raise InputError(
            f"catalogue {catalogue.path} has a box of {side[0]:.6g} but snapshot "
            f"{snapshot.path} one of {float(snapshot.box_size[0]):g} code units "
            f"({code:g} in the catalogue's): not the matching snapshot"
        )


def _n_groups(catalogue: Any) -> int:
    return len(catalogue) if _is_fof(catalogue) else catalogue.n_groups


def _check_index(catalogue: Any, index: Any) -> int:
    n = _n_groups(catalogue)
    if not isinstance(index, (int, np.integer)) or not 0 <= int(index) < n:
        raise BadIndexError(f"halo index {index!r} out of range: the catalogue has {n} groups")
    return int(index)


def group_particles(
    snapshot: Any, index: int, *, catalogue: Any = None, species: str = "dm",
    subhalo: bool = False,
) -> Any:
    """A group's member particles, by catalogue offsets (no scan of the snapshot).

    Parameters
    ----------
    snapshot : Snapshot
        The snapshot the catalogue was made from.
    index : int
        Group (or subhalo) number.
    catalogue : GroupCatalogue or FoFCatalogue, optional
        Default ``snapshot.catalogue``. A Gadget-4 / Arepo catalogue selects rows
        ``GroupOffsetType .. + GroupLenType`` of every type (snapshots written with their
        catalogue store particles group by group); a FoF catalogue selects its members
        of ``species``.
    species : str
        The species a FoF catalogue was made from.
    subhalo : bool
        ``index`` is a Subfind subhalo.

    Returns
    -------
    Snapshot
        A lazy view of the members.
    """
    catalogue = _catalogue_of(snapshot, catalogue)
    _check_match(snapshot, catalogue, species)
    if _is_fof(catalogue):
        index = _check_index(catalogue, index)
        number = snapshot.view(species).number
        return snapshot.select(RowFilter({number: catalogue.members(index)}))
    if getattr(catalogue, "format", "gadget-hdf5") not in _SNAPSHOT_UNITS:
        raise InputError(
            f"catalogue {catalogue.path} ({catalogue.format}) gives no particle offsets into "
            "the snapshot: select a halo by its sphere with snap.halo(i)"
        )
    if not subhalo:
        _check_index(catalogue, index)
    particles = getattr(catalogue, "particles", None)
    if not subhalo and particles is not None and "GroupNumber" in particles:
        return snapshot.select(RowFilter(_rows_by_group_number(snapshot, catalogue, index)))
    rows = {
        t: catalogue.particle_range(index, t, subhalo=subhalo) for t in snapshot.types
    }
    return snapshot.select(RowFilter(rows))


def _rows_by_group_number(snapshot: Any, catalogue: Any, index: int) -> dict[int, np.ndarray]:
    """Members of a group of a catalogue written by sphooc (``Particles/GroupNumber``)."""
    linked = np.flatnonzero(catalogue.group_lengths().sum(axis=0))
    if linked.size != 1:
        return {t: np.empty(0, dtype=np.int64) for t in snapshot.types}
    number = int(linked[0])
    labels = catalogue.particles["GroupNumber"]
    have = snapshot.data.types[number].count if number in snapshot.data.types else 0
    if len(labels) != have:
        raise InputError(
            f"catalogue {catalogue.path} numbers {len(labels)} particles of type {number} "
            f"but snapshot {snapshot.path} has {have}: not the matching snapshot"
        )
    return {number: np.flatnonzero(np.asarray(labels) == index)}


def _positions_and_masses(view: Any) -> tuple[np.ndarray, np.ndarray]:
    positions = np.asarray(view["Coordinates"], dtype=np.float64)
    masses = np.broadcast_to(np.asarray(view["Masses"], dtype=np.float64), positions.shape[:1])
    return positions, masses


def _gather(snapshot: Any, region: Sphere) -> tuple[np.ndarray, np.ndarray]:
    selected = snapshot.select(region)
    parts = [_positions_and_masses(selected.part(t)) for t in selected.types
             if selected.count(t) > 0]
    if not parts:
        return np.zeros((0, 3)), np.zeros(0)
    return np.concatenate([p for p, _ in parts]), np.concatenate([m for _, m in parts])


def _wrap(delta: np.ndarray, box: np.ndarray | None) -> np.ndarray:
    if box is None:
        return delta
    return delta - box * np.round(delta / box)


def shrinking_sphere_centre(
    snapshot: Any, centre: Any, radius: float, *, shrink: float = 0.9, min_particles: int = 100,
) -> np.ndarray:
    """Centre of the densest region by the shrinking-sphere method (Power et al. 2003).

    Starting from a sphere of ``radius`` about ``centre``, the centre of mass of the
    particles inside becomes the new centre and the radius shrinks by ``shrink``, until
    fewer than ``min_particles`` remain.

    Parameters
    ----------
    snapshot : Snapshot
        Particles of every type in the view are used.
    centre : array-like
        Starting centre, shape (3,), code units.
    radius : float
        Starting radius, code units.
    shrink : float
        Radius factor per step, in (0, 1).
    min_particles : int
        Stop when fewer particles remain.

    Returns
    -------
    numpy.ndarray
        Shape (3,), code units (inside the box when periodic).
    """
    if not 0 < shrink < 1:
        raise InputError(f"shrink must be in (0, 1), got {shrink}")
    if not radius > 0:
        raise InputError(f"the starting radius must be positive, got {radius}")
    box = snapshot.box_size if snapshot.periodic else None
    centre = np.asarray(centre, dtype=np.float64)
    positions, masses = _gather(snapshot, Sphere(centre, radius))
    delta = _wrap(positions - centre, box)
    r = float(radius)
    while True:
        inside = np.einsum("ij,ij->i", delta, delta) <= r * r
        if inside.sum() < min_particles:
            break
        shift = np.average(delta[inside], axis=0, weights=masses[inside])
        centre = centre + shift
        delta = _wrap(delta[inside] - shift, box)
        masses = masses[inside]
        r *= shrink
    return np.mod(centre, box) if box is not None else centre


def potential_minimum_centre(snapshot: Any, centre: Any, radius: float) -> np.ndarray:
    """Position of the particle of lowest ``Potential`` within ``radius`` of ``centre``."""
    selected = snapshot.select(Sphere(np.asarray(centre, dtype=np.float64), radius))
    best, where = np.inf, None
    for t in selected.types:
        view = selected.part(t)
        if len(view) == 0:
            continue
        if "Potential" not in view:
            raise UnknownNameError(
                f"snapshot {snapshot.path}: particle type {t} has no field 'Potential' "
                "for centre='potential_min'"
            )
        potential = np.asarray(view["Potential"])
        k = int(np.argmin(potential))
        if potential[k] < best:
            best, where = float(potential[k]), np.asarray(view["Coordinates"][k], np.float64)
    if where is None:
        raise InputError(f"no particle within {radius:g} of {centre} to find a potential minimum")
    return where


def _reference_density(snapshot: Any, reference: str, purpose: str) -> u.Quantity:
    """rho_crit(z) or rho_mean(z) of the snapshot's cosmology, physical Msun/kpc^3."""
    from sphooc.analysis.cosmology import (
        critical_density,
        mean_matter_density,
        require_cosmology,
    )

    cosmology = require_cosmology(snapshot, purpose)
    z = float(snapshot.redshift)
    if reference == "mean":
        return mean_matter_density(cosmology, z)
    return critical_density(cosmology, z)


def spherical_overdensity(
    snapshot: Any, centre: Any, *, overdensity: float = 200.0, reference: str = "critical",
    max_radius: float | None = None,
) -> tuple[float, float]:
    """Radius and mass within which the mean density is ``overdensity`` times a reference.

    Parameters
    ----------
    snapshot : Snapshot
        Particles of every type in the view count; the reference density comes from
        ``snapshot.cosmology`` at ``snapshot.redshift`` (an error for runs without one).
    centre : array-like
        Shape (3,), code units.
    overdensity : float
        E.g. 200.
    reference : {"critical", "mean"}
        The critical density at the snapshot's redshift, or the mean matter density.
    max_radius : float, optional
        Search radius, code units (default a tenth of the box side).

    Returns
    -------
    radius, mass : float
        Code units (comoving length, mass as stored).

    Raises
    ------
    ValueError
        When the mean density never drops to the threshold within ``max_radius``, or
        an unknown ``reference``.
    """
    if reference not in ("critical", "mean"):
        raise InputError(f"reference must be 'critical' or 'mean', got {reference!r}")
    rho = _reference_density(snapshot, reference,
                             f"a {overdensity:g} x {reference} overdensity radius")
    box = snapshot.box_size
    if max_radius is None:
        if box is None:
            raise InputError("max_radius is required for snapshots without a box")
        max_radius = 0.1 * float(box[0])
    positions, masses = _gather(snapshot, Sphere(np.asarray(centre, np.float64), max_radius))
    if positions.shape[0] == 0:
        raise InputError(f"no particle within {max_radius:g} of {centre}")
    delta = _wrap(positions - np.asarray(centre, np.float64), box if snapshot.periodic else None)
    r = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    order = np.argsort(r)
    r, enclosed = r[order], np.cumsum(masses[order])
    # Physical units for the comparison with the cosmological density.
    view = next(snapshot.part(t) for t in snapshot.types if snapshot.count(t) > 0)
    length = view["Coordinates"].quantity_of(np.ones(1)).to(u.kpc)[0]
    mass = view["Masses"].quantity_of(np.ones(1)).to(u.Msun)[0]
    threshold = float((overdensity * rho).to_value(u.Msun / u.kpc**3))
    mean_density = enclosed * mass.value / (4.0 / 3.0 * np.pi * (np.maximum(r, 1e-30)
                                                                  * length.value) ** 3)
    above = mean_density >= threshold
    if not above.any():
        raise InputError(f"the mean density is below {overdensity:g} x {reference} everywhere")
    last = int(np.nonzero(above)[0].max())
    if last == r.shape[0] - 1:
        raise InputError(
            f"the mean density stays above {overdensity:g} x {reference} out to "
            f"{max_radius:g}: give a larger max_radius"
        )
    return float(r[last]), float(enclosed[last])


# Catalogues whose columns are in the snapshot's own code units (same run, same files).
_SNAPSHOT_UNITS = ("gadget-hdf5", "sphooc-fof")


def _stored_value(snapshot: Any, catalogue: Any, name: str, index: int,
                  species: str) -> np.ndarray:
    """One row of a catalogue length column in the snapshot's code units (comoving)."""
    column = catalogue.groups[name]
    values = np.asarray(column[index], dtype=np.float64)
    if getattr(catalogue, "format", "gadget-hdf5") in _SNAPSHOT_UNITS:
        return values
    # Other codes write their own units (Mpc/h, kpc/h, SWIFT's): go through physical.
    from sphooc.analysis.units import to_quantity

    hubble = catalogue.hubble if catalogue.hubble is not None else snapshot.hubble
    physical = to_quantity(values, column.field_unit, catalogue.scale_factor, hubble)
    return _code_values(snapshot, physical, species)


def _column_name(catalogue: Any, asked: str, default: str, fallback: str) -> str:
    """``asked`` if the catalogue has it, else its own column for a Gadget default name."""
    groups = catalogue.groups
    if asked in groups:
        return asked
    own = getattr(catalogue, fallback)
    if asked == default and own in groups:
        return own
    return asked


def _centre_guess(snapshot: Any, catalogue: Any, index: int, centre: Any,
                  species: str) -> np.ndarray:
    if _is_fof(catalogue):
        return np.asarray(catalogue.centres[index], dtype=np.float64)
    asked = centre if isinstance(centre, str) and (
        centre in catalogue.groups or centre.startswith(("Group", "Subhalo"))
    ) else "GroupPos"
    name = _column_name(catalogue, asked, "GroupPos", "default_centre")
    if name not in catalogue.groups and asked == "GroupPos" and "GroupCM" in catalogue.groups:
        name = "GroupCM"
    return _stored_value(snapshot, catalogue, name, index, species)


def halo_region(
    snapshot: Any, index: int, *, radius: Any = "Group_R_Crit200", centre: Any = "GroupPos",
    catalogue: Any = None, species: str = "dm",
) -> HaloRegion:
    """Centre and radius of a halo for :func:`select_halo`.

    Parameters
    ----------
    snapshot, index, catalogue, species :
        As for :func:`select_halo`.
    radius : str or float or Quantity
        A catalogue column (``"Group_R_Crit200"``, ``"Group_R_Mean200"``, any radius
        column), a number (code units) or a length Quantity. ``Group_R_Crit<N>`` and
        ``Group_R_Mean<N>`` are computed from the particles (:func:`spherical_overdensity`)
        when the catalogue lacks them or stores 0 for this group.
    centre : str or array-like
        ``"GroupPos"`` (or another catalogue position column), ``"shrinking_sphere"``,
        ``"potential_min"``, or a position (code units or Quantity).

    Returns
    -------
    HaloRegion
        Centre and radius in code units.
    """
    catalogue = _catalogue_of(snapshot, catalogue)
    _check_match(snapshot, catalogue, species)
    index = _check_index(catalogue, index)
    start = _centre_guess(snapshot, catalogue, index, centre, species)
    if isinstance(centre, str):
        if centre in ("shrinking_sphere", "potential_min"):
            search = _search_radius(snapshot, catalogue, index, start, species)
            if centre == "shrinking_sphere":
                start = shrinking_sphere_centre(snapshot, start, search)
            else:
                start = potential_minimum_centre(snapshot, start, search)
        elif not centre.startswith(("Group", "Subhalo")) and (
            _is_fof(catalogue) or centre not in catalogue.groups
        ):
            raise InputError(
                f"centre must be a catalogue column, 'shrinking_sphere', 'potential_min' or "
                f"a position, got {centre!r}"
            )
        centre_code = start
    else:
        centre_code = _code_values(snapshot, centre, species)
        if centre_code.shape != (3,):
            raise InputError(f"centre must have 3 components, got {centre!r}")
    mass = None
    if isinstance(radius, str):
        stored = None
        if not _is_fof(catalogue):
            radius = _column_name(catalogue, radius, "Group_R_Crit200", "default_radius")
        if not _is_fof(catalogue) and radius in catalogue.groups:
            stored = float(_stored_value(snapshot, catalogue, radius, index, species))
            mass_name = radius.replace("_R_", "_M_")
            own_units = getattr(catalogue, "format", "gadget-hdf5") in _SNAPSHOT_UNITS
            if own_units and stored > 0 and mass_name in catalogue.groups:
                mass = float(np.asarray(catalogue.groups[mass_name][index]))
        so = _SO_NAME.match(radius)
        if stored is None and not so:
            source = "the FoF catalogue" if _is_fof(catalogue) else f"catalogue {catalogue.path}"
            raise UnknownNameError(f"{source} has no radius column {radius!r}")
        if stored is None or stored <= 0:
            if not so:
                raise InputError(
                    f"catalogue {catalogue.path}: {radius} is {stored} for group {index}"
                )
            reference = "critical" if so.group(1) == "Crit" else "mean"
            radius_code, mass = spherical_overdensity(
                snapshot, centre_code, overdensity=float(so.group(2)), reference=reference,
                max_radius=_search_radius(snapshot, catalogue, index, centre_code, species) * 3,
            )
        else:
            radius_code = stored
    else:
        radius_code = float(_code_values(snapshot, radius, species))
        if not radius_code > 0:
            raise InputError(f"radius must be positive, got {radius!r}")
    length_unit, mass_unit = _units_of_view(snapshot, species)
    return HaloRegion(
        index, np.asarray(centre_code, dtype=np.float64), float(radius_code), mass,
        length_unit, mass_unit, float(snapshot.scale_factor), float(snapshot.hubble),
    )


def _units_of_view(snapshot: Any, species: str) -> tuple[Any, Any]:
    """FieldUnits of the Coordinates and Masses of ``species`` (else any type that has them)."""
    views = [snapshot.view(species)] + [snapshot.part(t) for t in snapshot.types]
    for view in views:
        if "Coordinates" in view:
            mass = view["Masses"].field_unit if "Masses" in view else None
            return view["Coordinates"].field_unit, mass
    return None, None


def _code_values(snapshot: Any, value: Any, species: str) -> np.ndarray:
    if isinstance(value, u.Quantity):
        field = snapshot.view(species)["Coordinates"]
        factor = field.field_unit.factor(snapshot.scale_factor, snapshot.hubble)
        return np.asarray(value.to_value(field.unit) / factor, dtype=np.float64)
    return np.asarray(value, dtype=np.float64)


def _search_radius(snapshot: Any, catalogue: Any, index: int, centre: np.ndarray,
                   species: str) -> float:
    """A radius enclosing the group: from its members' extent, else from its mass."""
    if _is_fof(catalogue):
        members = catalogue.members(index)
        positions = np.asarray(snapshot.view(species)["Coordinates"][members], np.float64)
        box = snapshot.box_size if snapshot.periodic else None
        delta = _wrap(positions - centre, box)
        return float(np.sqrt(np.einsum("ij,ij->i", delta, delta)).max()) * 1.05 + 1e-12
    names = (getattr(catalogue, "default_radius", "Group_R_Crit200"), "Group_R_Crit200",
             "Group_R_Mean200", "Group_R_TopHat200")
    for name in dict.fromkeys(names):
        if name in catalogue.groups:
            value = float(_stored_value(snapshot, catalogue, name, index, species))
            if value > 0:
                return value
    # From the group mass: the radius of 200 x critical density, doubled.
    rho = 200 * float(_reference_density(
        snapshot, "critical", "a search radius from the group mass").value)
    mass = catalogue.groups["GroupMass"]
    mass_msun = float(to_msun(mass, index))
    r_kpc = (3 * mass_msun / (4 * np.pi * rho)) ** (1 / 3)
    return 2.0 * float(_code_values(snapshot, r_kpc * u.kpc, species))


def to_msun(column: Any, index: int) -> float:
    """One row of a catalogue mass column in Msun."""
    value = np.asarray(column[index], dtype=np.float64)
    catalogue = column._catalogue
    factor = column.field_unit.factor(catalogue.scale_factor, catalogue.hubble)
    return float((value * factor * column.unit).to_value(u.Msun))


def select_halo(
    snapshot: Any, index: int, *, radius: Any = "Group_R_Crit200", centre: Any = "GroupPos",
    catalogue: Any = None, species: str = "dm",
) -> Any:
    """All particles, of every type, in a (periodic) sphere about a halo.

    Parameters
    ----------
    snapshot : Snapshot
        The snapshot (or a view of it).
    index : int
        Group number in the catalogue.
    radius : str or float or Quantity
        See :func:`halo_region`.
    centre : str or array-like
        See :func:`halo_region`.
    catalogue : GroupCatalogue or FoFCatalogue, optional
        Default ``snapshot.catalogue``.
    species : str
        The species a FoF catalogue was made from (for its size checks).

    Returns
    -------
    Snapshot
        A lazy selection (``snapshot.select(Sphere(centre, radius))``).

    Raises
    ------
    IndexError
        ``index`` out of range.
    KeyError
        A radius column the catalogue does not have (other than SO radii, computed).
    ValueError
        A catalogue that does not match the snapshot (particle counts or box size).
    """
    region = halo_region(snapshot, index, radius=radius, centre=centre, catalogue=catalogue,
                         species=species)
    return snapshot.select(region.sphere())
