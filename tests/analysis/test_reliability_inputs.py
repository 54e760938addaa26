"""Bad analysis inputs give messages, not raw Python errors."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from sphooc import analysis
from sphooc.analysis.cli import main
from sphooc.analysis.halos import fof
from sphooc.errors import InputError


@pytest.mark.parametrize(("box_size", "message"), [
    ([1, 2, 3], "needs a cubic box"),
    ("fifty", "must be a number"),
    (float("nan"), "positive length"),
])
def test_fof_box_size_is_checked(box_size, message):
    positions = np.random.default_rng(0).uniform(0, 1, (500, 3))
    with pytest.raises(InputError, match=message):
        fof(positions, box_size=box_size)
    assert len(fof(positions, box_size=[1, 1, 1], min_members=2)) >= 0


@pytest.mark.parametrize(("expression", "message"), [
    ("Density > 10**10**10", "cannot be computed"),
    ("Density > 1 / 0", "cannot be computed"),
    ("Density > " + "+".join(["1"] * 20000), "nested too deeply"),
    ("-" * 20000 + "Density > 0", "nested too deeply"),
])
def test_hostile_selections_are_input_errors(snapshot, expression, message):
    gas = analysis.load(snapshot).gas
    with pytest.raises(InputError, match=message):
        len(gas[expression])


def test_nan_velocities_in_power_name_the_field(snapshot, tmp_path, capsys):
    with h5py.File(snapshot, "r+") as f:
        velocities = f["PartType0/Velocities"]
        first = velocities[0]
        first[1] = np.nan
        velocities[0] = first
    assert main(["power", str(snapshot), "--resolution", "8",
                 "--out", str(tmp_path / "pw.csv")]) == 1
    error = capsys.readouterr().err
    assert "field Velocities of the gas particles contains NaN" in error


@pytest.mark.slow
def test_power_beyond_the_budget_is_computed_out_of_core(snapshot, tmp_path, capsys):
    # 32^3 needs about 4 MiB in memory; under 256 KiB the grid and FFT go out of core.
    outputs = {}
    for limit in ("256KiB", "1GiB"):
        out = tmp_path / f"pw-{limit}.csv"
        assert main(["power", str(snapshot), "--resolution", "32", "--memory-limit", limit,
                     "--out", str(out)]) == 0, capsys.readouterr().err
        outputs[limit] = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(outputs["256KiB"], outputs["1GiB"], rtol=1e-10)


def test_nan_velocities_out_of_core_are_named(snapshot, tmp_path, capsys):
    with h5py.File(snapshot, "r+") as f:
        velocities = f["PartType0/Velocities"]
        last = velocities[-1]
        last[2] = np.inf
        velocities[-1] = last
    assert main(["power", str(snapshot), "--resolution", "32", "--memory-limit", "256KiB",
                 "--out", str(tmp_path / "pw.csv")]) == 1
    assert "field Velocities of the gas particles contains NaN" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S.hdf5"]
