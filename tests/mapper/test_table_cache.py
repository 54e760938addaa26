"""The projected-kernel tables are kept on disk between processes, never stale."""

from __future__ import annotations

import numpy as np
import pytest

from sphooc.mapper import kernels2d


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    kernels2d.projected_kernel_table.cache_clear()
    yield tmp_path
    kernels2d.projected_kernel_table.cache_clear()  # the next user computes or loads anew


def test_a_saved_table_is_loaded_instead_of_computed(cache_dir, monkeypatch) -> None:
    path = kernels2d._table_cache_file("wendland_c2")
    assert path.parent == cache_dir and "wendland_c2" in path.name
    table = np.linspace(1.0, 0.0, kernels2d.TABLE_SIZE + 2)
    kernels2d._save_table(path, table)
    assert not list(cache_dir.glob(".*.tmp"))  # written under a temporary name, renamed

    def no_quadrature(name):
        raise AssertionError("computed although a table was on disk")

    monkeypatch.setattr(kernels2d, "_compute_table", no_quadrature)
    loaded = kernels2d.projected_kernel_table("wendland_c2")
    np.testing.assert_array_equal(loaded, table)
    assert not loaded.flags.writeable


def test_a_damaged_table_is_computed_again(cache_dir, monkeypatch) -> None:
    path = kernels2d._table_cache_file("wendland_c2")
    path.write_bytes(b"\x93NUMPY truncated")
    assert kernels2d._load_table(path) is None
    wrong = np.full(kernels2d.TABLE_SIZE + 2, np.nan)
    kernels2d._save_table(path, wrong)
    assert kernels2d._load_table(path) is None  # not finite: not used
    computed = np.linspace(2.0, 0.0, kernels2d.TABLE_SIZE + 2)
    monkeypatch.setattr(kernels2d, "_compute_table", lambda name: computed.copy())
    np.testing.assert_array_equal(kernels2d.projected_kernel_table("wendland_c2"), computed)
    np.testing.assert_array_equal(kernels2d._load_table(path), computed)  # saved for next time


def test_the_file_name_follows_the_code(cache_dir, monkeypatch) -> None:
    before = kernels2d._table_cache_file("cubic_spline")
    monkeypatch.setattr(kernels2d, "TABLE_SIZE", kernels2d.TABLE_SIZE * 2)
    assert kernels2d._table_cache_file("cubic_spline") != before
