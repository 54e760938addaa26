"""Write a big clumpy SPH particle set to HDF5, chunk by chunk, in bounded memory.

Half the particles form a uniform background, the other half sit in Plummer clumps
whose scale radii span two decades, all in the periodic unit box. Smoothing lengths
(kernel support radii H) come from the analytic number density of the model (the
background plus the particle's own clump) for ``--neighbours`` neighbours, so no
neighbour search is needed and 10^8 particles take a minute or two. Particle masses
are 1/N (the grid of the set then integrates to 1).

Usage::

    python bench/stream_data.py OUT.h5 --particles 50000000 [--clumps 400] [--seed 1]

Datasets: ``PartType0/Coordinates`` (N, 3) float64, ``PartType0/SmoothingLength``
(N,) float64, ``PartType0/Masses`` (N,) float64, written in HDF5 chunks of
``--chunk`` rows.
"""

from __future__ import annotations

import argparse
import math
import time

import h5py
import numpy as np

__all__ = ["write_clumpy_hdf5"]


def _clump_model(rng: np.random.Generator, n_clumps: int) -> tuple[np.ndarray, np.ndarray]:
    centres = rng.uniform(0.0, 1.0, (n_clumps, 3))
    scales = 10.0 ** rng.uniform(-3.0, -1.0, n_clumps)
    return centres, scales


def _chunk(
    rng: np.random.Generator,
    n: int,
    n_total: int,
    centres: np.ndarray,
    scales: np.ndarray,
    neighbours: int,
    h_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    n_clumps = len(centres)
    background = rng.uniform(size=n) < 0.5
    clump = rng.integers(0, n_clumps, n)
    # Plummer radii by inverse transform of the cumulative mass, cut at 10 scale radii.
    u = rng.uniform(0.0, 0.999, n)
    radius = scales[clump] / np.sqrt(u ** (-2.0 / 3.0) - 1.0)
    radius = np.minimum(radius, 10.0 * scales[clump])
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    positions = centres[clump] + radius[:, None] * direction
    positions[background] = rng.uniform(0.0, 1.0, (int(background.sum()), 3))
    positions %= 1.0
    # Number density: uniform background of N/2 in the unit box plus the own clump's
    # Plummer profile of N/(2 n_clumps) particles.
    a = scales[clump]
    per_clump = 0.5 * n_total / n_clumps
    density = 0.5 * n_total + np.where(
        background,
        0.0,
        per_clump * 3.0 / (4.0 * math.pi * a**3) * (1.0 + (radius / a) ** 2) ** -2.5,
    )
    smoothing = np.minimum((3.0 * neighbours / (4.0 * math.pi * density)) ** (1.0 / 3.0), h_max)
    return positions, smoothing


def write_clumpy_hdf5(
    path: str,
    n_particles: int,
    *,
    n_clumps: int = 400,
    neighbours: int = 64,
    seed: int = 1,
    chunk: int = 1 << 20,
) -> None:
    """Write the clumpy particle set to ``path`` (see the module docstring).

    Parameters
    ----------
    path : str
        HDF5 file to create (overwritten).
    n_particles : int
        Number of particles N.
    n_clumps : int
        Number of Plummer clumps.
    neighbours : int
        Neighbour number defining the smoothing lengths from the model density.
    seed : int
        Random seed; chunk ``k`` draws from the stream ``(seed, k)``.
    chunk : int
        Rows generated and written at a time (and the HDF5 chunk size).
    """
    rng = np.random.default_rng(seed)
    centres, scales = _clump_model(rng, n_clumps)
    with h5py.File(path, "w") as f:
        group = f.create_group("PartType0")
        coords = group.create_dataset(
            "Coordinates", (n_particles, 3), dtype=np.float64, chunks=(min(chunk, n_particles), 3)
        )
        hsml = group.create_dataset(
            "SmoothingLength", (n_particles,), dtype=np.float64, chunks=(min(chunk, n_particles),)
        )
        masses = group.create_dataset(
            "Masses", (n_particles,), dtype=np.float64, chunks=(min(chunk, n_particles),)
        )
        group.attrs["BoxSize"] = 1.0
        group.attrs["Neighbours"] = neighbours
        for k, start in enumerate(range(0, n_particles, chunk)):
            stop = min(start + chunk, n_particles)
            chunk_rng = np.random.default_rng([seed, k])
            pos, h = _chunk(
                chunk_rng, stop - start, n_particles, centres, scales, neighbours, h_max=0.1
            )
            coords[start:stop] = pos
            hsml[start:stop] = h
            masses[start:stop] = 1.0 / n_particles


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path")
    parser.add_argument("--particles", type=float, default=5e7)
    parser.add_argument("--clumps", type=int, default=400)
    parser.add_argument("--neighbours", type=int, default=64)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--chunk", type=int, default=1 << 20)
    args = parser.parse_args()
    start = time.perf_counter()
    n = int(args.particles)
    write_clumpy_hdf5(
        args.path,
        n,
        n_clumps=args.clumps,
        neighbours=args.neighbours,
        seed=args.seed,
        chunk=args.chunk,
    )
    print(f"wrote {n} particles to {args.path} in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
