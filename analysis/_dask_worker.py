"""Set-up of the worker processes of the local Dask cluster that ``--workers`` starts.

A terminal sends Ctrl-C to its whole foreground process group, so the worker processes
of a local cluster get SIGINT together with the command. The command alone acts on it:
it stops, closes the cluster (which stops the workers) and prints one line. A worker
that took the signal itself would die with a traceback of its own on the terminal, so
the workers ignore SIGINT (:func:`dask_setup`, a Dask worker preload).
"""

from __future__ import annotations

import contextlib
import signal
from typing import Any

__all__ = ["dask_setup"]


def dask_setup(worker: Any) -> None:
    """Dask's preload hook: make the worker process ignore SIGINT.

    Parameters
    ----------
    worker : distributed.Worker
        The worker being started (unused: the setting is the process's).
    """
    del worker
    # Outside the main thread (ValueError) the signal never reaches Python code anyway.
    with contextlib.suppress(ValueError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
