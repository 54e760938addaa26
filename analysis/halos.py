"""Friends-of-friends halo finding, in memory or out of core by spatial slabs.

``fof`` links particles closer than a linking length (by default 0.2 of the mean
inter-particle separation) into groups with numba cell lists and a union-find forest.
When the positions do not fit into the memory budget, the box is cut into slabs along x,
each slab is linked with a ghost layer one linking length thick, and groups are merged
across slab faces (:mod:`analysis._fof_slabs`).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import astropy.units as u
import numpy as np

from sphooc.analysis._fof_core import (
    absolute_linking_length,
    group_sums,
    link_in_core,
    rank_groups,
)
from sphooc.analysis._fof_slabs import fof_slabs
from sphooc.analysis._halo_orient import angular_momentum, edge_on, face_on
from sphooc.analysis._halo_select import (
    HaloRegion,
    HaloSphere,
    RowFilter,
    group_particles,
    halo_region,
    potential_minimum_centre,
    select_halo,
    shrinking_sphere_centre,
    spherical_overdensity,
)
from sphooc.analysis.units import CodeUnits, FieldUnit, to_quantity
from sphooc.errors import BadIndexError, InputError, UnknownNameError
from sphooc.ooc.progress import Progress, as_progress

__all__ = [
    "FoFCatalogue",
    "FoFUnits",
    "HaloRegion",
    "HaloSphere",
    "RowFilter",
    "angular_momentum",
    "edge_on",
    "face_on",
    "fof",
    "group_particles",
    "halo_region",
    "potential_minimum_centre",
    "select_halo",
    "shrinking_sphere_centre",
    "spherical_overdensity",
]

# Working memory of the in-memory finder per particle: float64 positions and their
# cell-sorted copy, cell keys, order, parent, roots and run offsets (int64), group numbers.
_BYTES_PER_PARTICLE = 24 * 2 + 8 * 8 + 8
# Named budget shares (MemoryManager.share): one slab with its ghost layer, and the
# member lists kept between passes (16 bytes per particle, out of core beyond it).
_SLAB_SHARE = ("analysis.fof_slab", 0.6)
_MEMBER_SHARE = ("analysis.fof_members", 0.25)
_DEFAULT_BLOCK_ROWS = 1 << 20


@dataclass(frozen=True)
class FoFCatalogue:
    """Friends-of-friends groups of one set of particles.

    Attributes
    ----------
    group_ids : numpy.ndarray or ooc.ManagedArray
        Shape (n_particles,), int64: group number of every particle, -1 for particles in
        no group of at least ``min_members``. Groups are numbered 0, 1, ... by decreasing
        size (ties by smallest member index). An ``ooc.ManagedArray`` when the finder
        ran out of core.
    lengths : numpy.ndarray
        Shape (n_groups,), int64: members per group.
    masses : numpy.ndarray
        Shape (n_groups,), float64: group masses in the unit of the particle masses
        (member counts when no masses were given).
    centres : numpy.ndarray
        Shape (n_groups, 3), float64: centres of mass, position units, inside the box
        when periodic (members unwrapped around a member first).
    linking_length : float
        Absolute linking length used, position units.
    min_members : int
        Smallest group kept.
    box_size : float or None
        Side of the periodic box, position units (None when not periodic).
    n_slabs : int
        Slabs the positions were cut into (1: in memory).
    units : FoFUnits or None
        The snapshot's units and facts (set by ``fof(snapshot)``): what
        :meth:`quantity` and :meth:`write` use; None for plain arrays.

    The arrays above are in the code units of the positions and masses (comoving);
    :meth:`quantity` gives them as physical astropy Quantities.
    """

    group_ids: Any
    lengths: np.ndarray
    masses: np.ndarray
    centres: np.ndarray
    linking_length: float
    min_members: int
    box_size: float | None
    n_slabs: int = 1
    units: FoFUnits | None = None
    _members: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def offsets(self) -> np.ndarray:
        """Start of each group in :meth:`member_indices`, shape (n_groups + 1,), int64."""
        return np.concatenate([[0], np.cumsum(self.lengths, dtype=np.int64)])

    def member_indices(self) -> np.ndarray:
        """Particle indices of all members, group after group (increasing within a group).

        Returns
        -------
        numpy.ndarray
            Shape (lengths.sum(),), int64; group ``g`` is
            ``member_indices()[offsets[g]:offsets[g + 1]]``.
        """
        cached = self._members.get("all")
        if cached is None:
            ids = _as_numpy_labels(self.group_ids)
            members = np.nonzero(ids >= 0)[0]
            cached = members[np.argsort(ids[members], kind="stable")]
            self._members["all"] = cached
        return cached

    def members(self, index: int) -> np.ndarray:
        """Particle indices of one group, increasing.

        Parameters
        ----------
        index : int
            Group number, ``0 <= index < len(self)``.

        Returns
        -------
        numpy.ndarray
            Shape (lengths[index],), int64.
        """
        if not 0 <= index < len(self):
            raise BadIndexError(
                f"group index {index} out of range: catalogue has {len(self)} groups"
            )
        if "all" in self._members or isinstance(self.group_ids, np.ndarray):
            start, stop = self.offsets[index], self.offsets[index + 1]
            return self.member_indices()[start:stop]
        parts = [
            start + np.nonzero(block == index)[0]
            for start, _stop, block in self.group_ids.iter_blocks(const=True)
        ]
        return np.concatenate(parts).astype(np.int64)

    def quantity(self, name: str, unit: Any = None, *, comoving: bool = False) -> u.Quantity:
        """One of the catalogue's arrays as an astropy Quantity, physical by default.

        Parameters
        ----------
        name : {"centres", "masses", "linking_length", "box_size", "lengths"}
            Which array.
        unit : str or astropy unit, optional
            Target unit (``"kpc"``, ``"Msun"``); the code unit in cgs when omitted.
        comoving : bool
            Leave the scale factor out (comoving lengths), as for snapshot fields.

        Returns
        -------
        astropy.units.Quantity
            ``centres`` (n_groups, 3), ``masses`` and ``lengths`` (n_groups,), the
            others scalars.

        Raises
        ------
        InputError
            When the catalogue was found on plain arrays (no units), or ``masses`` when
            no particle masses were given (the masses are member counts).
        """
        if name == "lengths":
            return u.Quantity(self.lengths, u.dimensionless_unscaled)
        if name not in ("centres", "masses", "linking_length", "box_size"):
            raise UnknownNameError(
                f"FoF catalogue has no quantity {name!r}: centres, masses, linking_length, "
                "box_size or lengths"
            )
        if self.units is None:
            raise InputError(
                "this FoF catalogue was found on plain arrays and has no units; run fof() "
                "on a snapshot, or use the arrays in your own units"
            )
        if name == "masses":
            if self.units.mass is None:
                raise InputError("this FoF catalogue was found without particle masses: its "
                                 "masses are member counts")
            field_unit, values = self.units.mass, self.masses
        else:
            field_unit = self.units.length
            values = getattr(self, name)
            if values is None:
                raise InputError("this FoF catalogue has no periodic box")
        return to_quantity(np.asarray(values, dtype=np.float64), field_unit,
                           self.units.scale_factor, self.units.hubble, unit, comoving)

    def write(self, path: str | Path) -> Path:
        """Write the catalogue to HDF5 in the Gadget-4 ``fof_tab`` layout, self-describing.

        ``Header`` carries the counts, ``BoxSize``, ``Time``, ``Redshift``,
        ``HubbleParam`` and the cosmology; ``Parameters`` the unit system;
        ``Config`` the FoF parameters (``FOF_LINKLENGTH``, ``FOF_GROUP_MIN_LEN``,
        ``FOF_PRIMARY_LINK_TYPES``); ``Group`` holds ``GroupLen``, ``GroupLenType``,
        ``GroupMass``, ``GroupMassType`` and ``GroupPos`` (centre of mass, also as
        ``GroupCM``), each with Gadget-4's ``a_scaling``/``h_scaling``/``to_cgs``
        attributes; ``Particles/GroupNumber`` holds ``group_ids``.
        :func:`analysis.load_catalogue` reads it back to the same physical values
        (see :func:`analysis.io.fof_tab.write_fof_tab`).

        Parameters
        ----------
        path : str or Path
            Output file; replaced only once the new one is complete.

        Returns
        -------
        Path
            The file written. It is written under a temporary name and renamed when
            complete: a failure (a full disk, an interrupt) leaves no half-written
            catalogue, and the file that was there before unchanged.
        """
        from sphooc.analysis.io.fof_tab import write_fof_tab

        return write_fof_tab(self, path)


@dataclass(frozen=True)
class FoFUnits:
    """What a FoF catalogue found on a snapshot knows of its units and run.

    Attributes
    ----------
    length : FieldUnit
        Unit of the positions (centres, linking length, box), with a / h exponents.
    mass : FieldUnit or None
        Unit of the particle masses; None when none were given (masses are counts).
    scale_factor, hubble, redshift, time : float
        Of the snapshot (scale factor 1 for non-cosmological runs).
    cosmological : bool
        Whether the run integrated in comoving coordinates.
    code_units : CodeUnits
        The run's unit system.
    part_type : int
        Particle type linked.
    relative_linking_length : float or None
        Linking length in units of the mean separation, when given that way.
    cosmology : astropy.cosmology.FLRW or None
        ``snap.cosmology``.
    """

    length: FieldUnit
    mass: FieldUnit | None
    scale_factor: float
    hubble: float
    redshift: float
    time: float
    cosmological: bool
    code_units: CodeUnits
    part_type: int
    relative_linking_length: float | None
    cosmology: Any


def _as_numpy_labels(labels: Any) -> np.ndarray:
    if isinstance(labels, np.ndarray):
        return labels
    return np.concatenate([block for _s, _e, block in labels.iter_blocks(const=True)])


def _snapshot_inputs(snapshot: Any, species: str) -> tuple[Any, Any, float | None, bool]:
    view = snapshot.view(species)
    positions = view["Coordinates"]
    try:
        masses = view["Masses"]
    except KeyError:
        masses = None
    box = snapshot.box_size
    if box is not None:
        box = np.broadcast_to(np.asarray(box, dtype=np.float64), (3,))
        if not np.allclose(box, box[0]):
            raise InputError(f"snapshot {snapshot.path}: FoF needs a cubic box, got {box}")
        box = float(box[0]) if box[0] > 0 else None
    periodic = bool(snapshot.periodic) and box is not None
    return positions, masses, box, periodic


def _cubic_box_size(box_size: Any) -> float:
    """The side of a periodic cube, from a number or three equal ones."""
    if box_size is None:
        raise InputError("box_size is required (and positive) for periodic positions")
    try:
        sides = np.asarray(box_size, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"box_size must be a number, got {box_size!r}") from None
    if sides.size not in (1, 3) or not np.all(np.isfinite(sides)) or not np.all(sides > 0):
        raise InputError(f"box_size must be a positive length (or three), got {box_size!r}")
    if np.any(sides != sides[0]):
        raise InputError(f"box_size: friends-of-friends needs a cubic box, got sides "
                         f"{sides.tolist()}")
    return float(sides[0])


def fof(
    snapshot_or_positions: Any,
    linking_length: float = 0.2,
    min_members: int = 32,
    periodic: bool = True,
    box_size: float | None = None,
    masses: Any = None,
    *,
    relative: bool = True,
    species: str = "dm",
    n_slabs: int | None = None,
    manager: Any = None,
    block_rows: int = _DEFAULT_BLOCK_ROWS,
    progress: Any = None,
) -> FoFCatalogue:
    """Find friends-of-friends groups.

    Parameters
    ----------
    snapshot_or_positions : Snapshot or array-like
        A snapshot (its ``species`` particles are linked, box and periodicity taken from
        it) or positions of shape (n, 3): numpy array, memmap, HDF5 dataset,
        ``ooc.ManagedArray`` or lazy field, in any float dtype.
    linking_length : float
        In units of the mean inter-particle separation ``(V / n)**(1/3)`` when
        ``relative`` (V: the box volume, or the bounding box when not periodic);
        otherwise absolute, position units.
    min_members : int
        Smallest group that gets a number; others get -1.
    periodic : bool
        Wrap distances in a cubic box of side ``box_size``.
    box_size : float, optional
        Side of the periodic box, position units (required when periodic and not given
        by the snapshot).
    masses : float or array-like, optional
        Particle masses, scalar or shape (n,); unit masses when omitted.
    relative : bool
        Whether ``linking_length`` is relative to the mean separation.
    species : str
        Snapshot species to link (``"dm"``, ``"gas"``, ...).
    n_slabs : int, optional
        Slabs along x to cut the positions into; chosen from the memory budget of
        ``manager`` when omitted (1: in memory).
    manager : ooc.MemoryManager, optional
        Budget for the out-of-core path; the process default when omitted.
    block_rows : int
        Rows read from the positions at a time when out of core.
    progress : bool or ooc.progress.Progress, optional
        Report the particles linked (and, by slabs, first those sorted into slabs) on
        stderr (a tqdm bar on a terminal, else a line every 15 s:
        :class:`ooc.progress.Progress`); quiet by default.

    Returns
    -------
    FoFCatalogue
        Group numbers per particle, lengths, masses and centres of mass.

    Raises
    ------
    ValueError
        Bad shapes, a missing or too small box, a non-positive linking length or
        non-finite positions.
    """
    if hasattr(snapshot_or_positions, "dm") and hasattr(snapshot_or_positions, "gas"):
        positions, snap_masses, snap_box, snap_periodic = _snapshot_inputs(
            snapshot_or_positions, species
        )
        masses = snap_masses if masses is None else masses
        manager = manager if manager is not None else snapshot_or_positions.manager
        box_size = snap_box if box_size is None else box_size
        periodic = snap_periodic and periodic
        units = _units_of(snapshot_or_positions, positions, masses,
                          float(linking_length) if relative else None)
    else:
        positions = snapshot_or_positions
        units = None
    shape = tuple(getattr(positions, "shape", np.shape(positions)))
    if len(shape) != 2 or shape[1] != 3:
        raise InputError(f"positions must have shape (n, 3), got {shape}")
    n = int(shape[0])
    if min_members < 1:
        raise InputError(f"min_members must be >= 1, got {min_members}")
    if not linking_length > 0:
        raise InputError(f"linking_length must be positive, got {linking_length}")
    if periodic:
        box_size = _cubic_box_size(box_size)
    masses_source = _check_masses(masses, n)

    if manager is None:
        from sphooc import ooc

        manager = ooc.get_manager()
    # FoF sizes its slabs and its kept member lists from named shares of the budget,
    # held while it runs, so that they add up with the other clients' shares.
    with manager.share(*_SLAB_SHARE) as slab_share, \
            manager.share(*_MEMBER_SHARE) as member_share:
        n_slabs = _choose_slabs(n, n_slabs, slab_share.nbytes)
        # Particles sorted into slabs, then linked (in memory: linked).
        reporter, owned = as_progress(progress, total=n * (2 if n_slabs > 1 else 1),
                                      desc="halos")
        if n_slabs > 1:
            with reporter if owned else contextlib.nullcontext():
                found = fof_slabs(
                    positions,
                    n,
                    linking_length,
                    relative,
                    min_members,
                    box_size if periodic else None,
                    masses_source,
                    n_slabs,
                    block_rows,
                    manager,
                    member_share.nbytes,
                    reporter,
                )
            return FoFCatalogue(
                found.group_ids, found.lengths, found.masses, found.centres,
                found.linking_length, min_members, box_size if periodic else None,
                found.n_slabs, units=units,
            )
    with reporter if owned else contextlib.nullcontext():
        return _fof_in_memory(positions, n, linking_length, relative, min_members,
                              box_size if periodic else None, masses_source, units, reporter)


def _fof_in_memory(positions: Any, n: int, linking_length: float, relative: bool,
                   min_members: int, box_size: float | None, masses_source: Any,
                   units: FoFUnits | None, reporter: Progress) -> FoFCatalogue:
    """Friends-of-friends of positions read whole; arguments as :func:`fof` (checked)."""
    periodic = box_size is not None
    data = np.asarray(positions[:] if not isinstance(positions, np.ndarray) else positions)
    data = np.ascontiguousarray(data, dtype=np.float64)
    if not np.all(np.isfinite(data)):
        raise InputError("positions contain non-finite values")
    if periodic:
        data = np.mod(data, box_size)
        origin = np.zeros(3)
        extent = np.full(3, box_size)
    else:
        origin = data.min(axis=0) if n else np.zeros(3)
        extent = (data.max(axis=0) - origin) if n else np.zeros(3)
    absolute = absolute_linking_length(linking_length, relative, extent, n)
    if periodic and absolute >= 0.5 * box_size:
        raise InputError(
            f"linking length {absolute:g} must be below half the box size {box_size:g}"
        )
    roots = link_in_core(data, absolute, origin, extent, np.full(3, periodic),
                         on_piece=reporter.update)
    sizes = np.bincount(roots, minlength=n)
    candidates = np.nonzero(sizes)[0]
    numbers = np.full(n, -1, dtype=np.int64)
    numbers[candidates] = rank_groups(sizes[candidates], candidates, min_members)
    group_ids = numbers[roots]
    del roots, numbers
    n_groups = int(group_ids.max()) + 1 if n else 0
    lengths, group_masses, centres = group_sums(
        [(0, n, group_ids, data)], masses_source, n_groups, box_size
    )
    return FoFCatalogue(
        group_ids, lengths, group_masses, centres, absolute, min_members, box_size, 1, units,
    )


def _units_of(snapshot: Any, positions: Any, masses: Any,
              relative_linking_length: float | None) -> FoFUnits:
    """The snapshot facts a FoF catalogue keeps (units of the positions and masses)."""
    mass_unit = getattr(masses, "field_unit", None)
    return FoFUnits(
        length=positions.field_unit,
        mass=mass_unit,
        scale_factor=float(snapshot.scale_factor),
        hubble=float(snapshot.hubble),
        redshift=float(snapshot.redshift),
        time=float(snapshot.time),
        cosmological=bool(snapshot.cosmological),
        code_units=snapshot.code_units,
        part_type=int(positions.species.number),
        relative_linking_length=relative_linking_length,
        cosmology=snapshot.cosmology,
    )


def _check_masses(masses: Any, n: int) -> Any:
    if masses is None:
        return None
    if np.ndim(masses) == 0:
        value = float(np.asarray(masses))
        if not value > 0:
            raise InputError(f"masses must be positive, got {value}")
        return value
    shape = tuple(getattr(masses, "shape", np.shape(masses)))
    if shape != (n,):
        raise InputError(f"masses must be a scalar or have shape ({n},), got {shape}")
    return masses


def _choose_slabs(n: int, n_slabs: int | None, slab_bytes: int) -> int:
    # Each slab with its ghost layer should fit the slab share (60 % of the budget).
    if n_slabs is not None:
        if n_slabs < 1:
            raise InputError(f"n_slabs must be >= 1, got {n_slabs}")
        return int(n_slabs)
    need = n * _BYTES_PER_PARTICLE
    if need <= slab_bytes:
        return 1
    return max(2, math.ceil(1.15 * need / slab_bytes))


