"""Writing maps and grids to files: PNG, FITS, NumPy and zarr, chosen by suffix."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sphooc.errors import InputError
from sphooc.mapper.zarr_io import is_sphooc_store, write_grid
from sphooc.ooc.atomic import atomic_output, check_output_target

__all__ = ["MAP_SUFFIXES", "check_output_path", "write_map"]

MAP_SUFFIXES = (".png", ".pdf", ".svg", ".fits", ".npy", ".zarr")
_AXIS_NAMES = "xyz"


def check_output_path(path: str | Path, suffixes: tuple[str, ...] = MAP_SUFFIXES) -> Path:
    """Validate an output path before any work is done.

    Parameters
    ----------
    path : str or Path
        Output file.
    suffixes : tuple of str
        Accepted suffixes.

    Returns
    -------
    Path
        The path.

    Raises
    ------
    sphooc.errors.InputError
        When the suffix is not accepted or the parent directory does not exist.
    FileExistsError, IsADirectoryError
        When ``path`` is a directory that is not a zarr store sphooc wrote (or a file
        where a store is to go): it is never replaced.
    """
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise InputError(f"output path {path}: expected a suffix among {', '.join(suffixes)}")
    if not path.parent.exists():
        raise InputError(f"output path {path}: directory {path.parent} does not exist")
    check_output_target(path, directory=path.suffix.lower() == ".zarr",
                        replaceable=is_sphooc_store)
    return path


def _attributes(map_: Any) -> dict[str, Any]:
    return {
        "field": map_.field,
        "unit": map_.unit.to_string(),
        "method": map_.method,
        "kernel": map_.kernel,
        "axis": None if map_.axis is None else _AXIS_NAMES[map_.axis],
        "box_code_units": np.asarray(map_.box).tolist(),
        "length_unit_kpc": float(map_.length_unit.to_value("kpc")),
    }


def _write_fits(map_: Any, path: Path) -> None:
    from astropy.io import fits

    # The map's own array, written in strips (to_numpy, or astropy's HDU, would copy it
    # whole first, outside the budget).
    values = np.asarray(map_.values.value if hasattr(map_.values, "value") else map_.values)
    header = fits.Header()
    header["SIMPLE"] = True
    header["BITPIX"] = -64
    header["NAXIS"] = values.ndim
    # FITS stores the first axis fastest: NAXIS1 runs along the first map axis.
    for number, length in enumerate(values.shape, start=1):
        header[f"NAXIS{number}"] = length
    header["EXTEND"] = True
    header["BUNIT"] = map_.unit.to_string("fits")
    mapped = [i for i in range(3) if i != map_.axis] if map_.axis is not None else [0, 1, 2]
    scale = float(map_.length_unit.to_value("kpc"))
    for number, axis in enumerate(mapped, start=1):
        low, high = map_.box[axis]
        step = (high - low) / values.shape[number - 1] * scale
        header[f"CTYPE{number}"] = _AXIS_NAMES[axis].upper()
        header[f"CUNIT{number}"] = "kpc"
        header[f"CRPIX{number}"] = 1.0
        header[f"CRVAL{number}"] = low * scale + 0.5 * step
        header[f"CDELT{number}"] = step
    header["FIELD"] = map_.field
    header["METHOD"] = (map_.method, "sphooc mapping method")
    header["KERNEL"] = (map_.kernel, "SPH kernel")
    if map_.axis is not None:
        header["LOSAXIS"] = (_AXIS_NAMES[map_.axis], "line of sight (of the view when rotated)")
    if map_.rotation is not None:
        for row in range(3):
            for column in range(3):
                header[f"ROT{row + 1}_{column + 1}"] = float(map_.rotation[row, column])
        header.add_comment("ROTi_j: rows are the view's axes in simulation coordinates")
    info = map_.info
    if "redshift" in info:
        header["SNAPSHOT"] = (Path(info["snapshot"]).name, "source snapshot file")
        header["REDSHIFT"] = (info["redshift"], "redshift of the snapshot")
        header["TIME"] = (info["time"], "header Time (scale factor if cosmological)")
        header["HUBBLE"] = (info["hubble"], "little h used for the units")
        if info.get("box_size") is not None:
            header["BOXSIZE"] = (float(info["box_size"][0]), "box side, code length units")
        cosmology = info.get("cosmology")
        if cosmology is not None:  # from the snapshot's astropy cosmology
            header["H0"] = (cosmology["H0"], "Hubble constant, km/s/Mpc")
            header["OMEGAM"] = (cosmology["Om0"], "matter density parameter today")
            header["OMEGAL"] = (cosmology["Ode0"], "dark energy density parameter today")
            if cosmology["Ob0"] is not None:
                header["OMEGAB"] = (cosmology["Ob0"], "baryon density parameter today")
    if np.isfinite(map_.mass_error):
        header["MASSERR"] = (map_.mass_error, "relative mass error of the map")
    with atomic_output(path) as temporary, open(temporary, "wb") as stream:
        stream.write(header.tostring().encode("ascii"))
        _write_fits_data(values, stream)


#: Bytes of map values converted and written at a time into a FITS file.
_FITS_STRIP_BYTES = 8 << 20


def _write_fits_data(values: np.ndarray, stream: Any) -> None:
    """Write ``values`` as FITS data (big-endian float64, first axis fastest), padded.

    Strips along the last axis (the slowest in FITS order) of about
    :data:`_FITS_STRIP_BYTES` are transposed and byte-swapped one at a time.
    """
    plane = max(1, values[..., 0].size * 8) if values.size else 1
    step = max(1, _FITS_STRIP_BYTES // plane)
    last = values.shape[-1]
    for start in range(0, last, step):
        strip = values[..., start : start + step].T
        stream.write(np.ascontiguousarray(strip, dtype=">f8").data)
    # The data unit fills whole 2880-byte blocks.
    stream.write(bytes(-(values.size * 8) % 2880))


def write_map(map_: Any, path: str | Path, **figure: Any) -> Path:
    """Write a map or grid to ``path``; the suffix picks the format.

    Parameters
    ----------
    map_ : analysis.maps.Map
        The result of :func:`analysis.maps.project` or :func:`analysis.maps.grid`.
    path : str or Path
        ``.png``, ``.pdf`` or ``.svg`` (figure with colour bar, physical axes, natural
        units and redshift; projections only), ``.fits`` (BUNIT, WCS, REDSHIFT, HUBBLE,
        BOXSIZE, SNAPSHOT, METHOD, KERNEL keywords), ``.npy`` (values in the map's unit)
        or ``.zarr`` (chunked, compressed; large grids are written slab by slab).
    **figure
        Options of :func:`analysis.plot.save_map_figure` for figures (``cmap``,
        ``vmin``, ``vmax``, ``log``, ``dpi``, ``max_pixels``, ``titles``).

    Returns
    -------
    Path
        The file written; files are written under a temporary name and renamed when
        complete (:mod:`sphooc.ooc.atomic`), so a failed or interrupted run leaves no
        half-written output and the file that was there before unchanged. An existing
        ``.zarr`` directory is replaced only when it is a store sphooc wrote.
    """
    path = check_output_path(path)
    suffix = path.suffix.lower()
    if suffix == ".zarr":
        # In core or not, the map is read block by block (its iter_blocks).
        write_grid(path, map_, attributes=_attributes(map_), overwrite=True)
        return path
    if not map_.in_core:
        raise InputError(
            f"output path {path}: the grid does not fit the memory budget; write it to .zarr"
        )
    if suffix in (".png", ".pdf", ".svg"):
        from sphooc.analysis.plot import save_map_figure

        if map_.axis is None:
            raise InputError(
                f"output path {path}: figures are for projections; use .zarr, .npy or .fits"
            )
        save_map_figure([map_], path, **figure)
    elif suffix == ".fits":
        _write_fits(map_, path)
    else:
        with atomic_output(path) as temporary:
            # The map's own array (to_numpy would copy it first).
            np.save(temporary, map_.values.value)
    return path
