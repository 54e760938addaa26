"""Figures of maps: images with a colour bar, physical axes, natural units and redshift.

A figure keeps one map pixel per image pixel (or an integer number of image pixels per
map pixel for small maps) up to ``max_pixels`` per side; larger maps are shown as block
means, unless ``max_pixels=None``. The colours are made as bytes and drawn strip of rows
by strip, so a figure takes about 8 bytes per image pixel and 4 per map pixel, never a
float RGBA copy of the whole map; :func:`figure_bytes` gives that estimate, which the
command line checks against the memory budget before any work.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import astropy.units as u
import numpy as np

from sphooc.errors import InputError
from sphooc.ooc.atomic import atomic_output

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "FIGURE_SUFFIXES",
    "axis_label",
    "colour_label",
    "default_dpi",
    "figure_bytes",
    "figure_pixels",
    "natural_unit",
    "plot_map",
    "save_map_figure",
    "time_label",
    "unit_label",
]

#: Maps up to this many pixels per side are drawn one map pixel per image pixel.
DEFAULT_MAX_PIXELS = 2048
#: Figure formats, chosen by the output file's suffix.
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
_AXIS_NAMES = "xyz"
# Small maps are magnified by whole pixels to at least this size on screen.
_MIN_DISPLAY_PIXELS = 400
# Margins around the image, inches: left, right (colour bar), bottom, top.
_MARGINS = (1.0, 1.5, 0.75, 0.55)
# Rows colour-mapped and drawn at once: matplotlib's float32 RGBA copies of a strip of
# 2048 columns take about 6 MiB.
_TILE_ROWS = 64
# PDF and SVG keep each strip's image (RGBA, then RGB and its compressed copy) until
# the file is written: measured 6 bytes per image pixel above PNG at 2048^2.
_VECTOR_BYTES_PER_PIXEL = 8
_MPC_FROM_KPC = 1e4
_MIN_COLOURBAR_INCHES = 3.0


def _pyplot() -> Any:
    import matplotlib

    # Figures are written to files; never ask for a screen.
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def natural_unit(unit: Any) -> u.UnitBase:
    """The unit a figure states a quantity in: what an astronomer would write.

    Parameters
    ----------
    unit : astropy.units.UnitBase
        Unit of the values (any scale, e.g. ``1e10 cm2 / s2`` or ``g / cm3``).

    Returns
    -------
    astropy.units.UnitBase
        Msun/kpc^3 for densities, Msun/kpc^2 for surface densities, km^2/s^2 for
        specific energies, km/s for velocities, K for temperatures, Msun for masses,
        kpc for lengths; the unit itself for anything else.
    """
    unit = u.Unit(unit)
    for natural in (u.Msun / u.kpc**3, u.Msun / u.kpc**2, u.km**2 / u.s**2, u.km / u.s,
                    u.K, u.Msun, u.kpc):
        if unit.is_equivalent(natural):
            return natural
    return unit


def unit_label(unit: Any) -> str:
    """A unit as axis-label text: ``M$_\\odot$ kpc$^{-2}$``, ``km$^2$ s$^{-2}$``, ``K``.

    Parameters
    ----------
    unit : astropy.units.UnitBase

    Returns
    -------
    str
        Matplotlib mathtext; the empty string for dimensionless values.
    """
    unit = u.Unit(unit)
    if unit == u.dimensionless_unscaled:
        return ""
    parts = []
    scale = unit.scale
    if scale != 1.0:
        exponent = math.log10(scale)
        parts.append(f"10$^{{{exponent:g}}}$" if exponent == round(exponent) else f"{scale:g}")
    for base, power in zip(unit.bases, unit.powers, strict=True):
        name = "M$_\\odot$" if base == u.Msun else base.to_string()
        if power != 1:
            name += f"$^{{{float(power):g}}}$"
        parts.append(name)
    return " ".join(parts)


def _length_scale(extent: Sequence[float]) -> tuple[float, str]:
    """Factor from kpc and unit name for axes of this extent (Mpc above 10^4 kpc)."""
    span = max(abs(extent[1] - extent[0]), abs(extent[3] - extent[2]))
    return (1.0 / 1000.0, "Mpc") if span > _MPC_FROM_KPC else (1.0, "kpc")


def axis_label(map_: Any, index: int) -> str:
    """Label of the horizontal (``index=0``) or vertical (1) axis of a projection.

    Parameters
    ----------
    map_ : analysis.maps.Map
        A projection.
    index : int
        0 or 1.

    Returns
    -------
    str
        ``"x [kpc]"``, ``"y [Mpc]"``, or ``"x' [kpc]"`` for the axes of a rotated view.
    """
    a, b = (i for i in range(3) if i != map_.axis)
    name = _AXIS_NAMES[(a, b)[index]]
    if getattr(map_, "rotation", None) is not None:
        name += "'"
    return f"{name} [{_length_scale(map_.extent)[1]}]"


def colour_label(map_: Any) -> str:
    """Colour-bar label: the quantity and its natural unit.

    Parameters
    ----------
    map_ : analysis.maps.Map

    Returns
    -------
    str
        e.g. ``"surface density [M$_\\odot$ kpc$^{-2}$]"``, ``"Temperature [K]"``.
    """
    is_slice = getattr(map_, "info", {}).get("slice") is not None
    if map_.field == "Density":
        quantity = "density" if map_.axis is None or is_slice else "surface density"
    else:
        quantity = map_.field if map_.axis is None or is_slice else f"mass-weighted {map_.field}"
    label = unit_label(natural_unit(map_.unit))
    return f"{quantity} [{label}]" if label else quantity


def time_label(info: dict[str, Any]) -> str:
    """``"z = 0.00"`` for a cosmological snapshot, ``"t = 0.2"`` (code units) otherwise.

    Parameters
    ----------
    info : dict
        :attr:`analysis.maps.Map.info`.

    Returns
    -------
    str
        Empty when the map has no source facts.
    """
    if "redshift" not in info:
        return ""
    if info.get("cosmological"):
        return f"z = {info['redshift']:.2f}"
    return f"t = {info['time']:.4g}"


def _default_title(map_: Any) -> str:
    info = getattr(map_, "info", {})
    when = time_label(info)
    if info.get("slice") is not None:
        # A slice says where its plane is; "z" there is an axis, so spell out redshift.
        title = "gas density" if map_.field == "Density" else map_.field
        scale, unit = _length_scale(map_.extent)
        where = info["slice"] * float(map_.length_unit.to_value("kpc")) * scale
        name = _AXIS_NAMES[map_.axis] + ("'" if getattr(map_, "rotation", None) is not None
                                         else "")
        if when.startswith("z = "):
            when = "redshift " + when[4:]
        return f"{title} at {name} = {where:.4g} {unit}" + (f", {when}" if when else "")
    title = "gas" if map_.field == "Density" else map_.field
    return f"{title} ({map_.method})" + (f", {when}" if when else "")


def figure_pixels(shape: Sequence[int], max_pixels: int | None = DEFAULT_MAX_PIXELS,
                  ) -> tuple[int, int, int]:
    """How a map of ``shape`` is drawn: block size, and image pixels per map pixel.

    Parameters
    ----------
    shape : (int, int)
        Map pixels.
    max_pixels : int or None
        Most image pixels per side for one map pixel each; None: every pixel.

    Returns
    -------
    block : int
        Map pixels per side averaged into one drawn pixel (1: full resolution).
    magnify : int
        Image pixels per side of one drawn pixel (more than 1 only for small maps).
    side : int
        Image pixels along the map's longer side.
    """
    longest = max(int(shape[0]), int(shape[1]))
    if max_pixels is not None and max_pixels < 1:
        raise InputError(f"max_pixels must be positive, got {max_pixels}")
    block = 1 if max_pixels is None else max(1, math.ceil(longest / max_pixels))
    drawn = math.ceil(longest / block)
    magnify = max(1, math.ceil(_MIN_DISPLAY_PIXELS / drawn))
    return block, magnify, drawn * magnify


def default_dpi(shape: Sequence[int], max_pixels: int | None = DEFAULT_MAX_PIXELS) -> float:
    """Image pixels per inch by default: text keeps its size against the map.

    Parameters
    ----------
    shape : (int, int)
        Map pixels.
    max_pixels : int or None
        As for :func:`figure_pixels`.

    Returns
    -------
    float
        The drawn map's longer side over 7 inches, between 100 and 200.
    """
    side = figure_pixels(shape, max_pixels)[2]
    return float(min(max(side / 7.0, 100.0), 200.0))


def figure_bytes(shape: Sequence[int], dpi: float | None = None,
                 max_pixels: int | None = DEFAULT_MAX_PIXELS, suffix: str = ".png") -> int:
    """Estimated memory of drawing a map of ``shape`` (bytes), the map not counted.

    Parameters
    ----------
    shape : (int, int)
        Map pixels.
    dpi : float, optional
        Image pixels per inch (default :func:`default_dpi`).
    max_pixels : int or None
        As for :func:`figure_pixels`.
    suffix : str
        The figure's format (``.png``, ``.pdf``, ``.svg``).

    Returns
    -------
    int
        8 bytes per pixel of the whole figure (the canvas and its encoded copy), 4 per
        drawn map pixel (its colours) and the float32 RGBA copies matplotlib makes of
        one strip of rows; for PDF and SVG, which hold every strip's image until the
        file is written, 8 more per drawn image pixel.
    """
    block, magnify, _ = figure_pixels(shape, max_pixels)
    if dpi is None:
        dpi = default_dpi(shape, max_pixels)
    drawn_a, drawn_b = math.ceil(shape[0] / block), math.ceil(shape[1] / block)
    width = drawn_a * magnify + (_MARGINS[0] + _MARGINS[1]) * dpi
    height = max(drawn_b * magnify, _MIN_COLOURBAR_INCHES * dpi) + (
        _MARGINS[2] + _MARGINS[3]) * dpi
    strip = 3 * 16 * drawn_a * magnify * _TILE_ROWS * magnify
    vector = _VECTOR_BYTES_PER_PIXEL * drawn_a * drawn_b * magnify**2 if suffix.lower() in (
        ".pdf", ".svg") else 0
    return int(8 * width * height + 4 * drawn_a * drawn_b + strip + vector)


def _block_means(values: np.ndarray, block: int) -> np.ndarray:
    """Means over ``block x block`` pixels (ragged blocks at the far edges)."""
    if block == 1:
        return values
    starts_a = np.arange(0, values.shape[0], block)
    starts_b = np.arange(0, values.shape[1], block)
    out = np.empty((len(starts_a), len(starts_b)))
    counts_b = np.diff(np.append(starts_b, values.shape[1]))
    for row, start in enumerate(starts_a):
        rows = np.asarray(values[start:start + block], dtype=np.float64)
        sums = np.add.reduceat(rows.sum(axis=0), starts_b)
        out[row] = sums / (counts_b * len(rows))
    return out


def _range(values: np.ndarray, positive: bool) -> tuple[float, float] | None:
    """Smallest and largest finite (and, if asked, positive) value, row tile by tile."""
    low, high = np.inf, -np.inf
    for start in range(0, values.shape[0], _TILE_ROWS):
        tile = np.asarray(values[start:start + _TILE_ROWS], dtype=np.float64)
        good = np.isfinite(tile) & (tile > 0) if positive else np.isfinite(tile)
        if good.any():
            low = min(low, float(tile.min(where=good, initial=np.inf)))
            high = max(high, float(tile.max(where=good, initial=-np.inf)))
    return (low, high) if low <= high else None


def _norm(values: np.ndarray, log: bool, vmin: float | None, vmax: float | None) -> Any:
    from matplotlib.colors import LogNorm, Normalize

    found = _range(values, positive=log)
    if log:
        top = vmax if vmax is not None else (found[1] if found else 1.0)
        bottom = vmin if vmin is not None else (
            max(found[0], top * 1e-6) if found else top * 1e-6
        )
        if vmin is None and vmax is None and 0 < bottom == top:
            bottom = top / 10.0  # a constant map
        if not 0 < bottom < top:
            raise InputError(f"log colour scale needs 0 < vmin < vmax, got {bottom:g}, {top:g}")
        return LogNorm(vmin=bottom, vmax=top)
    bottom = vmin if vmin is not None else (found[0] if found else 0.0)
    top = vmax if vmax is not None else (found[1] if found else 1.0)
    if not bottom < top:
        top = bottom + 1.0
    return Normalize(vmin=bottom, vmax=top)


def _strips(values: np.ndarray, norm: Any, cmap: Any, log: bool) -> Any:
    """Opaque RGBA bytes of ``values.T`` (rows = vertical axis), strip of rows by strip.

    Yields ``(first_row, colours)``. Matplotlib resamples each image it draws through
    float32 RGBA copies; strips keep those copies small. Blank pixels (not finite, or
    <= 0 on a log scale) are white: an opaque image skips matplotlib's alpha passes.
    """
    n_b = values.shape[1]
    for start in range(0, n_b, _TILE_ROWS):
        tile = np.array(values[:, start:start + _TILE_ROWS].T, dtype=np.float64)
        blank = ~np.isfinite(tile)
        if log:
            blank |= tile <= 0
        tile[blank] = norm.vmin
        colours = cmap(norm(tile), bytes=True)
        colours[blank] = 255
        colours[..., 3] = 255
        yield start, colours


def plot_map(
    map_: Any,
    ax: Any = None,
    *,
    log: bool | None = None,
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: str = "magma",
    title: str | None = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    colorbar: bool = True,
    cax: Any = None,
    fill: bool = False,
) -> tuple[Any, Any]:
    """Draw a projected :class:`analysis.maps.Map` on matplotlib axes.

    Parameters
    ----------
    map_ : analysis.maps.Map
        A projection (2D map).
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure when omitted.
    log : bool, optional
        Logarithmic colour scale (pixels <= 0 are left blank); default: logarithmic
        for densities, linear when the map has values <= 0.
    vmin, vmax : float, optional
        Colour limits in the map's natural unit (see :func:`natural_unit`); by default
        the map's range (at most 10^6 in log scale).
    cmap : str
        Matplotlib colour map.
    title : str, optional
        Axes title; by default the field, method and redshift (or time).
    max_pixels : int or None
        Maps with more pixels per side are drawn as block means (see
        :func:`figure_pixels`); None draws every pixel.
    colorbar : bool
        Add a colour bar labelled with the quantity and its unit.
    cax : matplotlib.axes.Axes, optional
        Axes for the colour bar (default: taken from ``ax``).
    fill : bool
        Fill the axes box (whose shape the caller made that of the region) instead of
        keeping equal axis scales by shrinking it.

    Returns
    -------
    image : matplotlib.image.AxesImage
        The first strip of the image (maps are drawn as strips of rows, each an
        ``AxesImage``: see ``ax.images``).
    colorbar : matplotlib.colorbar.Colorbar or None
    """
    import matplotlib as mpl

    plt = _pyplot()
    if map_.axis is None:
        raise InputError("plot_map draws projections; project a 3D grid first")
    if not hasattr(map_.values, "unit"):
        raise InputError("plot_map draws maps held in memory; this one is out of core")
    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    unit = natural_unit(map_.unit)
    factor = float((1.0 * map_.unit).to_value(unit))
    block, _, _ = figure_pixels(map_.values.shape, max_pixels)
    raw = map_.values.value
    values = _block_means(raw, block)
    if factor != 1.0:
        values = values * factor
    if log is None:
        found = _range(values, positive=False)
        log = found is not None and found[0] >= 0 and found[1] > 0
    colours = mpl.colormaps[cmap] if isinstance(cmap, str) else cmap
    norm = _norm(values, log, vmin, vmax)
    extent = map_.extent
    scale, _ = _length_scale(extent)
    extent = tuple(e * scale for e in extent)
    step = (extent[3] - extent[2]) / values.shape[1]
    image = None
    for start, strip in _strips(values, norm, colours, log):
        bounds = (extent[0], extent[1], extent[2] + start * step,
                  extent[2] + (start + len(strip)) * step)
        drawn = ax.imshow(strip, origin="lower", extent=bounds, interpolation="nearest",
                          aspect="auto" if fill else "equal")
        image = drawn if image is None else image
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel(axis_label(map_, 0))
    ax.set_ylabel(axis_label(map_, 1))
    ax.set_title(title if title is not None else _default_title(map_))
    bar = None
    if colorbar:
        mappable = mpl.cm.ScalarMappable(norm=norm, cmap=colours)
        where = {"cax": cax} if cax is not None else {"ax": ax}
        bar = ax.figure.colorbar(mappable, label=colour_label(map_), **where)
    return image, bar


def _check_figure_path(path: Path) -> None:
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        raise InputError(f"figure {path}: expected a suffix among {', '.join(FIGURE_SUFFIXES)}")


def save_map_figure(
    maps: Sequence[Any],
    path: str | Path,
    *,
    titles: Sequence[str] | None = None,
    log: bool | None = None,
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: str = "magma",
    dpi: float | None = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
) -> Path:
    """Write one or more maps side by side to a figure (PNG, PDF or SVG by suffix).

    Each map gets an image area of exactly its drawn pixels (see
    :func:`figure_pixels`) at ``dpi``, so a PNG shows one map pixel per image pixel.

    Parameters
    ----------
    maps : sequence of analysis.maps.Map
        Projections to draw, left to right.
    path : str or Path
        Output file; ``.png``, ``.pdf`` or ``.svg``. Written under a temporary name
        and renamed when complete.
    titles : sequence of str, optional
        One title per map (default: field, method, redshift).
    log, vmin, vmax, cmap, max_pixels
        As for :func:`plot_map`.
    dpi : float, optional
        Image pixels per inch, which sets the size of text against the map (default
        :func:`default_dpi` of the largest map).

    Returns
    -------
    Path
        The file written.
    """
    plt = _pyplot()
    path = Path(path)
    _check_figure_path(path)
    if dpi is None:
        dpi = max(default_dpi(m.values.shape, max_pixels) for m in maps)
    if not dpi > 0:
        raise InputError(f"dpi must be positive, got {dpi}")
    if titles is not None and len(titles) != len(maps):
        raise InputError(f"titles: {len(titles)} for {len(maps)} maps")
    left, right, bottom, top = _MARGINS
    sizes = []
    for map_ in maps:
        block, magnify, _ = figure_pixels(map_.values.shape, max_pixels)
        across, up = (math.ceil(n / block) * magnify / dpi for n in map_.values.shape)
        # Square pixels map one to one; others keep the region's shape on paper.
        extent = map_.extent
        pixel_aspect = ((extent[3] - extent[2]) / map_.values.shape[1]) / (
            (extent[1] - extent[0]) / map_.values.shape[0])
        sizes.append((across, up * pixel_aspect))
    width = sum(w + left + right for w, _ in sizes)
    # The colour bar (and its label) is at least 3 inches tall, beside thin maps too.
    inner = max(max(h for _, h in sizes), _MIN_COLOURBAR_INCHES)
    height = inner + bottom + top
    figure = plt.figure(figsize=(width, height), dpi=dpi)
    # PDF and SVG would composite the strips into one image of the whole map first,
    # through float RGBA copies at full resolution (20 bytes per pixel more than PNG,
    # bench/figure_memory.py); each strip goes into the file as an image of its own.
    figure.suppressComposite = True
    try:
        offset = 0.0
        for index, (map_, (w, h)) in enumerate(zip(maps, sizes, strict=True)):
            # Image edges on whole pixels, so that map pixels fall on image pixels.
            low = round((bottom + 0.5 * (inner - h)) * dpi) / dpi
            ax = figure.add_axes(((offset + left) / width, low / height, w / width,
                                  h / height))
            cax = figure.add_axes(((offset + left + w + 0.12) / width, bottom / height,
                                   0.18 / width, inner / height))
            plot_map(map_, ax, log=log, vmin=vmin, vmax=vmax, cmap=cmap,
                     title=None if titles is None else titles[index], max_pixels=max_pixels,
                     cax=cax, fill=True)
            offset += left + w + right
        # Written under a temporary name and renamed: a failure leaves no truncated
        # image and the old one as it was.
        with atomic_output(path) as temporary:
            figure.savefig(temporary, dpi=dpi)
    finally:
        plt.close(figure)
    return path

