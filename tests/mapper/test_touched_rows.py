"""A deposit zeroes and adds up only the rows its particles' supports reach.

The narrowed scratch must change nothing: every map equals, to the bit, the map made
with whole bands, for supports that wrap a periodic grid, cross the edge of a
non-periodic one or lie far outside it, in 2D and 3D, with SNSB, SPH and broadened SPH.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sphooc import mapper
from sphooc.mapper import snsb
from sphooc.mapper.target import Target

BOX = ((0.0, 1.0),) * 3


def _whole_rows(pos, hsml, geometry):
    return 0, geometry.shape[0]


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 300),
    ndim=st.sampled_from([2, 3]),
    periodic=st.booleans(),
    method=st.sampled_from(["snsb", "sph", "broadened"]),
    spread=st.floats(0.02, 1.0),
    largest=st.floats(0.01, 0.6),
)
def test_narrowed_scratch_gives_the_same_map(seed, n, ndim, periodic, method, spread,
                                             largest):
    rng = np.random.default_rng(seed)
    # A compact group (as one chunk of a space-filling-curve ordered snapshot) somewhere
    # in the box, some supports over the edges; outside the box when not periodic.
    centre = rng.uniform(0.0, 1.0, 3)
    pos = centre + rng.uniform(-0.5, 0.5, (n, 3)) * spread
    pos = pos % 1.0 if periodic else pos
    hsml = rng.uniform(0.002, largest, n)
    masses = rng.uniform(0.5, 2.0, n)
    options = {"box": BOX, "periodic": periodic, "method": method, "levels": 1}
    shape = 24 if ndim == 2 else 12

    def run():
        if ndim == 2:
            return mapper.project(pos, hsml, masses, shape=shape, axis=2, **options)
        return mapper.grid(pos, hsml, masses, shape=shape, **options)

    narrowed = run()
    real = snsb.touched_rows
    snsb.touched_rows = _whole_rows
    try:
        whole = run()
    finally:
        snsb.touched_rows = real
    assert np.array_equal(narrowed, whole)


def test_touched_rows_of_a_compact_chunk_and_of_a_wrapping_one():
    geometry = Target.projection(BOX, 100, axis=2, periodic=True).geometry
    pos = np.array([[0.30, 0.5, 0.5], [0.40, 0.1, 0.2]])
    hsml = np.array([0.05, 0.02])
    # Supports reach x in [0.25, 0.42], rows 25..41, plus a row of margin each side.
    lo, hi = snsb.touched_rows(pos, hsml, geometry)
    assert 23 <= lo <= 24 and 43 <= hi <= 44
    shifted = pos + np.array([0.68, 0.0, 0.0])
    # A support over the periodic edge reaches the other side: all rows.
    assert snsb.touched_rows(shifted, hsml, geometry) == (0, 100)
    flat = Target.projection(BOX, 100, axis=2, periodic=False).geometry
    # Not periodic: clipped to the grid, empty when wholly outside.
    lo, hi = snsb.touched_rows(shifted, hsml, flat)
    assert 91 <= lo <= 92 and hi == 100
    assert snsb.touched_rows(pos + np.array([5.0, 0.0, 0.0]), hsml, flat) == (100, 100)
    assert snsb.touched_rows(pos[:0], hsml[:0], geometry) == (0, 0)
