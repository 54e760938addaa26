"""``sphooc grid``: a 3D grid of a snapshot field, written to zarr (or .npy / FITS)."""

from __future__ import annotations

import argparse

from sphooc.analysis.commands._common import (
    add_memory_option,
    add_progress_option,
    add_snapshot_options,
    check_out_option,
    load_snapshot,
)
from sphooc.analysis.commands._mapping import (
    add_dask_options,
    add_mapping_options,
    check_dask_options,
    check_mapping_options,
    check_species_options,
    dask_client,
    species_of,
)

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sphooc grid``.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``sphooc`` sub-command registry.
    """
    parser = subparsers.add_parser(
        "grid",
        help="grid a field in 3D (zarr store; grids may exceed the memory budget)",
        description="Deposit a field onto a 3D grid with SNSB (or another method), "
        "streaming the particles; grids larger than the memory budget are held as swapped "
        "slabs and written to zarr slab by slab.",
    )
    add_mapping_options(parser, default_resolution=256)
    parser.add_argument("--out", required=True, help="output: .zarr (any size), .npy or .fits")
    add_snapshot_options(parser)
    add_memory_option(parser)
    add_dask_options(parser)
    add_progress_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``sphooc grid``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Returns
    -------
    int
        Exit status.
    """
    from sphooc.analysis.maps import grid
    from sphooc.analysis.output import write_map

    out = check_out_option(args.out, (".zarr", ".npy", ".fits"))
    box = check_mapping_options(args, out, ndim=3)
    check_dask_options(args)
    species = species_of(load_snapshot(args), args.species)
    check_species_options(args, species, out, ndim=3)
    with dask_client(args) as client:
        result = grid(species, args.field, resolution=args.resolution, box=box,
                      method=args.method, kernel=args.kernel, client=client,
                      levels=args.levels, tolerance=args.tolerance,
                      progress=not args.no_progress)
    write_map(result, out)
    if result.field == "Density" and result.mass_error == result.mass_error:
        print(f"mass on the grid vs particles in the box: {result.mass_error:+.3e} relative")
    print(f"wrote {out}")
    return 0
