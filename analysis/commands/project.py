"""``sphooc project``: a projected map of a snapshot field."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from sphooc.analysis.commands._common import (
    add_memory_option,
    add_progress_option,
    add_snapshot_options,
    check_out_option,
    load_snapshot,
)
from sphooc.analysis.commands._figure import add_figure_options, figure_options
from sphooc.analysis.commands._mapping import (
    add_dask_options,
    add_mapping_options,
    check_dask_options,
    check_mapping_options,
    check_species_options,
    dask_client,
    species_of,
)
from sphooc.errors import BadIndexError, InputError

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sphooc project``.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``sphooc`` sub-command registry.
    """
    parser = subparsers.add_parser(
        "project",
        help="project a field along an axis onto a map (PNG, FITS, .npy or .zarr)",
        description="Project a field natively in 2D with projected SPH kernels, streaming "
        "the particles under the memory budget. Density gives the surface density; other "
        "fields their mass-weighted mean along the line of sight.",
    )
    add_mapping_options(parser, default_resolution=1024)
    parser.add_argument("--axis", default="z", choices=["x", "y", "z"],
                        help="line of sight (default z)")
    view = parser.add_argument_group("view", "any line of sight, and maps of one halo")
    view.add_argument("--los", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                      help="line of sight as a vector; the map's vertical axis is --up made "
                      "perpendicular to it (default up: z, or y when looking along z)")
    view.add_argument("--up", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                      help="the direction pointing up on a --los map")
    view.add_argument("--halo", type=int, default=None,
                      help="map a cube of side 2 R about halo N (of --catalogue, or of "
                      "friends-of-friends on the dark matter)")
    view.add_argument("--face-on", action="store_true",
                      help="with --halo: look along the angular momentum of --species "
                      "within R (a disc seen face-on)")
    view.add_argument("--edge-on", action="store_true",
                      help="with --halo: look across the angular momentum, which points up")
    view.add_argument("--catalogue", default=None,
                      help="Gadget-4/Arepo fof_subhalo_tab file for --halo")
    view.add_argument("--radius", default="Group_R_Crit200",
                      help="halo radius R for --halo: a catalogue column or a length such "
                      "as '300 kpc' (default Group_R_Crit200, from the particles if absent)")
    parser.add_argument("--out", required=True,
                        help="output file: .png, .pdf or .svg (figure), .fits, .npy or .zarr")
    add_figure_options(parser)
    add_snapshot_options(parser)
    add_memory_option(parser)
    add_dask_options(parser)
    add_progress_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``sphooc project``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Returns
    -------
    int
        Exit status.
    """
    from sphooc.analysis.maps import project
    from sphooc.analysis.output import write_map

    out = check_out_option(args.out)
    _check_view_options(args)
    box = check_mapping_options(args, out, ndim=2)
    check_dask_options(args)
    from sphooc import ooc

    figure = figure_options(args, out, (args.resolution, args.resolution),
                            int(ooc.get_manager().limit))
    snapshot = load_snapshot(args, catalogue=args.catalogue)
    species = species_of(snapshot, args.species)
    check_species_options(args, species, out, ndim=2)
    rotation, center, box = _halo_view(args, snapshot, species, box)
    with dask_client(args) as client:
        result = project(species, args.field, axis="z" if args.los else args.axis,
                         resolution=args.resolution, box=box, method=args.method,
                         kernel=args.kernel, rotation=rotation, center=center,
                         los=args.los, up=args.up, client=client, levels=args.levels,
                         tolerance=args.tolerance, progress=not args.no_progress)
    write_map(result, out, **figure)
    if result.field == "Density":
        print(f"mass on the map vs particles in the box: {result.mass_error:+.3e} relative")
    print(f"wrote {out}")
    return 0


def _check_view_options(args: argparse.Namespace) -> None:
    """Refuse contradictory view options before any work."""
    if (args.face_on or args.edge_on) and args.halo is None:
        raise InputError("--face-on and --edge-on orient the map of a halo: give --halo N")
    if args.face_on and args.edge_on:
        raise InputError("give --face-on or --edge-on, not both")
    if args.los is not None and (args.face_on or args.edge_on):
        raise InputError("--los sets the line of sight; --face-on/--edge-on choose it too")
    if args.up is not None and args.los is None:
        raise InputError("--up orients a --los map; give --los too")
    if args.los is not None and args.axis != "z":
        raise InputError("--los replaces --axis; leave --axis out")


def _halo_view(args: argparse.Namespace, snapshot: Any, species: Any,
               box: np.ndarray | None) -> tuple[Any, Any, np.ndarray | None]:
    """Rotation, rotation centre and region of a ``--halo`` map (None, None, box without)."""
    if args.halo is None:
        return None, None, box
    from sphooc.analysis.commands.profile import _radius_argument
    from sphooc.analysis.halos import edge_on, face_on, fof, halo_region

    catalogue = snapshot.catalogue
    if catalogue is None:
        catalogue = fof(snapshot, 0.2, min_members=32)
        print(f"friends-of-friends on the dark matter: {len(catalogue)} groups")
    try:
        region = halo_region(snapshot, args.halo, radius=_radius_argument(args.radius),
                             centre="shrinking_sphere", catalogue=catalogue)
    except BadIndexError as error:
        raise InputError(f"--halo: {error}") from None
    centre, radius = np.asarray(region.centre, dtype=np.float64), float(region.radius)
    if box is None:
        box = np.stack([centre - radius, centre + radius], axis=1)
    rotation = None
    if args.face_on:
        rotation = face_on(species, centre, radius)
    elif args.edge_on:
        rotation = edge_on(species, centre, radius)
    print(f"halo {args.halo}: centre {np.round(centre, 3)}, radius {radius:.5g} (code units)")
    return rotation, centre, box
