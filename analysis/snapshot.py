"""Snapshots, species views and lazy fields.

:func:`load` reads only headers and record layouts. A :class:`Snapshot` is a view of
particle types with an optional chain of filters (regions, property masks); a
:class:`Species` is such a view of one particle type, and ``species[name]`` is a
:class:`Field` whose rows are read (through :class:`ooc.ManagedArray`, under the memory
budget) only when used.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import astropy.units as u
import numpy as np

from sphooc import ooc
from sphooc.analysis._column import LazyColumn
from sphooc.analysis._thin_header import HeaderWarning, apply_header_overrides
from sphooc.analysis.expressions import Compare, FieldRef, as_operand, looks_like_expression
from sphooc.analysis.filters import Mask, as_filter
from sphooc.analysis.io import FieldSpec, SnapshotData, read_snapshot_data
from sphooc.analysis.units import CodeUnits, FieldUnit, to_quantity
from sphooc.errors import BadIndexError, InputError, UnknownNameError

__all__ = ["SPECIES", "Field", "HeaderWarning", "Snapshot", "Species", "load", "species_of_data"]

# Names of the Gadget particle types; others are reached with ``snapshot.part(n)``.
SPECIES: dict[str, int] = {"gas": 0, "dm": 1, "stars": 4, "bh": 5}
_TARGET_BLOCK_BYTES = 8 << 20
# Managed blocks of file-backed fields: reads reach disk speed from about 4 MiB.
_MANAGED_BLOCK_BYTES = 4 << 20


def _block_rows_for(source: Any) -> int:
    row_bytes = max(1, int(np.prod(source.shape[1:], dtype=np.int64)) * source.dtype.itemsize)
    return max(1024, _TARGET_BLOCK_BYTES // row_bytes)


# A snapshot's field blocks are sized by this named share of the manager's budget
# (MemoryManager.share): 4 MiB, or less so that a budget holds 16 blocks.
_BLOCK_SHARE = ("analysis.field_block", 1.0 / 16.0)


def _block_rows_under(source: Any, block_bytes: int) -> int:
    """Rows per managed block: 4 MiB, or ``block_bytes`` when that is less."""
    row_bytes = max(1, int(np.prod(source.shape[1:], dtype=np.int64)) * source.dtype.itemsize)
    return max(1, min(_MANAGED_BLOCK_BYTES, int(block_bytes)) // row_bytes)


def _scan(species: Snapshot, sources: list[Any],
          block_rows: int | None) -> Iterator[tuple[int, int, list[np.ndarray]]]:
    """Every row of ``sources`` in order, chunk by chunk, under the snapshot's budget."""
    from sphooc.ooc.scan import scan

    manager = species._store.manager
    return scan(sources, chunk_rows=block_rows,
                manager=manager if manager is not None else ooc.get_manager())


class _Store:
    """What all views of one loaded snapshot share: its description and open arrays."""

    def __init__(self, data: SnapshotData, manager: Any, mean_molecular_weight: float | None):
        self.data = data
        self.manager = manager
        self.mean_molecular_weight = mean_molecular_weight
        self.arrays: dict[tuple[int, str], Any] = {}
        self.extra_fields: dict[tuple[int, str], FieldSpec] = {}
        self.catalogue: Any = None
        self.estimates: dict[int, dict[str, Any]] = {}
        self._cosmology: tuple[Any, str] | None = None
        # (manager, its share) that sizes the field blocks; held while the snapshot is.
        self._block_share: tuple[Any, Any] | None = None

    def cosmology(self) -> tuple[Any, str]:
        """The run's astropy cosmology (or None) and why there is none, made once."""
        if self._cosmology is None:
            from sphooc.analysis.cosmology import build_cosmology

            data = self.data
            merged = {**data.header, **data.parameters, **data.cosmology}
            self._cosmology = build_cosmology(merged, data.hubble, data.cosmological,
                                              data.files[0])
        return self._cosmology

    def array(self, number: int, spec: FieldSpec) -> Any:
        """The :class:`ooc.ManagedArray` over a stored field, made on first use."""
        key = (number, spec.name)
        array = self.arrays.get(key)
        if array is None:
            manager = self.manager if self.manager is not None else ooc.get_manager()
            if self._block_share is None or self._block_share[0] is not manager:
                self._block_share = (manager, manager.share(*_BLOCK_SHARE))
            array = ooc.ManagedArray.from_source(
                spec.source, block_rows=_block_rows_under(spec.source,
                                                          self._block_share[1].nbytes),
                manager=manager,
            )
            self.arrays[key] = array
        return array


