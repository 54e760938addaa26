"""Friends-of-friends runs its compiled passes in bounded pieces: Ctrl-C acts between two.

Python handles a signal only when a compiled call returns; the linking kernel, the root
and centre passes and the slab merge are each called on bounded ranges, and the groups
do not depend on the ranges.
"""

from __future__ import annotations

import io
import os
import signal

import numpy as np
import pytest
from test_fof import clustered

from sphooc import ooc
from sphooc.analysis import _fof, _fof_core, _fof_slabs
from sphooc.analysis.halos import fof
from sphooc.ooc.progress import Progress

BOX = 10.0


def _positions(n=8000, seed=5):
    return clustered(np.random.default_rng(seed), n, BOX)


def _fields(catalogue):
    return (np.asarray(catalogue.group_ids[:]), catalogue.lengths, catalogue.masses,
            catalogue.centres)


def _small_pieces(monkeypatch):
    monkeypatch.setattr(_fof_core, "PIECE_PARTICLES", 64)
    monkeypatch.setattr(_fof_core, "PIECE_ROWS", 100)


@pytest.mark.parametrize("n_slabs", [1, 3])
@pytest.mark.parametrize("periodic", [True, False])
def test_groups_do_not_depend_on_the_pieces(monkeypatch, n_slabs, periodic):
    positions = _positions()
    masses = np.random.default_rng(6).uniform(1.0, 2.0, positions.shape[0])
    options = {"min_members": 5, "periodic": periodic, "box_size": BOX if periodic else None,
               "masses": masses, "n_slabs": n_slabs, "block_rows": 1500}
    whole = fof(positions, 0.2, **options)
    calls = []
    real = _fof.link_runs

    def counted(*args):
        calls.append(args[8] - args[7])  # runs in this piece
        real(*args)

    monkeypatch.setattr(_fof, "link_runs", counted)
    _small_pieces(monkeypatch)
    cut = fof(positions, 0.2, **options)
    assert len(calls) > 20 * n_slabs
    for a, b in zip(_fields(whole), _fields(cut), strict=True):
        assert a.dtype == b.dtype and np.array_equal(a, b)  # bit for bit


def test_run_pieces_bound_the_particles_of_every_call(monkeypatch):
    monkeypatch.setattr(_fof_core, "PIECE_PARTICLES", 10)
    run_start = np.array([0, 3, 4, 30, 31, 35, 40, 41], dtype=np.int64)
    ranges = _fof_core._run_pieces(run_start)
    assert ranges == [(0, 2), (2, 3), (3, 6), (6, 7)]  # a run of 26 is a piece of its own
    for r_first, r_stop in ranges:
        assert r_stop - r_first == 1 or run_start[r_stop] - run_start[r_first] <= 10


def _share(kernel, args):
    """(items in this call, items in all calls) of a FoF kernel's arguments."""
    if kernel == "link_runs":
        n_runs = args[2].shape[0]
        return (args[8] - args[7] if len(args) == 11 else n_runs), n_runs
    if kernel == "resolve_roots":
        n = args[0].shape[0]
        return (args[2] - args[1] if len(args) == 4 else n), n
    return args[0].shape[0], None  # centres_of_mass: the group ids of this call


@pytest.mark.parametrize("kernel", ["link_runs", "resolve_roots", "centres_of_mass"])
def test_ctrl_c_during_a_piece_stops_before_the_next(monkeypatch, kernel):
    # The signal arrives as the first piece returns: KeyboardInterrupt before the next.
    _small_pieces(monkeypatch)
    real = getattr(_fof, kernel)
    calls = []

    def first_piece_interrupted(*args):
        calls.append(_share(kernel, args))
        real(*args)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(_fof, kernel, first_piece_interrupted)
    positions = _positions()
    with pytest.raises(KeyboardInterrupt):
        fof(positions, 0.2, min_members=5, box_size=BOX)
    assert len(calls) == 1
    done, total = calls[0]
    assert done < (positions.shape[0] if total is None else total) / 10  # a small part


def test_ctrl_c_while_merging_slabs_leaves_no_scratch(monkeypatch, tmp_path):
    _small_pieces(monkeypatch)
    calls = []
    real = _fof_slabs._resolve

    def first_piece_interrupted(*args):
        calls.append((args[1:], args[0].shape[0]))
        real(*args)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(_fof_slabs, "_resolve", first_piece_interrupted)
    monkeypatch.setattr(_fof_core, "PIECE_ROWS", 10)
    swap = tmp_path / "swap"
    swap.mkdir()
    with pytest.raises(KeyboardInterrupt), ooc.MemoryManager("512KiB", str(swap)) as manager:
        fof(_positions(16000).astype(np.float32), 0.2, min_members=5, box_size=BOX,
            manager=manager, block_rows=2000)
    assert len(calls) == 1
    (start_stop, n_labels) = calls[0]
    assert start_stop == (0, 10) and n_labels > 10  # one piece of several
    assert list(swap.iterdir()) == []


@pytest.mark.parametrize("n_slabs", [1, 4])
def test_progress_counts_every_particle(n_slabs):
    positions = _positions()
    n = positions.shape[0]
    out = io.StringIO()
    reporter = Progress(None, desc="halos", stream=out, terminal=False, interval=0.0)
    fof(positions, 0.2, min_members=5, box_size=BOX, n_slabs=n_slabs, progress=reporter)
    # Sorted into slabs, then linked; in memory, linked only.
    assert reporter.done == (2 * n if n_slabs > 1 else n)
    assert out.getvalue().splitlines()[-1].startswith(f"halos: {reporter.done:,} particles")
