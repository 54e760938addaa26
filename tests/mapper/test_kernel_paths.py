"""The compiled SNSB and SPH kernels against the slow numpy reference, path by path.

Each compiled kernel takes a different path by support radius H in cells: the one-cell
path (H < 0.5 cell, exact under SNSB), small supports of a few cells, buffered supports,
supports wider than the grid (wrapped several times when periodic) and, in 2D, supports
too large for the per-thread buffer (looked up twice). Each must equal the reference
to rounding, for every kernel, periodic or not (single level: ``levels=1``).
"""

from __future__ import annotations

import numpy as np
import pytest

from sphooc import mapper
from sphooc.mapper import snsb
from sphooc.mapper.target import Target
from sphooc.sph.kernels import KERNEL_NAMES

BOX = ((0.0, 1.0), (-1.0, 2.0), (0.5, 1.5))

#: Ranges of H in cells of the paths in the compiled kernels.
H_RANGES = {
    "one-cell": (0.05, 0.5),
    "2x2": (0.5, 1.0),
    "small": (1.0, 4.0),
    "buffered": (4.0, 12.0),
    "wider-than-grid": (12.0, 40.0),
}


def _particles(seed: int, count: int, shape: tuple, h_cells: tuple, axis: int | None):
    rng = np.random.default_rng(seed)
    lower = np.array([b[0] for b in BOX])
    upper = np.array([b[1] for b in BOX])
    # Some centres outside the box (cut supports, or wrapped when periodic).
    pos = lower + rng.uniform(-0.15, 1.15, (count, 3)) * (upper - lower)
    axes = [a for a in range(3) if a != axis]
    cell = min((upper[a] - lower[a]) / n for a, n in zip(axes, shape, strict=True))
    hsml = np.exp(rng.uniform(np.log(h_cells[0]), np.log(h_cells[1]), count)) * cell
    amounts = rng.uniform(0.1, 2.0, count)
    return pos, hsml, amounts


def _compare(pos, hsml, amounts, dims, axis, periodic, method, kernel) -> None:
    geometry = Target(BOX, dims, axis, periodic).geometry
    expected = np.zeros(dims)
    snsb.reference(pos, hsml, amounts, expected, geometry, kernel, (0, dims[0]), None,
                   normalised=method == "snsb")
    got = mapper.deposit(pos, hsml, amounts, np.zeros(dims), box=BOX, shape=dims,
                         method=method, kernel=kernel, periodic=periodic, axis=axis, levels=1)
    scale = max(np.abs(expected).max(), 1e-300)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("path", list(H_RANGES))
def test_2d_paths_match_reference(kernel: str, periodic: bool, path: str) -> None:
    dims = (23, 17)
    pos, hsml, amounts = _particles(7, 30, dims, H_RANGES[path], axis=1)
    for method in ("snsb", "sph"):
        _compare(pos, hsml, amounts, dims, 1, periodic, method, kernel)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("path", list(H_RANGES))
def test_3d_paths_match_reference(kernel: str, periodic: bool, path: str) -> None:
    dims = (11, 9, 10)
    count = 6 if path == "wider-than-grid" else 20
    pos, hsml, amounts = _particles(8, count, dims, H_RANGES[path], axis=None)
    for method in ("snsb", "sph"):
        _compare(pos, hsml, amounts, dims, None, periodic, method, kernel)


@pytest.mark.parametrize("periodic", [False, True])
def test_2d_unbuffered_support_matches_reference(periodic: bool) -> None:
    # H of 160 cells: about 80 000 cells, more than a thread's buffer holds.
    dims = (330, 340)
    box = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
    pos = np.array([[0.41, 0.5, 0.57], [0.83, 0.5, 0.05]])
    hsml = np.array([160.0 / 330.0, 0.3])
    amounts = np.array([1.0, 2.0])
    geometry = Target(box, dims, 1, periodic).geometry
    for method in ("snsb", "sph"):
        expected = np.zeros(dims)
        snsb.reference(pos, hsml, amounts, expected, geometry, "cubic_spline", (0, dims[0]),
                       None, normalised=method == "snsb")
        got = mapper.deposit(pos, hsml, amounts, np.zeros(dims), box=box, shape=dims,
                             method=method, periodic=periodic, axis=1, levels=1)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("axis", [None, 2])
@pytest.mark.parametrize("periodic", [False, True])
def test_given_s_values_and_slabs_match_reference(axis: int | None, periodic: bool) -> None:
    dims = (13, 11, 12) if axis is None else (21, 19)
    pos, hsml, amounts = _particles(9, 40, dims, (0.1, 8.0), axis=axis)
    geometry = Target(BOX, dims, axis, periodic).geometry
    expected = np.zeros(dims)
    snsb.reference(pos, hsml, amounts, expected, geometry, "wendland_c2", (0, dims[0]), None)
    s = mapper.compute_s_values(pos, hsml, box=BOX, shape=dims, kernel="wendland_c2",
                                periodic=periodic, axis=axis)
    got = np.zeros(dims)
    for i0, i1 in ((0, 4), (4, 5), (5, dims[0])):
        mapper.deposit(pos, hsml, amounts, got[i0:i1], box=BOX, shape=dims,
                       kernel="wendland_c2", periodic=periodic, axis=axis, slab=(i0, i1),
                       s_values=s, levels=1)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
