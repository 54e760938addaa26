"""Options shared by ``sphooc project`` and ``sphooc grid``."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from sphooc.errors import InputError
from sphooc.mapper.snsb import method_help

__all__ = ["add_dask_options", "add_mapping_options", "check_dask_options",
           "check_mapping_options", "check_species_options", "dask_client", "field_of",
           "levels_option", "parse_box", "species_of"]



def add_mapping_options(parser: argparse.ArgumentParser, default_resolution: int,
                        with_method: bool = True) -> None:
    """Add the field, method, kernel, box, species and resolution options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    default_resolution : int
        Default cells (pixels) per side.
    with_method : bool
        Add ``--method`` (not for slices, which interpolate).
    """
    parser.add_argument("snapshot", help="snapshot file (any file of a multi-file set)")
    parser.add_argument("--field", default="Density",
                        help="Density (mass per area/volume, default) or any field, mapped "
                        "as its mass-weighted mean (e.g. Temperature)")
    parser.add_argument("--resolution", type=int, default=default_resolution,
                        help=f"cells per side (default {default_resolution})")
    if with_method:
        parser.add_argument("--method", default="snsb", help=method_help())
        parser.add_argument("--levels", default="auto",
                            help="grid levels of snsb/sph/broadened: 'auto' (default) "
                            "deposits large kernels on coarser levels (bounded cost, exact "
                            "mass), 1 the exact single-level map, N at most N levels")
        parser.add_argument("--tolerance", type=float, default=1e-3,
                            help="target relative L1 difference of the multi-level map from "
                            "the single-level one (default 1e-3; larger is faster)")
    parser.add_argument("--kernel", default=None,
                        help="SPH kernel (default: the snapshot's, cubic_spline for Gadget)")
    parser.add_argument("--box", type=float, nargs=6, default=None,
                        metavar=("X0", "X1", "Y0", "Y1", "Z0", "Z1"),
                        help="region in the snapshot's Coordinates units (default: the "
                        "periodic box, or the particles' extent); in a periodic box it may "
                        "cross or lie beyond the edges: particles are mapped from their "
                        "periodic images nearest the region")
    parser.add_argument("--species", default="gas",
                        help="gas (default), dm, stars, bh or a type number; types without "
                        "smoothing lengths get SPH estimates")


def add_dask_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--scheduler`` and ``--workers``: make the map on a Dask cluster.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    """
    group = parser.add_argument_group(
        "dask", "make the map on a Dask cluster: each worker reads its own rows of the files")
    where = group.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running Dask scheduler, e.g. tcp://host:8786 "
                       "(its workers must see the snapshot files)")
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="start a local Dask cluster of N worker processes for this run")


def dask_client(args: argparse.Namespace) -> Any:
    """The client of ``--scheduler`` / ``--workers`` for a ``with`` block (None: in process).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options (``scheduler``, ``workers``).

    Returns
    -------
    contextlib.AbstractContextManager
        Yields a ``distributed.Client`` (connected, or of a LocalCluster closed after
        the block), or None without either option.
    """
    import contextlib

    from sphooc.analysis._dask_snapshot import connected, local_cluster

    if args.workers is not None:
        return local_cluster(args.workers)
    if args.scheduler is not None:
        return connected(args.scheduler)
    return contextlib.nullcontext()


def check_dask_options(args: argparse.Namespace) -> None:
    """Refuse a bad ``--workers`` / ``--scheduler`` before any work."""
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler is not None and not args.scheduler.strip():
        raise InputError("--scheduler: give the scheduler's address, e.g. tcp://host:8786")
    if args.workers is not None or args.scheduler is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise InputError(
                "--scheduler and --workers need the 'distributed' package "
                "(pip install distributed)") from None


def levels_option(value: str | int) -> str | int:
    """``--levels``: ``"auto"`` or an int >= 1, checked."""
    from sphooc.mapper.multilevel import check_levels

    if value == "auto":
        return value
    try:
        levels = int(value)
    except (TypeError, ValueError):
        raise InputError(f"--levels must be 'auto' or an int >= 1, got {value!r}") from None
    try:
        check_levels(levels)
    except InputError:
        raise InputError(f"--levels must be 'auto' or an int >= 1, got {value!r}") from None
    return levels


