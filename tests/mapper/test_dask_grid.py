"""Dask gridding on a 2-process LocalCluster equals the in-core mapper results."""

from __future__ import annotations

import os
from pathlib import Path

import dask
import dask.array as da
import numpy as np
import pytest

import mapper
from mapper import distributed
from mapper.zarr_io import open_grid, write_grid

BOX = ((-1.0, 1.0), (0.0, 1.5), (0.0, 1.0))


def _particles(n=2000, seed=3):
    rng = np.random.default_rng(seed)
    lower = np.array([b[0] for b in BOX])
    upper = np.array([b[1] for b in BOX])
    pos = lower + rng.uniform(-0.05, 1.05, (n, 3)) * (upper - lower)
    hsml = 10 ** rng.uniform(-2.0, -0.5, n)
    amounts = rng.uniform(0.5, 2.0, n)
    return pos, hsml, amounts


def _relative(a, b):
    return np.abs(np.asarray(a) - b).max() / np.abs(b).max()


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("method", ["snsb", "sph", "cic"])
@pytest.mark.parametrize("axis", [None, 0])
def test_dask_equals_in_core(client, method, periodic, axis):
    pos, hsml, amounts = _particles()
    dpos = da.from_array(pos, chunks=(450, 3))
    dh = da.from_array(hsml, chunks=600)
    if axis is None:
        shape = (14, 9, 11)
        expected = mapper.grid(
            pos, hsml, amounts, box=BOX, shape=shape, method=method, periodic=periodic
        )
        result = distributed.grid(
            dpos, dh, amounts, box=BOX, shape=shape, method=method, periodic=periodic,
            slab_rows=4,
        )  # fmt: skip
    else:
        shape = (9, 11)
        expected = mapper.project(
            pos, hsml, amounts, box=BOX, shape=shape, axis=axis, method=method,
            periodic=periodic,
        )  # fmt: skip
        result = distributed.project(
            dpos, dh, amounts, box=BOX, shape=shape, axis=axis, method=method,
            periodic=periodic, slab_rows=4,
        )  # fmt: skip
    assert result.shape == expected.shape
    assert result.numblocks[0] == -(-shape[0] // 4)
    assert _relative(result.compute(), expected) <= 1e-12


def test_whole_grid_partials_tree_sum(client):
    pos, hsml, amounts = _particles(3000)
    parts = distributed.grid(
        da.from_array(pos, chunks=(300, 3)), hsml, amounts, box=BOX, shape=8, split_every=3
    )
    assert parts.numblocks == (1, 1, 1)
    expected = mapper.grid(pos, hsml, amounts, box=BOX, shape=8)
    assert _relative(parts.compute(), expected) <= 1e-12


def test_bad_block_names_its_index(client):
    pos, hsml, amounts = _particles(1000)
    pos[730, 1] = np.nan
    result = distributed.grid(da.from_array(pos, chunks=(250, 3)), hsml, amounts, box=BOX, shape=6)
    with pytest.raises(ValueError, match="chunk 2: positions holds NaN"):
        result.compute()
    with pytest.raises(ValueError, match="smoothing_lengths must have shape"):
        distributed.grid(pos, hsml[:-1], amounts, box=BOX, shape=6)


def _kill_once(block: np.ndarray, marker: str) -> np.ndarray:
    # The first worker to read this block dies on the spot (as if OOM-killed).
    if block.size and not os.path.exists(marker):
        Path(marker).touch()
        os._exit(1)
    return block


def test_killed_worker_is_survived_and_store_completes(client, tmp_path):
    pos, hsml, amounts = _particles(1500)
    marker = str(tmp_path / "killed")
    dpos = da.from_array(pos, chunks=(500, 3)).map_blocks(_kill_once, marker, meta=np.empty((0, 3)))
    result = distributed.grid(dpos, hsml, amounts, box=BOX, shape=(10, 6, 6), slab_rows=5)
    with dask.config.set({"distributed.scheduler.allowed-failures": 3}):
        path = write_grid(tmp_path / "g.zarr", result)
    assert os.path.exists(marker)
    expected = mapper.grid(pos, hsml, amounts, box=BOX, shape=(10, 6, 6))
    assert _relative(open_grid(path)[:], expected) <= 1e-12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.zarr", "killed"]
