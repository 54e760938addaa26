"""Benchmark: multi-level SNSB against single-level SNSB (levels=1), same run, same data.

Clumpy sets: Plummer clumps on a uniform background (``analysis.synthetic``), support
radii from the 48th nearest neighbour; only the particles whose supports lie inside
the (non-periodic) map are used. For every case the single-level map is timed first,
then each tolerance; reported are the time, the relative L1 difference from the
single-level map, the largest relative difference of a cell among the cells that
hold more than 1e-6 of the mass, and the mass error.

    python3 bench/mapper_multilevel.py                      # the three cases below
    python3 bench/mapper_multilevel.py --case 512 --case 2048 --case 3d
    python3 bench/mapper_multilevel.py --calibrate          # the level rule's constants

Cases: ``512``: 10^6 particles at 512^2; ``2048``: 4x10^5 particles at 2048^2 (supports
of 50-100 pixels); ``3d``: 10^6 particles on a 256^3 grid.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np
from scipy.spatial import cKDTree

from sphooc import mapper
from sphooc.analysis.synthetic import clumpy_snapshot
from sphooc.mapper import KERNEL_NAMES, multilevel
from sphooc.mapper.snsb import METHODS

UNIT = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
TOLERANCES = (1e-3, 1e-2, 3e-2)
CASES = {"512": (10**6, 512, 2), "2048": (4 * 10**5, 2048, 2), "3d": (10**6, 256, 3)}


def clumpy_set(n: int, neighbours: int = 48, seed: int = 1):
    """Plummer clumps on a uniform background in the unit box; supports inside it."""
    snap = clumpy_snapshot(n, 0, box_size=1.0, seed=seed)
    pos = snap.gas_positions
    distance, _ = cKDTree(pos, boxsize=1.0).query(pos, k=neighbours + 1, workers=-1)
    hsml = distance[:, -1]
    inside = np.all((pos - hsml[:, None] > 0.0) & (pos + hsml[:, None] < 1.0), axis=1)
    mass = np.full(n, snap.gas_mass)
    return pos[inside], hsml[inside], mass[inside]


def _map(ndim: int, pos, hsml, mass, res: int, **options):
    if ndim == 2:
        return mapper.project(pos, hsml, mass, box=UNIT, shape=res, **options)
    return mapper.grid(pos, hsml, mass, box=UNIT, shape=res, **options)


def _timed(ndim, pos, hsml, mass, res, **options):
    start = time.perf_counter()
    result = _map(ndim, pos, hsml, mass, res, **options)
    return result, time.perf_counter() - start


def compare(name: str) -> None:
    """Time levels=1 and each tolerance on one case; print a table row per run."""
    n, res, ndim = CASES[name]
    pos, hsml, mass = clumpy_set(n)
    cells = hsml * res
    print(f"case {name}: {len(pos)} particles with supports inside the map, {res}^{ndim}; "
          f"support radii {np.percentile(cells, 50):.1f} px median, "
          f"{np.percentile(cells, 99):.1f} px 99th percentile, {cells.max():.1f} px max")
    for tolerance in (None, *TOLERANCES):  # warm-up: compile every path on a slice
        levels = 1 if tolerance is None else "auto"
        _map(ndim, pos[:2000], hsml[:2000], mass[:2000], res, levels=levels,
             tolerance=tolerance or 1e-3)
    single, t_single = _timed(ndim, pos, hsml, mass, res, levels=1)
    cell = 1.0 / res**ndim
    total = mass.sum()
    print("| tolerance | time (s) | speed-up | L1 vs levels=1 | max cell diff (>1e-6 mass) "
          "| mass error |")
    print("| --- | --- | --- | --- | --- | --- |")
    print(f"| levels=1 | {t_single:.2f} | 1 | 0 | 0 | {single.sum() * cell / total - 1:.1e} |")
    heavy = single * cell > 1e-6 * total
    for tolerance in TOLERANCES:
        multi, t_multi = _timed(ndim, pos, hsml, mass, res, tolerance=tolerance)
        l1 = np.abs(multi - single).sum() / np.abs(single).sum()
        worst = float(np.max(np.abs(multi[heavy] - single[heavy]) / single[heavy]))
        print(f"| {tolerance:g} | {t_multi:.2f} | {t_single / t_multi:.1f} | {l1:.2e} | "
              f"{worst:.2e} | {multi.sum() * cell / total - 1:.1e} |", flush=True)


def calibrate(ndim: int, trials: int = 8, seed: int = 1) -> None:
    """Largest relative L1 error of lone particles on one coarse level, by kernel and K."""
    n = 256 if ndim == 2 else 96
    target = mapper.Target(UNIT, (n,) * ndim, 2 if ndim == 2 else None, True)
    geometry = target.geometry
    rng = np.random.default_rng(seed)
    for kernel in KERNEL_NAMES:
        for support in (4, 6, 8, 12) if ndim == 2 else (4, 6, 8):
            plan = multilevel.LevelPlan(geometry, "snsb", float(support), 3, METHODS)
            worst = 0.0
            for _ in range(trials):
                level = 1 if ndim == 3 else int(rng.integers(1, 4))
                radius = np.array([support * 2**level * rng.uniform(1.0, 1.99) / n])
                pos = rng.uniform(0.45, 0.55, (1, 3))
                one = np.ones(1)
                single = np.zeros(target.shape)
                METHODS["snsb"].deposit(pos, radius, one, single, geometry, kernel, (0, n), None)
                lattice = plan.lattice(level)
                r0, r1, wrap = plan.coarse_rows(lattice, (0, n))
                field = np.zeros((r1 - r0, *lattice.geometry.shape[1:]))
                plan.deposit_coarse(lattice, pos, radius, one, kernel, field, (r0, r1))
                multi = np.zeros(target.shape)
                plan.finish(multi, (0, n), {level: (field, (r0, r1, wrap))})
                worst = max(worst, float(np.abs(multi - single).sum() / single.sum()))
            print(f"{ndim}D {kernel} K={support}: max L1 {worst:.2e}, "
                  f"C = L1 K^4 = {worst * support**4:.1f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", action="append", choices=sorted(CASES))
    parser.add_argument("--calibrate", action="store_true")
    args = parser.parse_args()
    if args.calibrate:
        calibrate(2)
        calibrate(3)
        return
    for name in args.case or list(CASES):
        compare(name)


if __name__ == "__main__":
    main()
