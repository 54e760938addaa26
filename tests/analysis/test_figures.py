"""Figures worth publishing: pixels, labels, options, formats, FITS keywords, budget."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import astropy.units as u
import matplotlib.image as mpimg
import numpy as np
import pytest

from sphooc import analysis
from sphooc.analysis.cli import main
from sphooc.analysis.maps import Map, project
from sphooc.analysis.plot import (
    axis_label,
    colour_label,
    figure_bytes,
    natural_unit,
    save_map_figure,
    unit_label,
)

LCDM = Path("gadget4_lcdm_gas") / "snapshot_004.hdf5"


def _map(values: np.ndarray, *, field: str = "Density", unit: u.UnitBase = u.Msun / u.kpc**2,
         side: float = 1000.0, rotation: np.ndarray | None = None) -> Map:
    # Square pixels: the box's sides are in the ratio of the map's.
    height = side * values.shape[1] / values.shape[0]
    return Map(values=u.Quantity(values, unit), field=field,
               box=np.array([[0.0, side], [0.0, height], [0.0, side]]), axis=2,
               length_unit=1.0 * u.kpc, unit=unit, method="snsb", kernel="cubic_spline",
               rotation=rotation,
               info={"redshift": 0.5, "time": 1 / 1.5, "cosmological": True, "hubble": 0.7,
                     "snapshot": "snap.hdf5", "box_size": [side] * 3})


def test_labels_are_the_intended_strings() -> None:
    assert unit_label(u.Msun / u.kpc**3) == "M$_\\odot$ kpc$^{-3}$"
    assert unit_label(u.km**2 / u.s**2) == "km$^{2}$ s$^{-2}$"
    assert natural_unit(u.Unit("1e10 cm2 / s2")) == u.km**2 / u.s**2
    assert natural_unit(u.g / u.cm**3) == u.Msun / u.kpc**3
    density = _map(np.ones((4, 4)))
    assert colour_label(density) == "surface density [M$_\\odot$ kpc$^{-2}$]"
    assert axis_label(density, 0) == "x [kpc]" and axis_label(density, 1) == "y [kpc]"
    assert axis_label(_map(np.ones((4, 4)), side=5e4), 0) == "x [Mpc]"
    assert axis_label(_map(np.ones((4, 4)), rotation=np.eye(3)), 1) == "y' [kpc]"
    energy = _map(np.ones((4, 4)), field="InternalEnergy", unit=u.km**2 / u.s**2)
    assert colour_label(energy) == "mass-weighted InternalEnergy [km$^{2}$ s$^{-2}$]"
    cut = _map(np.ones((4, 4)), unit=u.Msun / u.kpc**3)
    cut.info["slice"] = 250.0
    assert colour_label(cut) == "density [M$_\\odot$ kpc$^{-3}$]"


@pytest.mark.slow
def test_map_energy_values_are_in_km2_s2(shared_data: Path) -> None:
    gas = analysis.load(shared_data / LCDM).gas
    result = project(gas, "InternalEnergy", resolution=16)
    assert result.unit == u.km**2 / u.s**2
    assert result.info["redshift"] == pytest.approx(0.0, abs=1e-6)


def test_one_map_pixel_per_image_pixel(tmp_path: Path) -> None:
    checker = np.where((np.add.outer(np.arange(600), np.arange(500)) % 2) == 0, 1.0, 100.0)
    path = save_map_figure([_map(checker)], tmp_path / "checker.png", cmap="gray")
    image = mpimg.imread(path)[..., :3]
    # The map's colours are pure black (1) and pure white (100) in gray. A pixel that
    # starts a 2x2 checker (both neighbours differ, the diagonal agrees) lies in the map:
    # no text or colour bar draws that pattern.
    white = np.all(image > 0.999, axis=2)
    dark = np.all(image < 0.001, axis=2)
    known = white | dark
    corner = (known[:-1, :-1] & known[1:, :-1] & known[:-1, 1:] & known[1:, 1:]
              & (dark[:-1, :-1] != dark[1:, :-1]) & (dark[:-1, :-1] != dark[:-1, 1:])
              & (dark[:-1, :-1] == dark[1:, 1:]))
    rows, columns = np.nonzero(corner)
    top, left = rows.min(), columns.min()
    bottom, right = rows.max() + 1, columns.max() + 1
    # The axes frame covers the outermost map pixels; the checker spans all the rest...
    assert 597 <= right - left + 1 <= 600 and 497 <= bottom - top + 1 <= 500
    # ...with no pixel doubled or dropped: any resampling would break the alternation.
    inside = dark[top:bottom + 1, left:right + 1]
    parity = np.add.outer(np.arange(inside.shape[0]), np.arange(inside.shape[1])) % 2 == 0
    assert np.array_equal(inside, parity) or np.array_equal(inside, ~parity)
    assert known[top:bottom + 1, left:right + 1].all()


def test_large_maps_are_drawn_as_block_means(tmp_path: Path) -> None:
    values = np.ones((4100, 8))
    path = save_map_figure([_map(values)], tmp_path / "wide.png", max_pixels=2048, dpi=100)
    assert mpimg.imread(path).shape[1] < 2048 + 300
    assert figure_bytes((4100, 8), 100, None) > figure_bytes((4100, 8), 100, 2048)


def test_map_plot_and_repr_png() -> None:
    import matplotlib.pyplot as plt

    result = _map(np.arange(1.0, 17.0).reshape(4, 4))
    image, bar = result.plot(cmap="viridis", vmin=2.0, vmax=10.0)
    assert bar.ax.get_ylabel() == "surface density [M$_\\odot$ kpc$^{-2}$]"
    assert image.axes.get_xlabel() == "x [kpc]"
    assert image.axes.get_title() == "gas (snsb), z = 0.50"
    assert bar.mappable.norm.vmin == 2.0 and bar.mappable.norm.vmax == 10.0
    plt.close(image.figure)
    assert result._repr_png_()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_figure_options_and_formats(shared_data: Path, tmp_path: Path, capsys) -> None:
    from astropy.io import fits

    snapshot = str(shared_data / LCDM)
    common = ["project", snapshot, "--resolution", "64"]
    for suffix, magic in ((".pdf", b"%PDF"), (".svg", b"<?xml")):
        out = tmp_path / f"map{suffix}"
        assert main([*common, "--cmap", "viridis", "--vmin", "1e5", "--vmax", "1e7",
                     "--title", "my title", "--out", str(out)]) == 0
        assert out.read_bytes().startswith(magic)
    assert b"my title" in (tmp_path / "map.svg").read_bytes()
    out = tmp_path / "map.png"
    assert main([*common, "--linear", "--dpi", "150", "--out", str(out)]) == 0
    assert mpimg.imread(out).shape[1] > 64
    fits_path = tmp_path / "map.fits"
    assert main([*common, "--out", str(fits_path)]) == 0
    with fits.open(fits_path) as hdus:
        header = hdus[0].header
    assert header["REDSHIFT"] == pytest.approx(0.0, abs=1e-6)
    assert header["HUBBLE"] == pytest.approx(0.7)
    assert header["BOXSIZE"] == pytest.approx(50000.0)
    assert header["SNAPSHOT"] == "snapshot_004.hdf5"
    assert header["METHOD"] == "snsb" and header["KERNEL"] == "cubic_spline"
    # The cosmology keywords come from the snapshot's astropy cosmology.
    cosmology = analysis.load(snapshot).cosmology
    assert header["H0"] == pytest.approx(cosmology.H0.value, rel=1e-12)
    assert header["OMEGAM"] == pytest.approx(cosmology.Om0, rel=1e-12)
    assert header["OMEGAL"] == pytest.approx(cosmology.Ode0, rel=1e-12)
    capsys.readouterr()
    for bad, message in ((["--cmap", "nonesuch"], "--cmap"),
                         (["--vmin", "5", "--vmax", "1"], "--vmin"),
                         (["--log", "--vmin", "-1"], "--vmin"),
                         (["--dpi", "0"], "--dpi")):
        assert main([*common, *bad, "--out", str(out)]) == 1
        assert message in capsys.readouterr().err


def test_full_resolution_beyond_the_budget_is_refused_first(shared_data: Path, tmp_path: Path,
                                                            capsys) -> None:
    args = ["project", str(shared_data / LCDM), "--resolution", "8192", "--memory-limit",
            "64MiB", "--full-resolution", "--out", str(tmp_path / "big.png")]
    assert main(args) == 1
    assert "--full-resolution" in capsys.readouterr().err
    assert not (tmp_path / "big.png").exists()


def _peak_mib(arguments: list[str]) -> float:
    """Peak RSS of ``python -m sphooc ...`` in a fresh process, MiB."""
    script = ("import resource, subprocess, sys; "
              "result = subprocess.run([sys.executable, '-m', 'sphooc', *sys.argv[1:]]); "
              "assert result.returncode == 0; "
              "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    done = subprocess.run([sys.executable, "-c", script, *arguments], capture_output=True,
                          text=True, check=True)
    return int(done.stdout.split()[-1]) / 1024


@pytest.fixture(scope="module")
def map_command_npy_peak(shared_data: Path, tmp_path_factory) -> float:
    """Peak RSS (MiB) of the same 2048^2 map command written as ``.npy`` (no figure)."""
    out = tmp_path_factory.mktemp("npy") / "big.npy"
    return _peak_mib(["project", str(shared_data / LCDM), "--resolution", "2048",
                      "--memory-limit", "64MiB", "--out", str(out)])


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg"])
def test_figure_of_a_2048_map_stays_within_the_budget(shared_data: Path, tmp_path: Path,
                                                      map_command_npy_peak: float,
                                                      suffix: str) -> None:
    # What the figure adds to the map command: drawing a 2048^2 map at full resolution
    # (PNG) or as strips (PDF, SVG) costs at most the 64 MiB budget more than writing
    # the same map as .npy. The command's own peak against the budget is checked per
    # command in test_reliability_budget.py.
    out = tmp_path / f"big{suffix}"
    peak = _peak_mib(["project", str(shared_data / LCDM), "--resolution", "2048",
                      "--memory-limit", "64MiB", "--out", str(out)])
    assert peak <= map_command_npy_peak + 64, (peak, map_command_npy_peak)
    if suffix == ".png":
        # At full resolution: 2048 x 2048 map pixels in the image.
        height, width = mpimg.imread(out).shape[:2]
        assert width >= 2048 and height >= 2048
    else:
        head = out.read_bytes()[:5]
        assert head == (b"%PDF-" if suffix == ".pdf" else b"<?xml")
