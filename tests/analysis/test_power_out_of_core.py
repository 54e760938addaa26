"""Power spectra out of core: the slab/pencil FFT of a managed grid under a tiny budget
equals numpy's in-memory FFT, and the kinetic spectrum streams beyond the budget."""

from __future__ import annotations

import numpy as np
import pytest

from sphooc import analysis, ooc
from sphooc.analysis._fft_slabs import mode_rows
from sphooc.analysis.power import kinetic_power_spectrum, power_spectrum
from sphooc.errors import InputError


@pytest.fixture
def manager(tmp_path):
    made = []

    def make(limit):
        m = ooc.MemoryManager(limit, swap_dir=str(tmp_path), preemptive_fraction=0)
        made.append(m)
        return m

    yield make
    for m in made:
        m.close()


@pytest.mark.parametrize("n", [7, 12, 16])
def test_mode_rows_equal_numpy_rfftn(manager, n):
    rng = np.random.default_rng(n)
    values = rng.normal(size=(n, n, n))
    m = manager(6 * n * (n // 2 + 1) * 16)  # six planes of modes: tiles go to swap
    grid = ooc.ManagedArray.from_numpy(values, block_rows=3, manager=m)
    expected = np.fft.rfftn(values)
    seen = []
    for iy, row in mode_rows(grid):
        np.testing.assert_allclose(row, expected[:, iy, :], rtol=0, atol=1e-10 * n**3)
        seen.append(iy)
    assert sorted(seen) == list(range(n))
    assert m.stats()["swap_outs"] > 0
    assert m.stats()["peak_resident_bytes"] <= m.limit
    assert m.stats()["blocks"] == grid.n_blocks  # work buffer and tiles freed


@pytest.mark.parametrize("options", [
    {},
    {"bins": 5, "log_bins": True},
    {"window": "cic", "contrast": True, "n_particles": 1000},
    {"window": "tsc"},
])
def test_managed_grid_spectrum_equals_in_memory(manager, options):
    n = 16
    rng = np.random.default_rng(3)
    values = rng.random((n, n, n)) + 0.5
    m = manager("64KiB")  # the grid alone is 32 KiB, its modes 36 KiB
    grid = ooc.ManagedArray.from_numpy(values, block_rows=2, manager=m)
    reference = power_spectrum(values, 3.0, **options)
    spectrum = power_spectrum(grid, 3.0, **options)
    np.testing.assert_allclose(spectrum.power, reference.power, rtol=1e-10)
    np.testing.assert_allclose(spectrum.k, reference.k, rtol=1e-12)
    np.testing.assert_array_equal(spectrum.n_modes, reference.n_modes)
    assert m.stats()["swap_outs"] > 0
    np.testing.assert_array_equal(grid.to_numpy(), values)  # the input is unchanged


def test_managed_grid_with_nan_is_refused(manager):
    values = np.ones((8, 8, 8))
    values[5, 2, 1] = np.nan
    grid = ooc.ManagedArray.from_numpy(values, block_rows=2, manager=manager("1MiB"))
    with pytest.raises(InputError, match="non-finite"):
        power_spectrum(grid, 1.0)


def test_budget_too_small_for_one_plane_is_refused(manager):
    m = manager("16KiB")
    grid = ooc.ManagedArray((32, 32, 32), np.float64, block_rows=1, manager=m)
    with pytest.raises(InputError, match="memory budget of at least"):
        power_spectrum(grid, 1.0)


@pytest.mark.slow
@pytest.mark.parametrize(("method", "unity"), [("cic", False), ("snsb", True)])
def test_kinetic_spectrum_out_of_core_equals_in_memory(shared_data, tmp_path, manager,
                                                       method, unity):
    path = shared_data / "gadget4_lcdm_gas" / "snapshot_004.hdf5"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    big = manager("2GiB")
    in_memory = kinetic_power_spectrum(analysis.load(path, manager=big), 32, method=method,
                                       unity=unity)
    small = manager("256KiB")  # far below the ~4 MiB of the in-memory arrays
    out_of_core = kinetic_power_spectrum(analysis.load(path, manager=small), 32,
                                         method=method, unity=unity)
    np.testing.assert_allclose(out_of_core.power.value, in_memory.power.value, rtol=1e-10)
    np.testing.assert_array_equal(out_of_core.n_modes, in_memory.n_modes)
    stats = small.stats()
    assert stats["swap_outs"] > 0 and stats["peak_resident_bytes"] <= small.limit
