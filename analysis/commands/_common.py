"""Options shared by every sub-command."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from sphooc.errors import InputError

__all__ = [
    "add_memory_option",
    "add_snapshot_options",
    "apply_memory_option",
    "check_memory_limit",
    "check_out_option",
    "load_snapshot",
]


def check_out_option(value: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """Check the ``--out`` option before any work is done.

    Parameters
    ----------
    value : str
        The option's value, an output file.
    suffixes : tuple of str, optional
        Accepted suffixes (default: every map format of :mod:`sphooc.analysis.output`).

    Returns
    -------
    Path
        The output path.

    Raises
    ------
    sphooc.errors.InputError
        Naming ``--out``, when the suffix is not accepted or the directory is missing.
    """
    from sphooc.analysis.output import MAP_SUFFIXES, check_output_path

    try:
        return check_output_path(value, MAP_SUFFIXES if suffixes is None else suffixes)
    except InputError as error:
        raise InputError(f"--out: {error}") from None


def add_memory_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--memory-limit`` and ``--swap-dir`` to a sub-command parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    """
    parser.add_argument(
        "--memory-limit",
        default=None,
        help="memory budget for out-of-core data, e.g. 512MiB or 2GB "
        "(default: $SPHOOC_MEMORY_LIMIT or a quarter of the machine's RAM)",
    )
    parser.add_argument(
        "--swap-dir",
        default=None,
        help="directory for swap files (default: $SPHOOC_SWAP_DIR or the system temp dir)",
    )


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--no-progress`` to a sub-command whose work can take long.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    """
    parser.add_argument(
        "--no-progress", action="store_true",
        help="no progress report on stderr (by default a bar on a terminal, else a line "
        "with particles done, rate and ETA every $SPHOOC_PROGRESS_INTERVAL s, default 15)",
    )


def check_memory_limit(value: str, option: str = "--memory-limit") -> int:
    """The budget given on the command line in bytes; an empty or zero one is refused.

    Parameters
    ----------
    value : str
        The option's text, e.g. ``"512MiB"``.
    option : str
        The option's name, for the message.

    Returns
    -------
    int
        Bytes, > 0.

    Raises
    ------
    sphooc.errors.InputError
        When ``value`` is not a size or is zero.
    """
    from sphooc import ooc

    limit = ooc.parse_size(value.strip(), option)
    if limit <= 0:
        raise InputError(f"{option} must be more than 0 bytes, got {value!r}")
    return limit


def apply_memory_option(args: argparse.Namespace) -> None:
    """Configure the process-wide default memory manager from the parsed options.

    Both options are checked first: a budget that is not a size (an empty string
    included) or a swap directory that does not exist is refused before any work.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments carrying ``memory_limit`` and ``swap_dir``.

    Raises
    ------
    sphooc.errors.InputError
        When ``--memory-limit`` is not a positive size or ``--swap-dir`` not a directory.
    """
    import os

    from sphooc import ooc

    kwargs: dict[str, object] = {}
    if getattr(args, "memory_limit", None) is not None:
        kwargs["limit"] = check_memory_limit(args.memory_limit)
    if getattr(args, "swap_dir", None) is not None:
        if not os.path.isdir(args.swap_dir):
            raise InputError(f"--swap-dir {args.swap_dir!r} is not a directory")
        kwargs["swap_dir"] = args.swap_dir
    if kwargs:
        ooc.configure(**kwargs)


def add_snapshot_options(parser: argparse.ArgumentParser, temperature: bool = True) -> None:
    """Add ``--hubble``, ``--box-size`` and (for commands that may map or profile
    Temperature) ``--mean-molecular-weight``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    temperature : bool
        Add ``--mean-molecular-weight``.
    """
    group = parser.add_argument_group("snapshot header", "values the header lacks or has wrong")
    group.add_argument("--hubble", type=float, default=None, metavar="H",
                       help="little h, overriding the header (Gadget ICs with HubbleParam 0 "
                       "otherwise take it from a parameter file next to the snapshot)")
    group.add_argument("--box-size", type=float, default=None, metavar="L",
                       help="periodic box side in the snapshot's Coordinates units, "
                       "overriding the header (for BoxSize 0)")
    if temperature:
        group.add_argument("--mean-molecular-weight", type=float, default=None, metavar="MU",
                           help="mean molecular weight for Temperature (default: from "
                           "ElectronAbundance when the gas has it; 0.59 ionised, 1.22 neutral "
                           "primordial gas)")


def load_snapshot(args: argparse.Namespace, **options: Any) -> Any:
    """``analysis.load`` with the snapshot options; header warnings as one line each.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options with ``snapshot`` and those of :func:`add_snapshot_options`.
    **options
        Further keyword arguments of :func:`analysis.load` (``catalogue=``).

    Returns
    -------
    analysis.Snapshot
    """
    import math
    import sys
    import warnings

    from sphooc import analysis
    from sphooc.analysis.snapshot import HeaderWarning

    for name in ("hubble", "box_size", "mean_molecular_weight"):
        value = getattr(args, name, None)
        if value is not None:
            if not (math.isfinite(value) and value > 0):
                flag = "--" + name.replace("_", "-")
                raise InputError(f"{flag} must be positive, got {value:g}")
            options[name] = value
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", HeaderWarning)
        snapshot = analysis.load(args.snapshot, **options)
    for warning in caught:
        if issubclass(warning.category, HeaderWarning):
            print(f"sphooc {args.command}: warning: {warning.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(warning.message, warning.category, warning.filename,
                                   warning.lineno)
    return snapshot
