"""The info, project, grid and demo commands, end to end on a small synthetic snapshot."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import astropy.units as u
import numpy as np
import pytest

from sphooc import analysis, mapper, ooc
from sphooc.analysis.cli import main
from sphooc.analysis.maps import grid, project
from sphooc.analysis.synthetic import clumpy_snapshot, write_with_sph_estimates


def _write(path: Path, **overrides: object) -> Path:
    particles = clumpy_snapshot(4000, 3000, n_halos=4, seed=7)
    return write_with_sph_estimates(path, dataclasses.replace(particles, **overrides), 32)


@pytest.fixture(scope="module")
def snapshot_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("cli") / "snapshot_000.hdf5")


def test_info_lists_types_fields_and_units(snapshot_file: Path, capsys) -> None:
    assert main(["info", str(snapshot_file)]) == 0
    text = capsys.readouterr().out
    assert "type 0 (gas): 4000 particles" in text
    assert "type 1 (dark matter): 3000 particles" in text
    assert "Coordinates" in text and "kpc a^1 h^-1" in text
    assert "Temperature" in text


def test_project_npy_conserves_mass_of_periodic_box(snapshot_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "map.npy"
    assert main(["project", str(snapshot_file), "--resolution", "64", "--out", str(out)]) == 0
    values = np.load(out)  # Msun / kpc^2, physical
    snap = analysis.load(snapshot_file)
    box = snap.box_size_quantity.to_value("kpc")
    total = values.sum() * (box[0] / 64) * (box[1] / 64)
    expected = snap.gas["Masses"].to("Msun").value.sum()
    assert total == pytest.approx(expected, rel=1e-10)


def test_project_png_fits_zarr(snapshot_file: Path, tmp_path: Path) -> None:
    from astropy.io import fits

    from sphooc.mapper.zarr_io import open_grid

    for suffix in (".png", ".fits", ".zarr"):
        out = tmp_path / f"map{suffix}"
        args = ["project", str(snapshot_file), "--resolution", "32", "--axis", "x",
                "--out", str(out)]
        assert main(args) == 0
        assert out.exists()
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with fits.open(tmp_path / "map.fits") as hdus:
        header = hdus[0].header
        assert u.Unit(header["BUNIT"]) == u.Msun / u.kpc**2
        assert header["CTYPE1"] == "Y" and header["CTYPE2"] == "Z"
        assert hdus[0].data.shape == (32, 32)
        fits_values = np.array(hdus[0].data).T
    stored = np.asarray(open_grid(tmp_path / "map.zarr")[...])
    np.testing.assert_allclose(stored, fits_values, rtol=1e-12)


def test_weighted_map_of_constant_field_is_that_constant(tmp_path: Path) -> None:
    path = _write(tmp_path / "constant.hdf5", internal_energy=np.full(4000, 300.0))
    snap = analysis.load(path)
    result = project(snap.gas, "InternalEnergy", resolution=32)
    covered = result.values.value[result.values.value > 0]
    assert covered.size > 0.9 * 32 * 32
    np.testing.assert_allclose(covered, 300.0, rtol=1e-10)


def test_grid_out_of_core_equals_in_core(snapshot_file: Path, tmp_path: Path) -> None:
    from sphooc.mapper.zarr_io import open_grid

    out = tmp_path / "grid.zarr"
    args = ["grid", str(snapshot_file), "--resolution", "32", "--out", str(out),
            "--memory-limit", "256KiB"]
    assert main(args) == 0
    store = open_grid(out)
    assert u.Unit(store.attrs["unit"]) == u.Msun / u.kpc**3
    stored = np.asarray(store[...])
    snap = analysis.load(snapshot_file)
    code = mapper.grid(np.asarray(snap.gas["Coordinates"]), np.asarray(snap.gas["SmoothingLength"]),
                       np.asarray(snap.gas["Masses"]), box=[(0, 10_000)] * 3, shape=32,
                       periodic=True)
    length = snap.gas["Coordinates"].quantity_of(np.ones(1))[0]
    mass = snap.gas["Masses"].quantity_of(np.ones(1))[0]
    scale = float((mass / length**3).to_value(u.Msun / u.kpc**3))
    np.testing.assert_allclose(stored, code * scale, rtol=1e-12)
    with ooc.MemoryManager("64MiB") as roomy:  # main() set a small default budget
        in_core = grid(snap.gas, resolution=32, manager=roomy)
    assert in_core.in_core and abs(in_core.mass_error) < 1e-12
    # The same budget really keeps the grid out of core (slabs in a ManagedArray); the
    # snapshot's manager is the default for its maps.
    with ooc.MemoryManager("256KiB") as manager:
        result = grid(analysis.load(snapshot_file, manager=manager).gas, resolution=32)
        assert not result.in_core and isinstance(result.values, ooc.ManagedArray)
        assert manager.stats()["blocks"] > 1  # the grid's slabs live in this manager
        # The particles were read under it too (a one-pass scan, nothing kept).
        assert manager.stats()["source_bytes_read"] >= 3 * 4 * len(snap.gas)
        # One protocol in core and out of core; the mass check is made out of core too.
        np.testing.assert_allclose(result.to_numpy(), code * scale, rtol=1e-12)
        np.testing.assert_allclose(result.sum().value, in_core.sum().value, rtol=1e-12)
        assert result.shape == in_core.shape == (32, 32, 32) and result.dtype == np.float64
        assert np.isfinite(result.mass_error)
        assert abs(result.mass_error - in_core.mass_error) <= 1e-12
        rows = [stop - start for start, stop, _ in result.iter_blocks()]
        assert len(rows) > 1 and sum(rows) == 32


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["project", "missing.hdf5", "--out", "m.png"], "missing.hdf5"),
        (["project", "{snap}", "--out", "m.gif"], "--out"),
        (["project", "{snap}", "--out", "m.png", "--box", "1", "0", "0", "1", "0", "1"], "--box"),
        (["project", "{snap}", "--out", "m.png", "--method", "magic"], "method"),
        (["project", "{snap}", "--out", "m.png", "--field", "Nonexistent"], "Nonexistent"),
        (["grid", "{snap}", "--out", "g.png"], "--out"),
    ],
)
def test_bad_input_is_one_clear_error(snapshot_file: Path, tmp_path: Path, capsys, args,
                                      message) -> None:
    argv = [a.replace("{snap}", str(snapshot_file)) for a in args]
    argv = [str(tmp_path / a) if a.endswith((".png", ".gif")) else a for a in argv]
    assert main(argv) == 1
    error = capsys.readouterr().err
    assert message in error
    assert not list(tmp_path.glob("m.*")) and not list(tmp_path.glob("g.*"))


@pytest.mark.slow
def test_demo_console_script_writes_what_it_promises(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    run = subprocess.run(
        [sys.executable, "-m", "sphooc", "demo", "--out", str(out), "--resolution", "64"],
        capture_output=True, text=True, timeout=600, check=False,
    )
    assert run.returncode == 0, run.stderr
    assert "mass error of the snsb map" in run.stdout
    snsb_error = float(run.stdout.split("mass error of the snsb map:")[1].split()[0])
    assert abs(snsb_error) < 1e-10
    for name in ("snapshot_000.hdf5", "gas_density.png", "gas_temperature.fits",
                 "halo_0_dm_profile.csv", "gas_kinetic_spectrum.csv"):
        assert (out / name).exists(), name
    # The demo's manager removes its swap files.
    assert not [p for p in out.rglob("*") if "swap" in p.name]


def test_project_reports_progress_off_a_terminal(snapshot_file: Path, tmp_path: Path,
                                                 capsys, monkeypatch) -> None:
    monkeypatch.setenv("SPHOOC_PROGRESS_INTERVAL", "0")  # a line at every chunk
    out = tmp_path / "map.npy"
    assert main(["project", str(snapshot_file), "--resolution", "32", "--out", str(out)]) == 0
    lines = capsys.readouterr().err.splitlines()
    progress = [line for line in lines if line.startswith("project: ") and "ETA" in line]
    assert progress, lines
    assert re.fullmatch(r"project: 4,000 / 4,000 particles \(100 %\), \S+ particles/s, "
                        r"ETA \d+ s", progress[-1])
    assert re.fullmatch(r"project: done, 4,000 particles in \d+ s \(\S+ particles/s\)",
                        lines[-1])
    # Two passes (mass, then mass times the field) for a mass-weighted mean.
    assert main(["grid", str(snapshot_file), "--field", "InternalEnergy", "--resolution", "8",
                 "--out", str(tmp_path / "grid.npy")]) == 0
    assert "grid: done, 8,000 particles in" in capsys.readouterr().err


def test_no_progress_and_library_calls_are_quiet(snapshot_file: Path, tmp_path: Path,
                                                 capsys, monkeypatch) -> None:
    monkeypatch.setenv("SPHOOC_PROGRESS_INTERVAL", "0")
    out = tmp_path / "map.npy"
    assert main(["project", str(snapshot_file), "--resolution", "32", "--out", str(out),
                 "--no-progress"]) == 0
    assert "particles" not in capsys.readouterr().err
    snap = analysis.load(snapshot_file)
    project(snap.gas, resolution=16)
    grid(snap.gas, resolution=8)
    assert capsys.readouterr().err == ""
    project(snap.gas, resolution=16, progress=True)
    assert "project: done, 4,000 particles" in capsys.readouterr().err


def test_power_reports_progress_unless_told_not_to(snapshot_file: Path, tmp_path: Path,
                                                   capsys, monkeypatch) -> None:
    monkeypatch.setenv("SPHOOC_PROGRESS_INTERVAL", "0")
    out = tmp_path / "power.csv"
    assert main(["power", str(snapshot_file), "--resolution", "16", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert re.search(r"power: [\d,]+ / 12,000 particles \(\d+ %\), \S+ particles/s, ETA", err)
    assert "power: done, 12,000 particles in" in err  # three velocity components
    assert main(["power", str(snapshot_file), "--resolution", "16", "--out", str(out),
                 "--no-progress"]) == 0
    assert "particles" not in capsys.readouterr().err


@pytest.mark.parametrize(("command", "resolution"), [("project", "24"), ("grid", "12")])
@pytest.mark.parametrize("strip_bytes", [1, 8 << 20])
def test_fits_written_in_strips_reads_back_exactly(snapshot_file: Path, tmp_path: Path,
                                                   monkeypatch, command, resolution,
                                                   strip_bytes) -> None:
    # The FITS data is written strip by strip from the map's own array (no whole copy);
    # one plane per strip or all at once, astropy reads the same values and a valid file.
    from astropy.io import fits

    from sphooc.analysis import output

    monkeypatch.setattr(output, "_FITS_STRIP_BYTES", strip_bytes)
    stem = tmp_path / command
    for suffix in (".fits", ".npy"):
        assert main([command, str(snapshot_file), "--resolution", resolution,
                     "--out", f"{stem}{suffix}"]) == 0
    expected = np.load(f"{stem}.npy")
    assert (tmp_path / f"{command}.fits").stat().st_size % 2880 == 0
    with fits.open(f"{stem}.fits") as hdus:
        hdus.verify("exception")
        assert hdus[0].header["NAXIS"] == expected.ndim
        np.testing.assert_array_equal(np.array(hdus[0].data).T, expected)
