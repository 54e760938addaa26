"""``sphooc halos``: friends-of-friends groups of a snapshot, written as a catalogue."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from sphooc.analysis.commands._common import (
    add_memory_option,
    add_progress_option,
    add_snapshot_options,
    apply_memory_option,
    load_snapshot,
)
from sphooc.errors import InputError

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sphooc halos``.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``sphooc`` sub-command registry.
    """
    parser = subparsers.add_parser(
        "halos",
        help="find friends-of-friends halos and write a group catalogue",
        description="Link particles of one species into friends-of-friends groups (out of "
        "core by slabs when the positions exceed the memory budget) and write the groups "
        "in the Gadget-4 fof_tab layout (Group/GroupLen, GroupMass, GroupPos) with the "
        "group number of every particle (Particles/GroupNumber).",
    )
    parser.add_argument("snapshot", help="snapshot file (any file of a multi-file set)")
    parser.add_argument("--out", required=True, help="output catalogue, .hdf5")
    parser.add_argument("--linking-length", type=float, default=0.2,
                        help="linking length in units of the mean inter-particle separation "
                        "(default 0.2), or in code length units with --absolute")
    parser.add_argument("--absolute", action="store_true",
                        help="the linking length is in code length units")
    parser.add_argument("--min-members", type=int, default=32,
                        help="smallest group kept (default 32)")
    parser.add_argument("--species", default="dm", help="species to link (default dm)")
    add_snapshot_options(parser, temperature=False)
    add_memory_option(parser)
    add_progress_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``sphooc halos``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Returns
    -------
    int
        Exit status.
    """
    from sphooc.analysis.halos import fof
    from sphooc.ooc.atomic import check_output_target

    out = Path(args.out)
    if out.suffix not in (".hdf5", ".h5"):
        raise InputError(f"--out must end in .hdf5 or .h5, got {out}")
    try:
        check_output_target(out)
    except OSError as error:
        raise type(error)(f"--out {error}") from None
    if not math.isfinite(args.linking_length) or args.linking_length <= 0:
        raise InputError(f"--linking-length must be finite and positive, got "
                         f"{args.linking_length}")
    if args.min_members < 1:
        raise InputError(f"--min-members must be at least 1, got {args.min_members}")
    apply_memory_option(args)
    snapshot = load_snapshot(args)
    catalogue = fof(snapshot, args.linking_length, min_members=args.min_members,
                    relative=not args.absolute, species=args.species,
                    progress=not args.no_progress)
    catalogue.write(out)
    length = catalogue.quantity("linking_length", "kpc")
    print(f"{len(catalogue)} groups of >= {args.min_members} {args.species} particles "
          f"(linking length {catalogue.linking_length:.4g} code units = {length:.4g} "
          f"physical, {catalogue.n_slabs} slab(s)); z = {snapshot.redshift:.4g}, "
          f"h = {snapshot.hubble:.4g}")
    shown = min(5, len(catalogue))
    if shown:
        has_masses = catalogue.units is not None and catalogue.units.mass is not None
        masses = catalogue.quantity("masses", "Msun")[:shown] if has_masses else None
        centres = catalogue.quantity("centres", "kpc")[:shown]
        print(f"  {'group':>5} {'particles':>9} {'mass [Msun]' if has_masses else 'mass':>12} "
              f"  centre [kpc] (physical)")
        for index in range(shown):
            mass = masses[index].value if masses is not None else catalogue.masses[index]
            centre = ", ".join(f"{x:.6g}" for x in centres[index].value)
            print(f"  {index:>5} {catalogue.lengths[index]:>9} {mass:>12.5g}   ({centre})")
    print(f"wrote {out}")
    return 0