class Snapshot:
    """A view of a snapshot: some particle types, optionally filtered.

    Made by :func:`load`; ``snapshot.select(...)``, ``snapshot.gas`` and
    ``snapshot.gas[mask]`` give further views, which are snapshots again.

    Attributes
    ----------
    files : list of str
        Files of the snapshot.
    format : str
        File format name.
    time, redshift, scale_factor, hubble : float
        Header facts (scale factor 1 for non-cosmological runs).
    cosmology : astropy.cosmology.FLRW or None
        ``FlatLambdaCDM`` / ``LambdaCDM`` of the run; None for non-cosmological runs.
    box_size : numpy.ndarray or None
        Box side per axis in code units (comoving), shape (3,).
    periodic : bool
        Whether the box is periodic.
    """

    def __init__(
        self,
        store: _Store,
        types: Sequence[int] | None = None,
        filters: tuple[Any, ...] = (),
    ):
        self._store = store
        available = sorted(store.data.types)
        self._types = tuple(available if types is None else (t for t in types if t in available))
        self._filters = filters
        self._indices: dict[int, np.ndarray | None] = {}

    # --- header facts -------------------------------------------------------------
    @property
    def data(self) -> SnapshotData:
        """The reader's description of the snapshot."""
        return self._store.data

    @property
    def path(self) -> str:
        """First file of the snapshot."""
        return self.data.files[0]

    files = property(lambda self: list(self.data.files))
    format = property(lambda self: self.data.format)
    time = property(lambda self: self.data.time)
    redshift = property(lambda self: self.data.redshift)
    scale_factor = property(lambda self: self.data.scale_factor)
    hubble = property(lambda self: self.data.hubble)
    cosmological = property(lambda self: self.data.cosmological)
    periodic = property(lambda self: self.data.periodic)
    kernel = property(lambda self: self.data.kernel)
    header = property(lambda self: dict(self.data.header))
    parameters = property(lambda self: dict(self.data.parameters))

    @property
    def cosmology(self) -> Any:
        """The run's cosmology as an astropy ``FlatLambdaCDM`` or ``LambdaCDM``, or None.

        Built from the header and parameters (``HubbleParam``, ``Omega0``,
        ``OmegaLambda``, ``OmegaBaryon``; SWIFT's ``/Cosmology``); None for runs without
        comoving integration (see :attr:`cosmology_reason`).
        """
        return self._store.cosmology()[0]

    @property
    def cosmology_reason(self) -> str:
        """Why :attr:`cosmology` is None ("" when there is one)."""
        return self._store.cosmology()[1]

    @property
    def code_units(self) -> CodeUnits:
        """Code units of the run."""
        return self.data.code_units

    @property
    def box_size(self) -> np.ndarray | None:
        """Box side per axis, code units (comoving), shape (3,), or None."""
        box = self.data.box_size
        return None if box is None else box.copy()

    @property
    def filters(self) -> tuple[Any, ...]:
        """The selection filters of this view, in the order applied (empty: no selection)."""
        return self._filters

    @property
    def mean_molecular_weight(self) -> float | None:
        """The mean molecular weight given to :func:`load` (None when not given)."""
        return self._store.mean_molecular_weight

    @property
    def catalogue(self) -> Any:
        """The halo catalogue attached with ``load(..., catalogue=...)``, or None."""
        return self._store.catalogue

    @property
    def manager(self) -> Any:
        """The memory manager used for this snapshot's arrays (None: the default)."""
        return self._store.manager

    @property
    def box_size_quantity(self) -> u.Quantity | None:
        """Box side per axis as a physical astropy Quantity (same unit as Coordinates)."""
        if self.data.box_size is None:
            return None
        for number in self._types:
            spec = self.data.types[number].fields.get("Coordinates")
            if spec is not None:
                return to_quantity(self.data.box_size, spec.unit, self.scale_factor, self.hubble)
        return None

    # --- types and selections --------------------------------------------------------
    @property
    def types(self) -> tuple[int, ...]:
        """Particle type numbers in this view."""
        return self._types

    def part(self, number: int) -> Species:
        """The view of particle type ``number`` (0..5 in Gadget files).

        Parameters
        ----------
        number : int
            Particle type.

        Returns
        -------
        Species
            The particles of that type in this view (empty if the file has none).
        """
        if not isinstance(number, int | np.integer) or number < 0:
            raise InputError(f"particle type must be a non-negative integer, got {number!r}")
        return Species(self._store, int(number), self._filters)

    def view(self, species: str | int) -> Species:
        """The view of one species by name (``"gas"``, ``"dm"``, ``"stars"``, ``"bh"``).

        Parameters
        ----------
        species : str or int
            A name of :data:`SPECIES`, ``"PartTypeN"`` or a type number.

        Returns
        -------
        Species
            The particles of that type in this view.

        Raises
        ------
        UnknownNameError
            For an unknown name, with the closest known one ("did you mean 'gas'?").
        """
        if isinstance(species, int | np.integer):
            return self.part(int(species))
        if species in SPECIES:
            return self.part(SPECIES[species])
        text = str(species)
        if text.startswith("PartType") and text[len("PartType"):].isdigit():
            return self.part(int(text[len("PartType"):]))
        if text.isdigit():
            return self.part(int(text))
        from sphooc.analysis._suggest import did_you_mean

        raise UnknownNameError(
            f"unknown species {text!r}{did_you_mean(text, SPECIES)} (species: "
            f"{', '.join(SPECIES)}, or PartTypeN)"
        )

    gas = property(lambda self: self.part(0), doc="Gas particles (PartType0).")
    dm = property(lambda self: self.part(1), doc="Dark matter particles (PartType1).")
    stars = property(lambda self: self.part(4), doc="Star particles (PartType4).")
    bh = property(lambda self: self.part(5), doc="Black hole particles (PartType5).")

    def select(self, *filters: Any) -> Snapshot:
        """A view keeping only particles that pass every filter (lazily).

        Parameters
        ----------
        *filters : Region, Mask or str
            Regions (:class:`analysis.select.Sphere`, ...), property masks
            (``snap.gas["Density"] > x``) or expression strings
            (``"Temperature > 1e6 * K"``).

        Returns
        -------
        Snapshot
            The same type as ``self`` (a :class:`Species` stays one).
        """
        parsed = tuple(as_filter(f) for f in filters)
        known: set[str] | None = None
        for filter_ in parsed:
            if isinstance(filter_, Mask) and filter_.number is None:
                if known is None:
                    known = set().union(*(self.part(t).field_names() for t in self._types))
                # A misspelt name would otherwise silently select nothing.
                filter_.validate(known)
        return self._with_filters(self._filters + parsed)

    def _with_filters(self, filters: tuple[Any, ...]) -> Snapshot:
        return Snapshot(self._store, self._types, filters)

    def halo(
        self,
        index: int,
        radius: Any = "Group_R_Crit200",
        centre: Any = "GroupPos",
        *,
        catalogue: Any = None,
        species: str = "dm",
    ) -> Snapshot:
        """All particles, of every type, in a (periodic) sphere about a halo.

        Parameters
        ----------
        index : int
            Group number in the catalogue (``load(..., catalogue=...)`` or ``catalogue``).
        radius : str or float or astropy.units.Quantity
            A catalogue radius column (``"Group_R_Crit200"``, ``"Group_R_Mean200"``, ...;
            computed from the particles when missing or 0), a number (code units) or a
            length Quantity.
        centre : str or array_like
            ``"GroupPos"`` (or another position column), ``"shrinking_sphere"``,
            ``"potential_min"``, or a position (code units or Quantity).
        catalogue : optional
            A group catalogue or :class:`analysis.halos.FoFCatalogue`; default
            :attr:`catalogue`.
        species : str
            The species a FoF catalogue was made from (for its size checks).

        Returns
        -------
        Snapshot
            A lazy selection of the sphere.
        """
        from sphooc.analysis.halos import select_halo

        return select_halo(self, index, radius=radius, centre=centre, catalogue=catalogue,
                           species=species)

    @property
    def halo_region(self) -> Any:
        """The :class:`analysis.HaloRegion` of a ``snap.halo(i)`` selection, else None.

        Its centre and radius (code units) and ``region.quantity("centre")``,
        ``region.quantity("radius", "kpc", comoving=True)`` as Quantities.
        """
        from sphooc.analysis._halo_select import HaloSphere

        spheres = [f for f in self._filters if isinstance(f, HaloSphere)]
        return spheres[-1].region if spheres else None

    def group(
        self, index: int, *, subhalo: bool = False, catalogue: Any = None, species: str = "dm"
    ) -> Snapshot:
        """A group's (or subhalo's) member particles, by catalogue offsets, without a scan.

        Parameters
        ----------
        index : int
            Group (or subhalo) number.
        subhalo : bool
            Take a subhalo instead of a group.
        catalogue : optional
            As for :meth:`halo`.
        species : str
            As for :meth:`halo`.

        Returns
        -------
        Snapshot
            A lazy selection of the members.
        """
        from sphooc.analysis.halos import group_particles

        return group_particles(self, index, catalogue=catalogue, species=species,
                               subhalo=subhalo)

    def index(self, number: int) -> np.ndarray | None:
        """Rows of type ``number`` in this view (sorted), or None for all of them.

        Parameters
        ----------
        number : int
            Particle type.

        Returns
        -------
        numpy.ndarray of int64 or None
            Selected row numbers; evaluated on first call and cached.
        """
        if number not in self._indices:
            self._indices[number] = self._evaluate(number)
        return self._indices[number]

    def _evaluate(self, number: int) -> np.ndarray | None:
        if number not in self._types:
            return np.empty(0, dtype=np.int64)
        index: np.ndarray | None = None
        for position, filter_ in enumerate(self._filters):
            view = Species(self._store, number, self._filters[:position], index=index)
            if not filter_.applies_to(view):
                return np.empty(0, dtype=np.int64)
            mask = np.asarray(filter_.mask(view), dtype=bool)
            if mask.shape != (len(view),):
                raise InputError(f"filter {filter_!r} gave {mask.shape} values for {len(view)}")
            rows = np.arange(len(view), dtype=np.int64) if index is None else index
            index = rows[mask]
        return index

    def count(self, number: int) -> int:
        """Number of particles of type ``number`` in this view."""
        if number not in self._types:
            return 0
        index = self.index(number)
        return self.data.types[number].count if index is None else len(index)

    def counts(self) -> dict[int, int]:
        """Particles per type in this view, ``{type: count}``."""
        return {number: self.count(number) for number in self._types}

    def __len__(self) -> int:
        return sum(self.counts().values())

    def __getitem__(self, key: Any) -> Snapshot:
        return self.select(key)

    def close(self) -> None:
        """Close the open file handles of this snapshot (they reopen on the next read).

        Needed only before the files are rewritten in the same process: HDF5 refuses
        to open for writing a file that is open for reading.
        """
        from sphooc.analysis.io._sources import close_hdf5

        for path in self.data.files:
            close_hdf5(path)

    def __enter__(self) -> Snapshot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        counts = ", ".join(f"type {t}: {n}" for t, n in self.counts().items())
        return f"<{type(self).__name__} {self.path} ({self.format}) {counts}>"