def parse_box(values: list[float] | None) -> np.ndarray | None:
    """``--box X0 X1 Y0 Y1 Z0 Z1`` as a (3, 2) array, checked; None when not given."""
    if values is None:
        return None
    box = np.asarray(values, dtype=np.float64).reshape(3, 2)
    if not np.all(np.isfinite(box)) or np.any(box[:, 1] <= box[:, 0]):
        raise InputError(f"--box: every upper bound must exceed its lower bound, got {values}")
    return box


def check_mapping_options(args: argparse.Namespace, out: Any, ndim: int) -> np.ndarray | None:
    """Check the mapping options before any work; returns the parsed ``--box``.

    Also configures the memory budget (``--memory-limit``, ``--swap-dir``); the checks
    that need the snapshot follow in :func:`check_species_options`.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of ``project`` (``ndim=2``) or ``grid`` (``ndim=3``).
    out : pathlib.Path
        The checked output path.
    ndim : int
        Dimensions of the result.

    Returns
    -------
    numpy.ndarray or None
        The box, shape (3, 2), or None.

    Raises
    ------
    sphooc.errors.InputError
        Naming the option that is wrong.
    """
    from sphooc.analysis.commands._common import apply_memory_option
    from sphooc.analysis.io._files import first_file
    from sphooc.mapper._checks import check_kernel
    from sphooc.mapper.multilevel import check_tolerance
    from sphooc.mapper.snsb import check_method

    first_file(args.snapshot)  # a missing snapshot is named first
    box = parse_box(args.box)
    if args.resolution < 1:
        raise InputError(f"--resolution must be positive, got {args.resolution}")
    for option, check, value in (("--method", check_method, args.method),
                                 ("--kernel", check_kernel, args.kernel)):
        if value is not None:
            try:
                check(value)
            except (ValueError, KeyError) as error:
                raise InputError(f"{option}: {error}") from None
    if hasattr(args, "levels"):
        args.levels = levels_option(args.levels)
        try:
            check_tolerance(args.tolerance)
        except InputError as error:
            raise InputError(f"--tolerance: {error}") from None
    apply_memory_option(args)
    return box


def check_species_options(args: argparse.Namespace, species: Any, out: Any, ndim: int) -> None:
    """The checks that need the opened snapshot, still before any particle is read.

    ``--field`` must be a scalar field of the species, and a map that does not fit the
    memory budget must go to a ``.zarr`` store.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options (``field``, ``resolution``).
    species : analysis.Species
        The particles to map.
    out : pathlib.Path
        The checked output path.
    ndim : int
        Dimensions of the result.

    Raises
    ------
    sphooc.errors.InputError, sphooc.errors.UnknownNameError
        Naming the option that is wrong.
    """
    from sphooc import ooc
    from sphooc.analysis.maps import check_mapped_field
    from sphooc.mapper.gridder import fits_in_core

    check_mapped_field(species, args.field)
    shape = (args.resolution,) * ndim
    limit = int(ooc.get_manager().limit)
    if out.suffix.lower() != ".zarr" and not fits_in_core(shape, limit):
        raise InputError(
            f"--out {out}: a {'x'.join(map(str, shape))} map "
            f"({ooc.format_size(8 * int(np.prod(shape)))}) does not fit the memory budget "
            f"of {ooc.format_size(limit)}; write it to .zarr or raise --memory-limit"
        )


def species_of(snapshot: Any, name: str) -> Any:
    """The species view named by ``--species`` ("did you mean ...?" when misspelt)."""
    from sphooc.errors import UnknownNameError

    try:
        return snapshot.view(name)
    except UnknownNameError as error:
        raise InputError(f"--species: {error}") from None


def field_of(species: Any, name: str) -> Any:
    """The field named by ``--field`` ("did you mean ...?" when misspelt)."""
    from sphooc.errors import UnknownNameError

    try:
        return species[name]
    except UnknownNameError as error:
        raise InputError(f"--field: {error}") from None
