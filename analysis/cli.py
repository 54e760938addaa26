"""The ``sphooc`` command line: one sub-command per module in :mod:`analysis.commands`."""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from collections.abc import Sequence

from sphooc.analysis._signals import exit_process, run_interruptible
from sphooc.errors import SphoocError

__all__ = ["build_parser", "console_main", "main"]

# Each module defines ``add_parser(subparsers)`` which registers its sub-command and sets
# ``func`` (a callable taking the parsed namespace, returning an exit status) as default.
COMMAND_MODULES: tuple[str, ...] = (
    "sphooc.analysis.commands.demo",
    "sphooc.analysis.commands.info",
    "sphooc.analysis.commands.project",
    "sphooc.analysis.commands.slice",
    "sphooc.analysis.commands.grid",
    "sphooc.analysis.commands.halos",
    "sphooc.analysis.commands.profile",
    "sphooc.analysis.commands.power",
)


def build_parser() -> argparse.ArgumentParser:
    """Build the ``sphooc`` argument parser with every available sub-command.

    Returns
    -------
    argparse.ArgumentParser
        The top-level parser; sub-commands whose module is not present are left out.
    """
    from sphooc import __version__
    from sphooc.analysis.commands._parser import LoadFields, SuggestingParser

    parser = SuggestingParser(
        prog="sphooc",
        description="Out-of-core post-processing of SPH simulation snapshots.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--fields", action=LoadFields, metavar="FILE", default=None,
                        help="a Python file registering derived fields with "
                        "sphooc.analysis.derived_field (repeatable); their names then work "
                        "in --field and selections")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            # Only a missing command module is tolerated, never a broken import inside one.
            if error.name != name:
                raise
            continue
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``sphooc`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ``sys.argv[1:]`` when omitted.

    Returns
    -------
    int
        Process exit status (0 on success).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return run_interruptible(args.command, args.func, args)
    except (SphoocError, OSError) as error:
        # The errors sphooc raises on purpose (bad input, an exhausted memory budget or
        # swap) and files that cannot be read or written are the user's to fix: one line.
        print(f"sphooc {args.command}: error: {error}", file=sys.stderr)
        return 1
    except Exception:
        # Anything else is a bug in sphooc: show where it happened.
        traceback.print_exc()
        print(f"sphooc {args.command}: internal error (a bug in sphooc); please report it "
              "with the traceback above and the command line that caused it",
              file=sys.stderr)
        return 1


def console_main() -> None:
    """The console script ``sphooc`` and ``python -m sphooc``: :func:`main`, then exit.

    A command stopped by Ctrl-C or SIGTERM exits at once after its clean-up, without the
    interpreter's module teardown (:func:`sphooc.analysis._signals.exit_process`).
    """
    exit_process(main())


if __name__ == "__main__":
    console_main()
