"""Multi-level SNSB: exact mass, the tolerance against the single-level map, slabs, inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sphooc import mapper, ooc
from sphooc.errors import InputError
from sphooc.mapper import multilevel
from sphooc.mapper._prolong import child_weights, prolong_2d
from sphooc.mapper.snsb import METHODS

BOX = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
SETTINGS = settings(max_examples=12, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _clumpy(seed: int, n: int, cells: int, h_max: float, *, inside: bool = True):
    # Clumps of particles whose supports span about 1 to h_max cells.
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.3, 0.7, (4, 3))
    pos = centres[rng.integers(0, 4, n)] + rng.normal(0.0, 0.08, (n, 3))
    hsml = np.exp(rng.uniform(0.0, np.log(h_max), n)) / cells
    if inside:
        pos = np.clip(pos, 0.02, 0.98)
        hsml = np.minimum(hsml, 0.999 * np.min(np.minimum(pos, 1.0 - pos), axis=1))
    mass = rng.uniform(0.5, 1.5, n)
    return pos, hsml, mass


def _l1(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).sum() / np.abs(b).sum())


def test_levels_one_is_the_single_level_deposit_bitwise():
    pos, hsml, mass = _clumpy(1, 300, 64, 40.0)
    target = mapper.Target.projection(BOX, 64, axis=2)
    old = np.zeros(target.shape)
    METHODS["snsb"].deposit(pos, hsml, mass, old, target.geometry, "cubic_spline", (0, 64),
                            None)
    new = mapper.project(pos, hsml, mass, box=BOX, shape=64, levels=1)
    assert np.array_equal(new, old)
    grid_old = np.zeros((16, 16, 16))
    geometry = mapper.Target.grid(BOX, 16).geometry
    METHODS["snsb"].deposit(pos, hsml, mass, grid_old, geometry, "cubic_spline", (0, 16), None)
    assert np.array_equal(mapper.grid(pos, hsml, mass, box=BOX, shape=16, levels=1), grid_old)


def test_large_supports_go_to_coarse_levels():
    plan = multilevel.make_plan(mapper.Target.projection(BOX, 256, periodic=True).geometry,
                                "snsb", None, 1e-3, "cubic_spline", METHODS)
    cells = np.array([1.0, 10.0, 20.0, 40.0, 100.0])
    level = plan.levels_of(np.full((5, 3), 0.5), cells / 256)
    assert level[0] == 0
    assert np.all(np.diff(level) >= 0)
    assert level[-1] >= 3
    coarse = level > 0
    spans = cells / 2.0**level
    assert np.all(spans[coarse] >= plan.support)
    assert np.all(spans[coarse] < 2.0 * plan.support)


@pytest.mark.slow
@given(seed=st.integers(0, 2**31), kernel=st.sampled_from(mapper.KERNEL_NAMES),
       periodic=st.booleans(), tolerance=st.sampled_from([1e-3, 1e-2, 3e-2]))
@SETTINGS
def test_projection_meets_the_tolerance_with_exact_mass(seed, kernel, periodic, tolerance):
    cells = 128
    pos, hsml, mass = _clumpy(seed, 400, cells, 100.0 if periodic else 60.0)
    options = {"box": BOX, "shape": cells, "kernel": kernel, "periodic": periodic}
    single = mapper.project(pos, hsml, mass, levels=1, **options)
    multi = mapper.project(pos, hsml, mass, tolerance=tolerance, **options)
    area = 1.0 / cells**2
    assert _l1(multi, single) <= tolerance
    assert multi.sum() * area == pytest.approx(mass.sum(), rel=1e-12)
    assert multi.min() >= -1e-14 * multi.max()


def _check_grid_tolerance(seed: int, kernel: str, periodic: bool, tolerance: float) -> None:
    cells = 32
    pos, hsml, mass = _clumpy(seed, 60, cells, 14.0)
    options = {"box": BOX, "shape": cells, "kernel": kernel, "periodic": periodic}
    single = mapper.grid(pos, hsml, mass, levels=1, **options)
    multi = mapper.grid(pos, hsml, mass, tolerance=tolerance, **options)
    assert _l1(multi, single) <= tolerance
    assert multi.sum() / cells**3 == pytest.approx(mass.sum(), rel=1e-12)
    assert multi.min() >= -1e-14 * multi.max()


@given(seed=st.integers(0, 2**31), periodic=st.booleans())
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_grid_meets_the_tolerance_with_exact_mass(seed, periodic):
    _check_grid_tolerance(seed, "cubic_spline", periodic, 3e-2)


@pytest.mark.parametrize("periodic", [True, False])
def test_large_kernels_in_3d_use_coarse_levels(periodic):
    rng = np.random.default_rng(11)
    pos = rng.uniform(0.4, 0.6, (5, 3))
    hsml = np.array([12.0, 9.0, 3.0, 14.0, 1.0]) / 32
    mass = rng.uniform(0.5, 1.5, 5)
    options = {"box": BOX, "shape": 32, "periodic": periodic}
    single = mapper.grid(pos, hsml, mass, levels=1, **options)
    multi = mapper.grid(pos, hsml, mass, tolerance=1e-2, **options)
    assert not np.array_equal(multi, single)
    assert _l1(multi, single) <= 1e-2
    assert multi.sum() / 32**3 == pytest.approx(mass.sum(), rel=1e-12)


@pytest.mark.slow
@given(seed=st.integers(0, 2**31), kernel=st.sampled_from(mapper.KERNEL_NAMES),
       periodic=st.booleans(), tolerance=st.sampled_from([1e-2, 3e-2]))
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_grid_meets_the_tolerance_for_every_kernel(seed, kernel, periodic, tolerance):
    _check_grid_tolerance(seed, kernel, periodic, tolerance)


@given(seed=st.integers(0, 2**31), h_cells=st.floats(1.0, 120.0),
       periodic=st.booleans(), shape=st.sampled_from([(128, 128), (120, 100), (97, 131)]))
@SETTINGS
def test_each_particle_keeps_its_mass(seed, h_cells, periodic, shape):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.0, (1, 3))
    hsml = np.array([h_cells / max(shape)])
    if not periodic:
        # A support inside the map (not cut by a face): its amount is exact.
        margin = hsml[0] * 1.001
        if margin >= 0.5:
            return
        pos = rng.uniform(margin, 1.0 - margin, (1, 3))
    if periodic and any(n % 2 for n in shape):
        periodic = False
        margin = hsml[0] * 1.001
        if margin >= 0.5:
            return
        pos = rng.uniform(margin, 1.0 - margin, (1, 3))
    result = mapper.project(pos, hsml, np.array([2.5]), box=BOX, shape=shape, periodic=periodic,
                            tolerance=1e-2)
    area = 1.0 / (shape[0] * shape[1])
    assert result.sum() * area == pytest.approx(2.5, rel=1e-12)


def test_children_average_to_their_parent():
    for factor in (2, 4, 8):
        for width in (3, 5):
            weights = child_weights(factor, width)
            expected = np.zeros(width)
            expected[width // 2] = 1.0
            np.testing.assert_allclose(weights.mean(axis=0), expected, atol=1e-15)
            np.testing.assert_allclose(weights.sum(axis=1), 1.0, rtol=1e-14)
    rng = np.random.default_rng(3)
    coarse = rng.uniform(0.0, 1.0, (8, 8, 1))
    coarse[2:4, 5:7] = 0.0  # steep edges: the limiter acts
    factor = 4
    buffer = np.zeros((32, 32, 1))
    prolong_2d(coarse, 0, True, 8, True, factor, 0, 0, 0, 7, child_weights(factor, 5),
               buffer, 0, 32)
    parents = buffer[:, :, 0].reshape(8, factor, 8, factor).mean(axis=(1, 3))
    np.testing.assert_allclose(parents, coarse[:, :, 0], rtol=1e-13, atol=1e-15)
    assert buffer.min() >= 0.0


@pytest.mark.parametrize("periodic", [True, False])
def test_slabs_of_a_partition_sum_to_the_full_map(periodic):
    pos, hsml, mass = _clumpy(5, 300, 128, 80.0)
    target = mapper.Target.projection(BOX, 128, periodic=periodic)
    full = mapper.deposit(pos, hsml, mass, np.zeros(target.shape), target=target)
    parts = [mapper.deposit(pos, hsml, mass, np.zeros((b - a, 128)), target=target, slab=(a, b))
             for a, b in ((0, 13), (13, 64), (64, 100), (100, 128))]
    np.testing.assert_allclose(np.concatenate(parts), full, rtol=1e-12, atol=1e-12 * full.max())


@pytest.mark.parametrize("slab_rows", [None, 16])
def test_gridder_equals_the_in_core_map(slab_rows):
    pos, hsml, mass = _clumpy(6, 600, 128, 80.0)
    expected = mapper.project(pos, hsml, mass, box=BOX, shape=128, periodic=True)
    chunks = [(pos[i : i + 150], hsml[i : i + 150], mass[i : i + 150])
              for i in range(0, 600, 150)]
    result = mapper.project_chunks(chunks, box=BOX, shape=128, periodic=True,
                                   slab_rows=slab_rows).to_numpy()
    np.testing.assert_allclose(result, expected, rtol=1e-12, atol=1e-12 * expected.max())


@pytest.mark.parametrize(("shape", "periodic"), [(128, True), (96, False), ((32, 32, 24), True),
                                                 ((32, 28, 24), False)])
def test_gridder_finish_in_bands_changes_no_bit(monkeypatch, shape, periodic):
    # A grid held whole carries its coarse levels down band by band; bands of a few
    # rows give every cell the very bits that one band of the whole grid gives.
    from sphooc.mapper import gridder as gridder_module

    cells = shape if isinstance(shape, int) else shape[0]
    pos, hsml, mass = _clumpy(8, 300, cells, 30.0, inside=not periodic)
    ndim = 2 if isinstance(shape, int) else 3
    target = (mapper.Target.projection(BOX, shape, periodic=periodic) if ndim == 2
              else mapper.Target.grid(BOX, shape, periodic=periodic))

    def finished() -> np.ndarray:
        with mapper.Gridder(target=target, tolerance=0.1) as gridder:
            gridder.add(pos, hsml, mass)
            assert gridder.in_core and gridder._coarse  # one block, coarse levels used
            return gridder.result().to_numpy()

    whole = finished()
    row_bytes = 8 * int(np.prod(target.shape[1:]))
    limit = ooc.get_manager().limit
    monkeypatch.setattr(gridder_module, "_SLAB_FRACTION", 5 * row_bytes / limit)  # 5 rows
    assert np.array_equal(finished(), whole)


def test_gridder_rows_partition_equals_the_in_core_map():
    pos, hsml, mass = _clumpy(7, 400, 64, 40.0)
    expected = mapper.grid(pos, hsml, mass, box=BOX, shape=32, tolerance=1e-2)
    parts = []
    for rows in ((0, 10), (10, 32)):
        with mapper.Gridder(BOX, 32, rows=rows, tolerance=1e-2) as gridder:
            gridder.add(pos, hsml, mass)
            parts.append(gridder.result().to_numpy())
    np.testing.assert_allclose(np.concatenate(parts), expected, rtol=1e-12,
                               atol=1e-12 * expected.max())


@pytest.mark.parametrize("method", ["sph", "broadened"])
def test_other_kernel_methods_use_levels_too(method):
    pos, hsml, mass = _clumpy(8, 300, 128, 80.0)
    single = mapper.project(pos, hsml, mass, box=BOX, shape=128, method=method, levels=1)
    multi = mapper.project(pos, hsml, mass, box=BOX, shape=128, method=method)
    assert not np.array_equal(single, multi)
    assert _l1(multi, single) <= 1e-3


def test_bad_input_is_refused_on_every_level():
    pos, hsml, mass = _clumpy(9, 50, 64, 40.0)
    options = {"box": BOX, "shape": 64}
    bad_pos = pos.copy()
    bad_pos[3, 1] = np.nan
    with pytest.raises(InputError, match="positions"):
        mapper.project(bad_pos, hsml, mass, **options)
    bad_h = hsml.copy()
    bad_h[-1] = -1.0
    with pytest.raises(InputError, match="smoothing_lengths"):
        mapper.project(pos, bad_h, mass, **options)
    with pytest.raises(InputError, match="disagree"):
        mapper.project(pos, hsml, mass[:-1], **options)
    for levels in (0, -1, "many", 2.5, True):
        with pytest.raises(InputError, match="levels"):
            mapper.project(pos, hsml, mass, levels=levels, **options)
    for tolerance in (0.0, -1e-3, 1.0, "small", float("nan")):
        with pytest.raises(InputError, match="tolerance"):
            mapper.project(pos, hsml, mass, tolerance=tolerance, **options)
    with pytest.raises(InputError, match="levels"):
        mapper.Gridder(BOX, 64, axis=2, levels=0)
