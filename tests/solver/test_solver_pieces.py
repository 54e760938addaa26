"""The solver's compiled loops run in bounded pieces, so that Ctrl-C acts between two.

Python handles a signal only when a compiled call returns: the tree walks (counts,
lists, densities) and the pair kernels of every conduction product are called on bounded
ranges of queries or of whole rows, and their results do not depend on the ranges.
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
from test_conduction import random_gas

from sphooc import ooc
from sphooc.solver import _conduction_kernels, _tree, conduction, neighbours
from sphooc.solver.neighbours import neighbour_lists, neighbour_lists_ooc
from sphooc.solver.sph import smoothing_lengths
from sphooc.solver.stepping import conduct_step

OPTIONS = {"mode": "isotropised", "box_size": 1.0, "rtol": 1e-10}


def _small_pieces(monkeypatch):
    monkeypatch.setattr(neighbours, "PIECE_QUERIES", 40)  # rounded to 32: whole blocks
    monkeypatch.setattr(conduction, "PIECE_PAIRS", 500)


def _step(gas, **extra):
    positions, masses, rho, hsml, energy, field = gas
    return conduct_step(positions, masses, rho, hsml, energy, 1e-3, 1.0,
                        magnetic_field=field, **OPTIONS, **extra)


def test_results_do_not_depend_on_the_pieces(monkeypatch):
    gas = random_gas(600, 3)
    positions, masses, _rho, _hsml, _energy, _field = gas
    hsml, rho = smoothing_lengths(positions, masses, 32, box_size=1.0)
    lists = neighbour_lists(positions, hsml, box_size=1.0, mode="symmetric",
                            include_self=False)
    step = _step(gas)
    walks, products = [], []
    real_walk, real_sums = _tree.walk_tree, _conduction_kernels.pair_sums

    def walk(*args):
        walks.append(args[2].shape[0])
        real_walk(*args)

    def sums(*args):
        products.append(args[5].shape[0])
        real_sums(*args)

    monkeypatch.setattr(_tree, "walk_tree", walk)
    monkeypatch.setattr(_conduction_kernels, "pair_sums", sums)
    _small_pieces(monkeypatch)
    cut_hsml, cut_rho = smoothing_lengths(positions, masses, 32, box_size=1.0)
    cut_lists = neighbour_lists(positions, hsml, box_size=1.0, mode="symmetric",
                                include_self=False)
    cut_step = _step(gas)
    assert max(walks) == 32 and max(products) <= 500 + max(np.diff(lists[0]))
    # Bit for bit: the same walk blocks, and each row's pairs summed in one call.
    assert np.array_equal(cut_hsml, hsml) and np.array_equal(cut_rho, rho)
    assert all(np.array_equal(a, b) for a, b in zip(lists, cut_lists, strict=True))
    assert np.array_equal(cut_step.internal_energy, step.internal_energy)
    assert cut_step.solve.iterations == step.solve.iterations


def test_pieces_of_out_of_core_lists_give_the_same_step(monkeypatch, tmp_path):
    gas = random_gas(600, 4)
    positions, _masses, _rho, hsml, _energy, _field = gas
    with ooc.MemoryManager("4MiB", swap_dir=str(tmp_path)) as manager:
        lists = neighbour_lists_ooc(positions, hsml, box_size=1.0, mode="symmetric",
                                    include_self=False, manager=manager, block_bytes="16KiB")
        assert lists[1].n_blocks > 3
        whole = _step(gas, neighbours=lists)
        _small_pieces(monkeypatch)
        cut = _step(gas, neighbours=lists)
    assert np.array_equal(cut.internal_energy, whole.internal_energy)


@pytest.mark.parametrize(("module", "kernel"), [
    (_tree, "walk_tree"),  # building the neighbour lists
    (_conduction_kernels, "pair_sums"),  # a product of the conduction matrix
])
def test_ctrl_c_during_a_piece_stops_before_the_next(monkeypatch, module, kernel):
    gas = random_gas(600, 5)
    _small_pieces(monkeypatch)
    real = getattr(module, kernel)
    calls = []

    def first_piece_interrupted(*args):
        rows = args[2].shape[0] if kernel == "walk_tree" else args[9] - args[8]
        calls.append(rows)
        real(*args)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(module, kernel, first_piece_interrupted)
    with pytest.raises(KeyboardInterrupt):
        _step(gas)
    assert len(calls) == 1 and calls[0] < 600 / 10  # one small piece, no second
