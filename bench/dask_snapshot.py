"""A snapshot projected in process and on a Dask LocalCluster (``client=``), timed.

    python bench/dask_snapshot.py SNAPSHOT --resolution 1024 --workers 2

Writes nothing. Each map is made twice, the first to compile the kernels (in the
workers too), and the second timed; the Dask map is compared with the in-process one.
Make a test snapshot with ``../shared/tools/make_big_snapshot.py OUT --particles 2e6``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _timed(function, *args, **kwargs):
    function(*args, **kwargs)  # compile
    start = time.perf_counter()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshot")
    parser.add_argument("--resolution", type=int, default=1024)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--field", default="Density")
    args = parser.parse_args()

    from distributed import Client, LocalCluster

    import sphooc
    from sphooc.analysis import maps

    gas = sphooc.load(args.snapshot).gas
    print(f"{args.snapshot}: {len(gas)} gas particles, {args.resolution}^2, field "
          f"{args.field}")
    expected, in_process_s = _timed(maps.project, gas, args.field,
                                    resolution=args.resolution)
    print(f"in process: {in_process_s:.2f} s")
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None,
                      env={"NUMBA_NUM_THREADS": "1"}) as cluster, Client(cluster) as client:
        result, dask_s = _timed(maps.project, gas, args.field, resolution=args.resolution,
                                client=client)
    a, b = result.to_numpy(), expected.to_numpy()
    print(f"dask, {args.workers} workers x 1 thread: {dask_s:.2f} s; max relative "
          f"difference {np.abs(a - b).max() / np.abs(b).max():.1e}; mass error "
          f"{result.mass_error:+.1e} (in process {expected.mass_error:+.1e})")


if __name__ == "__main__":
    main()