class Species(Snapshot):
    """The view of one particle type; ``species[name]`` gives a :class:`Field`."""

    def __init__(
        self,
        store: _Store,
        number: int,
        filters: tuple[Any, ...] = (),
        index: np.ndarray | None = None,
    ):
        super().__init__(store, [number], filters)
        self.number = number
        if index is not None:
            # Given by a parent that already evaluated these filters.
            self._indices[number] = index

    def _with_filters(self, filters: tuple[Any, ...]) -> Species:
        return Species(self._store, self.number, filters)

    @property
    def rows(self) -> np.ndarray | None:
        """Selected rows of the stored arrays (sorted), or None when all are selected."""
        return self.index(self.number)

    def __len__(self) -> int:
        return self.count(self.number)

    def field_names(self) -> list[str]:
        """Names of stored and derivable fields of this type."""
        from sphooc.analysis import derived

        ptype = self.data.types.get(self.number)
        if ptype is None:
            return []
        names = list(ptype.fields) + list(ptype.aliases)
        names += [n for n in derived.DERIVED if n not in names and derived.can_derive(self, n)]
        return names

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._spec(name, required=False) is not None

    def _spec(self, name: str, required: bool = True) -> FieldSpec | None:
        from sphooc.analysis import derived

        ptype = self.data.types.get(self.number)
        if ptype is not None:
            if name in ptype.fields:
                return ptype.fields[name]
            if name in ptype.aliases:
                return ptype.fields[ptype.aliases[name]]
            key = (self.number, name)
            if key in self._store.extra_fields:
                return self._store.extra_fields[key]
            spec = derived.derive(self, name)
            if spec is not None:
                self._store.extra_fields[key] = spec
                return spec
        if not required:
            return None
        if ptype is None:
            raise UnknownNameError(
                f"snapshot {self.path}: no particles of type {self.number}, so no field "
                f"{name!r} (types present: {sorted(self.data.types)})"
            )
        from sphooc.analysis._suggest import did_you_mean

        names = self.field_names()
        reason = derived.why_not(self, name)
        hint = "" if reason else did_you_mean(name, names)
        raise UnknownNameError(
            f"snapshot {self.path}: particle type {self.number} has no field {name!r}"
            f"{reason}{hint} (fields: {', '.join(names) or 'none'})"
        )

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str) and not looks_like_expression(key):
            return Field(self, key, self._spec(key))
        return self.select(key)

    def iter_chunks(
        self, names: Sequence[str], block_rows: int | None = None
    ) -> Iterator[dict[str, np.ndarray]]:
        """Yield the selected rows of several fields together, chunk by chunk.

        Parameters
        ----------
        names : sequence of str
            Field names.
        block_rows : int, optional
            Rows per chunk (about 8 MiB of the widest field by default).

        Yields
        ------
        dict of str to numpy.ndarray
            Code-unit values of each field for the same rows.
        """
        fields = [self[name] for name in names]
        if fields and self.rows is None:
            # Every row, in order: one pass over the files, read ahead of use.
            for _, _, arrays in _scan(self, [f.spec.source for f in fields], block_rows):
                yield dict(zip(names, arrays, strict=True))
            return
        if block_rows is None:
            block_rows = min(_block_rows_for(f.spec.source) for f in fields) if fields else 1
        iterators = [f.iter_blocks(block_rows) for f in fields]
        for blocks in zip(*iterators, strict=True):
            yield {name: block[2] for name, block in zip(names, blocks, strict=True)}

    def __repr__(self) -> str:
        return f"<Species type {self.number} of {self.path}: {len(self)} particles>"


