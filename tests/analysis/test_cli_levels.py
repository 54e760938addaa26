"""``--levels`` and ``--tolerance`` of ``sphooc project`` / ``sphooc grid``, and maps.project."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sphooc import analysis
from sphooc.analysis.cli import main
from sphooc.analysis.synthetic import clumpy_snapshot, write_with_sph_estimates

# The snapshot fixture estimates smoothing lengths (seconds, more on a busy machine).
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def snapshot_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("levels") / "snapshot_000.hdf5"
    return write_with_sph_estimates(path, clumpy_snapshot(3000, 0, n_halos=3, seed=5), 32)


def test_levels_and_tolerance_reach_the_map(snapshot_file: Path, tmp_path: Path) -> None:
    maps = {}
    for name, options in (("single", ["--levels", "1"]), ("auto", []),
                          ("loose", ["--tolerance", "3e-2"])):
        out = tmp_path / f"{name}.npy"
        assert main(["project", str(snapshot_file), "--resolution", "256", "--out", str(out),
                     *options]) == 0
        maps[name] = np.load(out)
    single = maps["single"]
    for name in ("auto", "loose"):
        assert maps[name].sum() == pytest.approx(single.sum(), rel=1e-12)
    assert not np.array_equal(maps["auto"], maps["loose"])
    assert np.abs(maps["loose"] - single).sum() <= 3e-2 * single.sum()
    in_python = analysis.maps.project(analysis.load(snapshot_file).gas, resolution=256,
                                      levels=1)
    np.testing.assert_allclose(in_python.to_numpy(), single, rtol=1e-12)


@pytest.mark.parametrize(("option", "value"), [("--levels", "0"), ("--levels", "some"),
                                               ("--tolerance", "2"), ("--tolerance", "0")])
def test_bad_levels_or_tolerance_is_one_clear_error(snapshot_file: Path, tmp_path: Path, capsys,
                                                    option: str, value: str) -> None:
    out = tmp_path / "m.npy"
    assert main(["project", str(snapshot_file), "--out", str(out), option, value]) == 1
    assert option in capsys.readouterr().err
    assert not out.exists()
