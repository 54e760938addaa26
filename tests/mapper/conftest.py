"""Fixtures of the mapper tests: a dask LocalCluster of two worker processes."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def client():
    """A ``dask.distributed`` client of a LocalCluster of 2 processes x 1 thread."""
    distributed_ = pytest.importorskip("distributed")
    cluster = distributed_.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None
    )
    with distributed_.Client(cluster) as c:
        yield c
    cluster.close()