class Field(LazyColumn):
    """One field of one particle type of a snapshot view, read lazily.

    ``np.asarray(field)`` gives the stored values (code units) of the selected rows;
    :meth:`to` gives an astropy Quantity in physical units.
    """

    # Numpy arithmetic on a Field would read it silently; comparisons build masks.
    __array_ufunc__ = None

    def __init__(self, species: Species, name: str, spec: FieldSpec):
        self.species = species
        self.name = name
        self.spec = spec

    @property
    def field_unit(self) -> FieldUnit:
        """Code unit and scale-factor / little-h exponents."""
        return self.spec.unit

    @property
    def dtype(self) -> np.dtype:
        """Element type of the stored values."""
        return self.spec.source.dtype

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the selected rows."""
        return (len(self.species), *self.spec.source.shape[1:])

    def _cosmology(self) -> tuple[float, float]:
        return self.species.scale_factor, self.species.hubble

    @property
    def managed(self) -> Any:
        """The :class:`ooc.ManagedArray` over every stored row of this field."""
        return self.species._store.array(self.species.number, self.spec)

    def _read(self, rows: np.ndarray | slice) -> np.ndarray:
        return np.asarray(self.managed[rows])

    def values(self) -> np.ndarray:
        """Stored values of the selected rows (code units), as one numpy array."""
        index = self.species.rows
        if index is None:
            return self.managed.to_numpy()
        return self._read(index)

    def __getitem__(self, key: Any) -> np.ndarray:
        """Rows of the selection by int, slice, index array or boolean mask (code units)."""
        index = self.species.rows
        count = len(self.species)
        if isinstance(key, slice):
            start, stop, step = key.indices(count)
            if step == 1 and index is None:
                return self._read(slice(start, max(start, stop)))
            positions = np.arange(start, stop, step, dtype=np.int64)
        elif isinstance(key, int | np.integer):
            positions = np.array([key], dtype=np.int64)
        else:
            positions = np.asarray(key)
            if positions.dtype == bool:
                if positions.shape != (count,):
                    raise BadIndexError(
                        f"boolean index of shape {positions.shape} for {count} rows of {self.name}"
                    )
                positions = np.flatnonzero(positions)
            elif positions.ndim != 1 or not np.issubdtype(positions.dtype, np.integer):
                raise BadIndexError(f"field {self.name} takes an int, slice or 1-D index array")
            positions = positions.astype(np.int64)
        positions = np.where(positions < 0, positions + count, positions)
        if positions.size and (positions.min() < 0 or positions.max() >= count):
            raise BadIndexError(f"index out of range for {count} rows of {self.name}")
        rows = positions if index is None else index[positions]
        order = np.argsort(rows, kind="stable")
        out = np.empty((len(rows), *self.spec.source.shape[1:]), dtype=self.dtype)
        out[order] = self._read(rows[order])
        return out[0] if isinstance(key, int | np.integer) else out

    def iter_blocks(self, block_rows: int | None = None) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield the selected rows chunk by chunk, without keeping them resident.

        Parameters
        ----------
        block_rows : int, optional
            Rows per chunk; the managed array's own blocks for an unfiltered field.

        Yields
        ------
        (int, int, numpy.ndarray)
            ``start, stop`` positions in the selection and the code-unit values. On an
            unfiltered field the array is a buffer of a one-pass scan
            (:func:`ooc.scan.scan`, read ahead of use): valid until the next step (copy
            it to keep it).
        """
        index = self.species.rows
        if index is None:
            for start, stop, (rows,) in _scan(self.species, [self.spec.source], block_rows):
                yield start, stop, rows
            return
        step = block_rows or _block_rows_for(self.spec.source)
        for start in range(0, len(index), step):
            stop = min(start + step, len(index))
            yield start, stop, self._read(index[start:stop])

    def _compare(self, op: str, other: Any) -> Mask:
        return Mask(
            Compare(op, FieldRef(self.name), as_operand(other)),
            number=self.species.number,
            data=self.species.data,
        )

    def __lt__(self, other: Any) -> Mask:
        return self._compare("<", other)

    def __le__(self, other: Any) -> Mask:
        return self._compare("<=", other)

    def __gt__(self, other: Any) -> Mask:
        return self._compare(">", other)

    def __ge__(self, other: Any) -> Mask:
        return self._compare(">=", other)

    def __eq__(self, other: Any) -> Mask:  # type: ignore[override]
        return self._compare("==", other)

    def __ne__(self, other: Any) -> Mask:  # type: ignore[override]
        return self._compare("!=", other)

    __hash__ = object.__hash__

    def __repr__(self) -> str:
        return (
            f"<Field {self.name} of type {self.species.number}: shape {self.shape}, "
            f"{self.dtype}, unit {self.spec.unit}>"
        )


