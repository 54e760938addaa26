"""``sphooc power``: the kinetic power spectrum of a snapshot's gas velocities."""

from __future__ import annotations

import argparse

from sphooc.analysis.commands._common import (
    add_memory_option,
    add_progress_option,
    add_snapshot_options,
    apply_memory_option,
    load_snapshot,
)
from sphooc.analysis.commands._curves import check_output, loglog_png
from sphooc.errors import InputError
from sphooc.mapper.snsb import method_help

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sphooc power``.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``sphooc`` sub-command registry.
    """
    parser = subparsers.add_parser(
        "power",
        help="kinetic power spectrum of the gas velocities",
        description="Grid the velocity field of --species with a mapper method (SNSB by "
        "default; NGP/CIC/TSC windows are deconvolved), optionally unity-normalised "
        "(Price 2007), and write the shell-integrated kinetic spectrum E(k) with the "
        "3-D power P(k) (CSV) or a log-log plot with a Kolmogorov -5/3 line (PNG).",
    )
    parser.add_argument("snapshot", help="snapshot file (periodic box)")
    parser.add_argument("--out", required=True, help="output, .png or .csv")
    parser.add_argument("--resolution", type=int, default=256, help="cells per side")
    parser.add_argument("--method", default="snsb",
                        help=f"gridding method: {method_help()}")
    parser.add_argument("--unity", action="store_true",
                        help="divide by the gridded unity field (Price 2007)")
    parser.add_argument("--species", default="gas", help="species (default gas)")
    parser.add_argument("--comoving", action="store_true",
                        help="comoving k and P(k) (default physical)")
    parser.add_argument("--bins", type=int, default=None,
                        help="number of k bins (default: one per fundamental mode)")
    add_snapshot_options(parser, temperature=False)
    add_memory_option(parser)
    add_progress_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``sphooc power``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Returns
    -------
    int
        Exit status.
    """
    from sphooc.analysis.power import kinetic_power_spectrum

    out = check_output(args.out)
    if args.resolution < 2:
        raise InputError(f"--resolution must be at least 2, got {args.resolution}")
    apply_memory_option(args)
    snapshot = load_snapshot(args)
    spectrum = kinetic_power_spectrum(snapshot, args.resolution, method=args.method,
                                      unity=args.unity, species=args.species, bins=args.bins,
                                      comoving=args.comoving,
                                      progress=not args.no_progress)
    if out.suffix == ".csv":
        spectrum.write_csv(out)
    else:
        energy = spectrum.energy
        from sphooc.analysis.plot import unit_label

        loglog_png(out, spectrum.k, energy, f"k [{unit_label(spectrum.k.unit)}]",
                   f"E(k) [{unit_label(energy.unit)}]",
                   f"kinetic spectrum, {args.method}{' + unity' if args.unity else ''}, "
                   f"{args.resolution}^3", reference_slope=-5.0 / 3.0)
    frame = "comoving" if args.comoving else "physical"
    print(f"{len(spectrum.n_modes)} k bins from {spectrum.k[0]:.4g} to {spectrum.k[-1]:.4g} "
          f"({frame})")
    print(f"wrote {out}")
    return 0
