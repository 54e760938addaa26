"""A kernel-spread density profile runs its compiled loop in bounded pieces: Ctrl-C acts
between two, and the shells do not depend on the pieces."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from sphooc.analysis import profiles


def _particles(n=3000, seed=2):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)), rng.uniform(0.5, 2.0, n), rng.uniform(0.05, 0.6, n)


def test_shells_do_not_depend_on_the_pieces(monkeypatch):
    positions, masses, hsml = _particles()
    whole = profiles.density_profile(positions, masses, np.zeros(3), smoothing_lengths=hsml)
    sizes = []
    real = profiles._spread_masses

    def counted(*args):
        sizes.append(args[2].shape[0])
        real(*args)

    monkeypatch.setattr(profiles, "_spread_masses", counted)
    monkeypatch.setattr(profiles, "PIECE_SHELL_INTEGRALS", 2100)  # 100 particles, 21 edges
    cut = profiles.density_profile(positions, masses, np.zeros(3), smoothing_lengths=hsml)
    assert sizes == [100] * 30
    assert np.array_equal(cut.values, whole.values)  # bit for bit


def test_ctrl_c_during_a_piece_stops_before_the_next(monkeypatch):
    positions, masses, hsml = _particles()
    monkeypatch.setattr(profiles, "PIECE_SHELL_INTEGRALS", 2100)
    real = profiles._spread_masses
    sizes = []

    def first_piece_interrupted(*args):
        sizes.append(args[2].shape[0])
        real(*args)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(profiles, "_spread_masses", first_piece_interrupted)
    with pytest.raises(KeyboardInterrupt):
        profiles.density_profile(positions, masses, np.zeros(3), smoothing_lengths=hsml)
    assert sizes == [100]  # one piece of 30, no second