def load(
    path: str | Path,
    manager: Any = None,
    catalogue: Any = None,
    *,
    code_units: CodeUnits | None = None,
    box_size: float | None = None,
    mean_molecular_weight: float | None = None,
    hubble: float | None = None,
    periodic: bool | None = None,
) -> Snapshot:
    """Open a snapshot; only headers and layouts are read.

    Parameters
    ----------
    path : str or Path
        A file of the snapshot (any file of a multi-file set) or the set's stem. The
        format (Gadget/SWIFT HDF5, Gadget binary format 1 or 2, either byte order) is
        detected from the content.
    manager : ooc.MemoryManager, optional
        Memory manager for the field arrays; the process default when omitted.
    catalogue : str, Path or object, optional
        A halo catalogue to attach (``snapshot.catalogue``); loaded with
        :func:`analysis.io.catalogue.load_catalogue` when given as a path.
    code_units : CodeUnits, optional
        Code units of Gadget binary files (default kpc/h, 1e10 Msun/h, km/s).
    box_size : float, optional
        Box side in code units, overriding the header's (for Gadget ICs with
        ``BoxSize`` 0); makes the snapshot periodic unless ``periodic=False``. When a
        cosmological header has BoxSize 0 and this is not given, the box is read from a
        ``parameters-usedvalues`` or ``*.param`` file next to the snapshot, with a
        :class:`HeaderWarning` saying so (or that the box is treated as open).
    mean_molecular_weight : float, optional
        Mean molecular weight for ``Temperature`` when the gas has no
        ``ElectronAbundance``.
    hubble : float, optional
        Little h, overriding the header's (HubbleParam 0 in Gadget ICs is otherwise
        taken from a parameter file next to the snapshot, or assumed 1, with a
        :class:`HeaderWarning`).
    periodic : bool, optional
        Whether the box is periodic, overriding the header (True needs a box).

    Returns
    -------
    Snapshot
        A view of every particle type.
    """
    data = read_snapshot_data(path, code_units)
    apply_header_overrides(data, hubble=hubble, box_size=box_size, periodic=periodic)
    if mean_molecular_weight is not None and not mean_molecular_weight > 0:
        raise InputError(f"mean_molecular_weight must be positive, got {mean_molecular_weight}")
    snapshot = Snapshot(_Store(data, manager, mean_molecular_weight))
    snapshot._store.catalogue = _attach_catalogue(catalogue, snapshot)
    return snapshot


