"""A Gridder sizes its bucket blocks to the budget, however small the budget is."""

from __future__ import annotations

import numpy as np
import pytest

from sphooc import mapper, ooc

BOX = [(0.0, 1.0)] * 3


def _particles(n: int, seed: int, smoothing: tuple[float, float]) -> tuple:
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, 1.0, (n, 3)), rng.uniform(*smoothing, n),
            rng.uniform(0.5, 1.5, n))


@pytest.mark.parametrize("limit", ["256KiB", "1MiB"])
def test_small_budget_grids_with_default_bucket_blocks(limit: str) -> None:
    n = 50_000
    positions, smoothing_lengths, masses = _particles(n, 3, (0.01, 0.1))
    box = BOX
    expected = mapper.grid(positions, smoothing_lengths, masses, box=box, shape=32)
    with ooc.MemoryManager(limit, swap_policy="extend") as manager:
        chunks = [(positions[i : i + 10_000], smoothing_lengths[i : i + 10_000],
                   masses[i : i + 10_000]) for i in range(0, n, 10_000)]
        result = mapper.grid_chunks(chunks, box=box, shape=32, manager=manager)
        values = result.to_numpy()
        assert manager.stats()["peak_resident_bytes"] <= manager.limit
    np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-12 * expected.max())


@pytest.mark.parametrize("levels", [1, "auto"])
def test_deposit_scratch_stays_within_a_quarter_of_the_budget(monkeypatch, levels) -> None:
    # The kernels' thread-private images live outside the manager: under a budget
    # that holds the grid in one block they must not add twice the grid beside it.
    from sphooc.mapper import snsb

    positions, smoothing_lengths, masses = _particles(20_000, 4, (0.005, 0.05))
    box = BOX
    shape = (256, 256)
    expected = mapper.project(positions, smoothing_lengths, masses, box=box, shape=shape,
                              levels=levels)
    scratch = []
    real_bands = snsb._bands

    def recorded(geometry, slab, threads):
        bands = real_bands(geometry, slab, threads)
        plane = int(np.prod(geometry.shape[1:]))
        scratch.append(max(8 * threads * plane * (b - a) for a, b in bands))
        return bands

    monkeypatch.setattr(snsb, "_bands", recorded)
    with ooc.MemoryManager("1MiB", swap_policy="extend") as manager:
        result = mapper.project_chunks([(positions, smoothing_lengths, masses)], box=box,
                                       shape=shape, manager=manager, levels=levels)
        values = result.to_numpy()
        limit = manager.limit
    assert scratch and max(scratch) <= limit // 4
    np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-12 * expected.max())
