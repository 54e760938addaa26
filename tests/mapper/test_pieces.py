"""Binning kernels run in bounded pieces, so that Ctrl-C acts between two of them."""

from __future__ import annotations

import itertools
import os
import signal

import numpy as np
import pytest

from sphooc import mapper
from sphooc.mapper import snsb
from sphooc.mapper.target import Target

BOX = ((0.0, 1.0),) * 3


def _particles(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.1, 0.9, (n, 3)), rng.uniform(0.01, 0.3, n), rng.uniform(1, 2, n)


def test_pieces_bound_the_work_of_every_call(monkeypatch):
    monkeypatch.setattr(snsb, "PIECE_EVALUATIONS", 10_000)
    geometry = Target.grid(BOX, 32).geometry
    _pos, hsml, _m = _particles(5000)
    hsml[17] = 5.0  # one particle larger than the bound is a piece of its own
    ranges = snsb.pieces(hsml, geometry, threads=2)
    assert ranges[0][0] == 0 and ranges[-1][1] == len(hsml)
    assert all(a < b and b == c for (a, b), (c, _) in itertools.pairwise(ranges))
    work = np.minimum(2 * hsml / geometry.cell[0] + 2, 32) ** 3
    for a, b in ranges:
        assert b - a == 1 or work[a:b].sum() <= 20_000
    assert len(ranges) > 10


@pytest.mark.parametrize("method", ["snsb", "sph"])
def test_results_do_not_depend_on_the_pieces(monkeypatch, method):
    pos, hsml, masses = _particles(3000)
    whole = mapper.grid(pos, hsml, masses, box=BOX, shape=24, method=method)
    image = mapper.project(pos, hsml, masses, box=BOX, shape=24, axis=2, method=method)
    monkeypatch.setattr(snsb, "PIECE_EVALUATIONS", 2_000)
    cut = mapper.grid(pos, hsml, masses, box=BOX, shape=24, method=method)
    cut_image = mapper.project(pos, hsml, masses, box=BOX, shape=24, axis=2, method=method)
    assert np.max(np.abs(cut - whole)) <= 1e-12 * np.max(whole)
    assert np.max(np.abs(cut_image - image)) <= 1e-12 * np.max(image)


def test_ctrl_c_during_a_piece_stops_before_the_next(monkeypatch):
    # The signal arrives while the first piece's kernel runs (sent as it returns):
    # Python raises KeyboardInterrupt before any further piece starts.
    monkeypatch.setattr(snsb, "PIECE_EVALUATIONS", 2_000)
    real = snsb.call_kernel
    calls = []

    def first_piece_interrupted(*args, **kwargs):
        calls.append(len(args[1]))
        real(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(snsb, "call_kernel", first_piece_interrupted)
    pos, hsml, masses = _particles(3000)
    with pytest.raises(KeyboardInterrupt):
        mapper.grid(pos, hsml, masses, box=BOX, shape=24)
    assert len(calls) == 1 and calls[0] < len(pos)


@pytest.mark.parametrize("method", ["ngp", "cic", "tsc"])
def test_windows_run_in_bounded_pieces(monkeypatch, method):
    from sphooc.mapper import windows

    pos, hsml, masses = _particles(3000)
    whole = mapper.grid(pos, hsml, masses, box=BOX, shape=24, method=method)
    whole_image = mapper.project(pos, hsml, masses, box=BOX, shape=24, axis=2, method=method)
    sizes = []
    for name in ("deposit_window_2d", "deposit_window_3d"):
        real = getattr(windows, name)

        def counted(pos, *args, real=real):
            sizes.append(len(pos))
            real(pos, *args)

        monkeypatch.setattr(windows, name, counted)
    monkeypatch.setattr(snsb, "PIECE_EVALUATIONS", 500)
    cut = mapper.grid(pos, hsml, masses, box=BOX, shape=24, method=method)
    cut_image = mapper.project(pos, hsml, masses, box=BOX, shape=24, axis=2, method=method)
    order = {"ngp": 0, "cic": 1, "tsc": 2}[method]
    threads = snsb.numba.get_num_threads()
    assert len(sizes) > 2
    assert max(sizes) * (order + 1) ** 2 <= 500 * threads  # the 2-D bound, the looser
    assert np.max(np.abs(cut - whole)) <= 1e-12 * np.max(whole)
    assert np.max(np.abs(cut_image - whole_image)) <= 1e-12 * np.max(whole_image)