def species_of_data(
    data: SnapshotData,
    number: int,
    filters: Sequence[Any] = (),
    *,
    manager: Any = None,
    mean_molecular_weight: float | None = None,
) -> Species:
    """A species view over a reader's :class:`analysis.io.SnapshotData`, no file opened.

    Parameters
    ----------
    data : SnapshotData
        What a reader (or a caller building a view of some rows) describes.
    number : int
        Particle type.
    filters : sequence of Filter
        Selection filters, applied in order.
    manager : ooc.MemoryManager, optional
        Manager of the field arrays; the process default when omitted.
    mean_molecular_weight : float, optional
        As for :func:`load`.

    Returns
    -------
    Species
        The view.
    """
    return Species(_Store(data, manager, mean_molecular_weight), int(number), tuple(filters))


def _attach_catalogue(catalogue: Any, snapshot: Snapshot) -> Any:
    if catalogue is None:
        return None
    if isinstance(catalogue, str | Path):
        # The catalogue reader lives beside the snapshot readers (analysis.io.catalogue).
        from sphooc.analysis.io import catalogue as catalogue_io

        catalogue = catalogue_io.load_catalogue(catalogue)
    if getattr(catalogue, "hubble", 0.0) is None:
        # AHF's halo files give no h or cosmology: the snapshot's are the run's.
        catalogue.hubble = snapshot.hubble
        cosmology = snapshot.cosmology
        if cosmology is not None:
            catalogue.parameters.update({"Omega0": cosmology.Om0,
                                         "OmegaLambda": cosmology.Ode0})
    return catalogue
