"""Figure options shared by the commands that draw maps (``project``, ``slice``)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from sphooc.errors import InputError

__all__ = ["add_figure_options", "figure_options"]

# Block means stop at this many pixels per side (about 1 MiB of figure).
_SMALLEST_FIGURE = 64


def add_figure_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--cmap``, ``--vmin``, ``--vmax``, ``--log``/``--linear``, ``--dpi``,
    ``--title`` and ``--full-resolution``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    """
    group = parser.add_argument_group(
        "figures", "for --out .png, .pdf or .svg: one map pixel per image pixel up to "
        "2048 per side (small maps magnified by whole pixels), a colour bar in natural "
        "units and the redshift (or time) in the title"
    )
    group.add_argument("--cmap", default="magma", help="matplotlib colour map (default magma)")
    group.add_argument("--vmin", type=float, default=None,
                       help="lower colour limit, in the colour bar's unit")
    group.add_argument("--vmax", type=float, default=None,
                       help="upper colour limit, in the colour bar's unit")
    scale = group.add_mutually_exclusive_group()
    scale.add_argument("--log", dest="log", action="store_const", const=True, default=None,
                       help="logarithmic colours (default for maps without values <= 0)")
    scale.add_argument("--linear", dest="log", action="store_const", const=False,
                       help="linear colours")
    group.add_argument("--dpi", type=float, default=None,
                       help="image pixels per inch: the size of text against the map "
                       "(default: the map's side over 7 inches, from 100 to 200)")
    group.add_argument("--title", default=None,
                       help="figure title (default: field, method and redshift or time)")
    group.add_argument("--full-resolution", action="store_true",
                       help="draw every map pixel however large the map (refused when the "
                       "figure would not fit the memory budget); by default maps above "
                       "2048 pixels per side, or too large for the budget, are drawn as "
                       "block means")


def figure_options(args: argparse.Namespace, out: Path, shape: tuple[int, int],
                   limit: int) -> dict[str, Any]:
    """The :func:`analysis.plot.save_map_figure` options of a command, checked.

    Called before any work: the figure's memory (:func:`analysis.plot.figure_bytes`)
    must fit the memory budget; without ``--full-resolution`` the map is drawn as block
    means small enough to fit.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.
    out : Path
        The output file (options apply to figures only; an empty dict otherwise).
    shape : (int, int)
        Map pixels.
    limit : int
        Memory budget, bytes.

    Returns
    -------
    dict
        Keyword arguments for :func:`analysis.output.write_map`.
    """
    from matplotlib import colormaps

    from sphooc.analysis.plot import DEFAULT_MAX_PIXELS, FIGURE_SUFFIXES, figure_bytes

    if out.suffix.lower() not in FIGURE_SUFFIXES:
        return {}
    if args.cmap not in colormaps:
        raise InputError(f"--cmap: unknown colour map {args.cmap!r} (e.g. magma, viridis, "
                         "inferno, cividis, gray)")
    if args.dpi is not None and not (math.isfinite(args.dpi) and args.dpi > 0):
        raise InputError(f"--dpi must be positive, got {args.dpi}")
    for name in ("vmin", "vmax"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise InputError(f"--{name} must be finite, got {value}")
    if args.vmin is not None and args.vmax is not None and not args.vmin < args.vmax:
        raise InputError(f"--vmin {args.vmin:g} must be below --vmax {args.vmax:g}")
    if args.log and args.vmin is not None and args.vmin <= 0:
        raise InputError(f"--vmin must be positive with --log, got {args.vmin:g}")
    longest = max(shape)
    suffix = out.suffix.lower()
    dpi = args.dpi
    if args.full_resolution:
        max_pixels = None
        if dpi is None and figure_bytes(shape, None, None, suffix) > limit:
            dpi = 100.0  # smaller text before refusing
        need = figure_bytes(shape, dpi, None, suffix)
        if need > limit:
            raise InputError(
                f"--full-resolution: a figure of {shape[0]}x{shape[1]} map pixels needs about "
                f"{need / 2**20:.0f} MiB, above the memory budget of {limit / 2**20:.0f} "
                "MiB; raise --memory-limit, or leave --full-resolution out to draw block means"
            )
    else:
        block = first = math.ceil(longest / DEFAULT_MAX_PIXELS)
        if dpi is None and figure_bytes(shape, None, math.ceil(longest / block), suffix) > limit:
            dpi = 100.0  # smaller text before fewer pixels
        while figure_bytes(shape, dpi, math.ceil(longest / block), suffix) > limit:
            if math.ceil(longest / block) <= _SMALLEST_FIGURE:
                need = figure_bytes(shape, dpi, math.ceil(longest / block), suffix)
                print(f"figure: about {need / 2**20:.1f} MiB even at {_SMALLEST_FIGURE} "
                      f"pixels per side, above the memory budget of {limit / 2**20:.2f} MiB")
                break
            block += 1
        max_pixels = math.ceil(longest / block)
        if block > 1:
            reason = (f"above {DEFAULT_MAX_PIXELS} pixels per side" if block == first
                      else "to fit the memory budget")
            print(f"figure: the {shape[0]}x{shape[1]} map is drawn as {block}x{block} block "
                  f"means ({reason}); --full-resolution draws every pixel")
    return {"cmap": args.cmap, "vmin": args.vmin, "vmax": args.vmax, "log": args.log,
            "dpi": dpi, "max_pixels": max_pixels,
            "titles": None if args.title is None else [args.title]}
