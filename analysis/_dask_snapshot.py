"""Snapshot rows read by Dask workers, each task its own row range of the file(s).

The client sends only small descriptions: a :class:`RowsPlan` (the field sources,
which hold file paths, dataset names and row offsets, their code units, the header
facts and the selection filters), shipped once per worker, and per task a row range
and the function to run on it. A worker rebuilds a view of its rows
(:func:`rows_view`) and reads, selects and transforms them itself; only what the
function returns (a particle chunk to deposit where it was read, or a few numbers)
stays on or leaves the worker. :func:`map_rows` deposits those chunks with
:func:`mapper.distributed.map_delayed` and gathers the grid slab by slab into an
``ooc.ManagedArray``, as the in-process gridder would return it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import logging
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from sphooc import ooc
from sphooc.analysis.io import FieldSpec, ParticleType, SnapshotData
from sphooc.analysis.io._sources import (
    BinarySource,
    ConcatSource,
    ConstantSource,
    DerivedSource,
    HDF5DatasetSource,
    RowSource,
)
from sphooc.analysis.snapshot import species_of_data
from sphooc.errors import InputError
from sphooc.mapper._checks import check_particles
from sphooc.mapper.gridder import default_slab_rows, fits_in_core
from sphooc.mapper.target import Target

__all__ = ["RowsPlan", "connected", "map_rows", "plan_rows", "row_ranges", "rows_view",
           "run_rows"]

# Rows per task: at most this many (about 50 MB of positions, H and amounts) ...
_MAX_TASK_ROWS = 1 << 20
# ... and at least this many tasks per worker thread, so that the work spreads.
_TASKS_PER_THREAD = 4
# Sources whose rows a worker reads from the files itself (or computes from such rows).
_STORED = (HDF5DatasetSource, BinarySource, ConstantSource)
# Connect and comm timeouts of a local cluster: generous, for a loaded machine.
_LOCAL_TIMEOUT = "300s"
#: Seconds a nanny gives its worker to stop once the command is interrupted (0.8 of it
#: before the kill).
_INTERRUPTED_CLOSE = 0.25


class _RowRange(RowSource):
    """Rows ``start:stop`` of another source, counted from ``start``."""

    def __init__(self, source: Any, start: int, stop: int):
        self.source = source
        self.start = int(start)
        self.shape = (int(stop) - int(start), *source.shape[1:])
        self.dtype = source.dtype
        self.description = f"{source.description}, rows {start}:{stop}"

    def _read(self, start: int, stop: int) -> np.ndarray:
        return self.source[self.start + start : self.start + stop]


def _check_stored(source: Any, where: str) -> None:
    """Refuse a source that a worker could not read from the files (an SPH estimate)."""
    if source.shape[0] == 0 or isinstance(source, _STORED):
        return
    if isinstance(source, ConcatSource):
        for part in source.parts:
            _check_stored(part, where)
        return
    if isinstance(source, DerivedSource):
        for part in source.inputs:
            _check_stored(part, where)
        return
    raise InputError(
        f"{where} is not stored in the files but computed in this process "
        f"({source.description}), so Dask workers cannot read it by rows; map without "
        "a client, or write the field to the snapshot first"
    )


@dataclasses.dataclass(frozen=True)
class RowsPlan:
    """What every task needs to rebuild its rows of one particle type.

    Attributes
    ----------
    data : SnapshotData
        The header facts, without particle types.
    number : int
        Particle type.
    specs : dict of str to FieldSpec
        The fields the tasks read (mapped fields and those of the filters), resolved
        by this process (derived fields included), over all rows.
    filters : tuple of Filter
        The selection, applied in order (each task re-binds it to its rows).
    mean_molecular_weight : float or None
        As given to :func:`analysis.load`.
    count : int
        Stored rows of the type.
    """

    data: SnapshotData
    number: int
    specs: dict[str, FieldSpec]
    filters: tuple[Any, ...]
    mean_molecular_weight: float | None
    count: int


def plan_rows(species: Any, names: Sequence[str]) -> RowsPlan:
    """The :class:`RowsPlan` of ``species`` for reading ``names`` (and what filters read).

    Parameters
    ----------
    species : analysis.Species
        The particles (a selection included); nothing of them is read here.
    names : sequence of str
        Fields the tasks read.

    Returns
    -------
    RowsPlan
        The plan.

    Raises
    ------
    sphooc.errors.InputError
        For a filter that cannot be evaluated by row ranges, or a field that is not
        read from the files (an SPH estimate made in this process).
    """
    filters = tuple(species.filters)
    wanted = list(names)
    for filter_ in filters:
        # As the in-process evaluation would: a mask of another snapshot is refused.
        filter_.applies_to(species)
        filter_.on_rows(0, 0, species.data)  # refuses what cannot be split by rows
        wanted += [n for n in filter_.field_names(species) if n not in wanted]
    specs = {}
    for name in wanted:
        spec = species[name].spec
        _check_stored(spec.source, f"snapshot {species.path}: field {name!r} of particle "
                                   f"type {species.number}")
        specs[name] = spec
    header = dataclasses.replace(species.data, types={})
    return RowsPlan(header, int(species.number), specs, filters,
                    species.mean_molecular_weight,
                    int(species.data.types[species.number].count))


def rows_view(plan: RowsPlan, start: int, stop: int) -> Any:
    """The species view of the stored rows ``start:stop`` of ``plan`` (run on a worker).

    Parameters
    ----------
    plan : RowsPlan
        What the client planned.
    start, stop : int
        Stored rows of the particle type.

    Returns
    -------
    analysis.Species
        The selected particles among those rows, in stored order.
    """
    fields = {name: FieldSpec(name, _RowRange(spec.source, start, stop), spec.unit)
              for name, spec in plan.specs.items()}
    data = dataclasses.replace(
        plan.data, types={plan.number: ParticleType(plan.number, stop - start, fields)})
    filters = tuple(f.on_rows(start, stop, data) for f in plan.filters)
    return species_of_data(data, plan.number, filters,
                           mean_molecular_weight=plan.mean_molecular_weight)


def row_ranges(plan: RowsPlan, threads: int) -> list[tuple[int, int]]:
    """Row ranges of the tasks: within one file each, about equal, at most 2^20 rows.

    Parameters
    ----------
    plan : RowsPlan
        The plan (its Coordinates source gives the files' row bounds).
    threads : int
        Worker threads of the cluster.

    Returns
    -------
    list of (int, int)
        Half-open stored-row ranges covering ``range(plan.count)`` in order.
    """
    count = plan.count
    step = max(1, min(_MAX_TASK_ROWS, math.ceil(count / (_TASKS_PER_THREAD * max(1, threads)))))
    source = plan.specs["Coordinates"].source if "Coordinates" in plan.specs else None
    bounds = ([int(b) for b in source.bounds] if isinstance(source, ConcatSource)
              else [0, count])
    ranges = []
    for lo, hi in itertools.pairwise(bounds):
        ranges += [(a, min(a + step, hi)) for a in range(lo, hi, step)]
    return ranges


def _run_task(plan: RowsPlan, start: int, stop: int, function: Callable[..., Any]) -> Any:
    # One task: the view of its rows and the caller's function on it; errors say where.
    view = rows_view(plan, start, stop)
    try:
        return function(view)
    except InputError as error:
        raise InputError(f"snapshot {plan.data.files[0]}, particle type {plan.number}, "
                         f"rows {start}:{stop}: {error}") from error


def _map_task(plan: RowsPlan, start: int, stop: int, function: Callable[..., Any],
              names: tuple[str, ...]) -> tuple:
    # A task of map_rows: its particles checked here, where the file and rows are known.
    result = _run_task(plan, start, stop, function)
    where = f"snapshot {plan.data.files[0]}, particle type {plan.number}, rows {start}:{stop}"
    n_amounts = len(names)
    amounts = {name: result[2 + k] for k, name in enumerate(names)}
    positions, hsml, checked = check_particles(result[0], result[1], amounts,
                                               allow_empty=True, where=where)
    return (positions, hsml, *checked.values(), *result[2 + n_amounts :])


def _threads(client: Any) -> int:
    return max(1, sum(client.nthreads().values()))


def _delayed_tasks(plan: RowsPlan, ranges: list[tuple[int, int]], function: Callable[..., Any],
                   names: tuple[str, ...] | None = None) -> list[Any]:
    import dask

    # One key for the plan: sent once to each worker, not once per task.
    shared = dask.delayed(plan, pure=False, traverse=False)
    if names is None:
        task = dask.delayed(_run_task, pure=True)
        return [task(shared, start, stop, function) for start, stop in ranges]
    task = dask.delayed(_map_task, pure=True)
    return [task(shared, start, stop, function, names) for start, stop in ranges]


def run_rows(client: Any, plan: RowsPlan, function: Callable[..., Any]) -> list[Any]:
    """``function(view)`` on every row range, on the workers; the small results gathered.

    Parameters
    ----------
    client : distributed.Client
        The cluster.
    plan : RowsPlan
        What to read.
    function : callable
        Picklable ``function(view) -> result`` (a module-level function or a
        ``functools.partial`` of one); its results should be small.

    Returns
    -------
    list
        The results, in row order.
    """
    tasks = _delayed_tasks(plan, row_ranges(plan, _threads(client)), function)
    return list(client.compute(tasks, sync=True))


def _pick(result: tuple, index: int) -> tuple:
    # (positions, smoothing_lengths, amounts) of the amounts at ``index`` of a task result.
    return result[0], result[1], result[index]


def _item(result: tuple, index: int) -> Any:
    return result[index]


def map_rows(
    client: Any,
    plan: RowsPlan,
    function: Callable[..., Any],
    target: Target,
    *,
    method: str,
    kernel: str,
    amounts: Sequence[str],
    n_values: int,
    manager: Any = None,
    **options: Any,
) -> tuple[list[Any], list[Any]]:
    """Maps of the particles that ``function`` gives per row range, made on the workers.

    Parameters
    ----------
    client : distributed.Client
        The cluster.
    plan : RowsPlan
        What to read.
    function : callable
        Picklable ``function(view)`` returning ``(positions, smoothing_lengths,
        amounts_1, ..., amounts_k, value_1, ..., value_m)`` for the rows of ``view``:
        positions (n, 3) and H (n,) in length units, each amounts array (n,).
    target : mapper.Target
        The grid or projection.
    method, kernel : str
        As for :func:`mapper.grid`.
    amounts : sequence of str
        Names of the k amounts arrays (for error messages): one map each.
    n_values : int
        m, numbers per range (masses, counts), summed over the ranges.
    manager : ooc.MemoryManager, optional
        Manager of the results (the process default when omitted): one block when the
        grid fits its budget, else slabs, as :func:`mapper.map_chunks` returns them.
    **options
        Further options of :func:`mapper.distributed.map_delayed`.

    Returns
    -------
    maps : list of ooc.ManagedArray
        Amount per unit volume (area), shape ``target.shape``, one per amounts array.
    values : list
        The sums of the m values over the ranges.
    """
    import dask

    from sphooc.mapper.distributed import map_delayed

    manager = manager if manager is not None else ooc.get_manager()
    shape = target.shape
    slab_rows = None if fits_in_core(shape, int(manager.limit)) else min(
        default_slab_rows(shape, int(manager.limit)), shape[0])
    names = tuple(amounts)
    n_amounts = len(names)
    tasks = _delayed_tasks(plan, row_ranges(plan, _threads(client)), function, names)
    pick, item = dask.delayed(_pick, pure=True), dask.delayed(_item, pure=True)
    slabs = []
    for k in range(n_amounts):
        mapped = map_delayed([pick(t, 2 + k) for t in tasks], target, method=method,
                             kernel=kernel, slab_rows=slab_rows, **options)
        slabs.append(list(mapped.to_delayed().ravel()))
    sums = [dask.delayed(sum, pure=True)([item(t, 2 + n_amounts + j) for t in tasks])
            for j in range(n_values)]
    # One graph: every row range is read once for all the maps and sums.
    futures = client.compute([*(s for per_map in slabs for s in per_map), *sums])
    try:
        n_slabs = len(slabs[0]) if slabs else 0
        maps = []
        for k in range(n_amounts):
            rows = shape[0] if slab_rows is None else slab_rows
            out = ooc.ManagedArray(shape, np.float64, block_rows=rows, manager=manager)
            for s in range(n_slabs):
                out[s * rows : min((s + 1) * rows, shape[0])] = futures[k * n_slabs + s].result()
                futures[k * n_slabs + s] = None  # the cluster may drop the slab now
            maps.append(out)
        values = [f.result() for f in futures[n_amounts * n_slabs :]]
    finally:
        client.cancel([f for f in futures if f is not None])
    return maps, values


def _connect(address: str) -> Any:
    import dask
    from distributed import Client

    timeout = dask.config.get("distributed.comm.timeouts.connect")
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as error:
        raise TimeoutError(
            f"no Dask scheduler answered at {address!r} within {timeout} ({error}); is "
            "it running and reachable? (the timeout is dask's "
            "distributed.comm.timeouts.connect)"
        ) from None
    except (ValueError, TypeError) as error:
        raise InputError(f"scheduler address {address!r}: {error}") from None


def _with_workers(client: Any, where: str) -> Any:
    # A scheduler without workers would leave every task waiting: wait for one, a while.
    import dask

    if client.nthreads():
        return client
    timeout = dask.config.get("distributed.comm.timeouts.connect")
    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise TimeoutError(
            f"the Dask scheduler {where} has no workers (none joined within {timeout}; "
            "the timeout is dask's distributed.comm.timeouts.connect)"
        ) from None
    return client


@contextlib.contextmanager
def connected(client: Any) -> Iterator[Any]:
    """The ``client=`` of a map as a live ``distributed.Client`` (None stays None).

    Parameters
    ----------
    client : distributed.Client, str or None
        A client, or a scheduler address (``"tcp://host:8786"``) connected to for the
        duration of the block and closed after.

    Yields
    ------
    distributed.Client or None
        The client.

    Raises
    ------
    TimeoutError
        When no scheduler answers at the address, or no worker joins it, within dask's
        connect timeout (``distributed.comm.timeouts.connect``, 30 s by default),
        naming the address.
    sphooc.errors.InputError
        When ``client`` is neither a client nor an address.
    """
    if client is None:
        yield None
        return
    if isinstance(client, str):
        live = _connect(client)
        try:
            yield _with_workers(live, f"at {client!r}")
        finally:
            live.close()
        return
    if not (hasattr(client, "compute") and hasattr(client, "nthreads")):
        raise InputError(
            "client must be a distributed.Client or a scheduler address such as "
            f"'tcp://host:8786', got {type(client).__name__}"
        )
    yield _with_workers(client, f"of {client!r}")


def _started(cluster_class: Any, **options: Any) -> Any:
    """``cluster_class(**options)``; one interrupted while it starts is closed quietly.

    A Ctrl-C while the workers start leaves a cluster that is not complete, which
    Dask's exit handler would then close with a traceback (a worker still starting).
    It is closed here instead, its errors suppressed, and the interrupt goes on.
    """
    from distributed.deploy.spec import SpecCluster

    instances = getattr(SpecCluster, "_instances", None)
    before = set(instances) if instances is not None else set()
    try:
        return cluster_class(**options)
    except BaseException:
        for partial in set(instances or ()) - before:
            with contextlib.suppress(Exception):
                partial.close(timeout=_INTERRUPTED_CLOSE * 20)
            instances.discard(partial)  # type: ignore[union-attr]
        raise


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """A client of a ``LocalCluster`` of ``workers`` processes, closed after the block.

    Parameters
    ----------
    workers : int
        Worker processes, one thread each; each runs its numba kernels on its share
        of this machine's cores (``NUMBA_NUM_THREADS``), so that they do not
        oversubscribe them.

    Yields
    ------
    distributed.Client
        The client.
    """
    import os

    import dask
    from distributed import Client, LocalCluster

    if int(workers) < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    share = str(max(1, cores // int(workers)))
    # Only errors of the cluster's own logs reach stderr (not its shutdown chatter);
    # workers that start slowly on a busy machine still join.
    with dask.config.set({"distributed.comm.timeouts.connect": _LOCAL_TIMEOUT,
                          "distributed.comm.timeouts.tcp": _LOCAL_TIMEOUT}), \
            _started(LocalCluster, n_workers=int(workers), threads_per_worker=1,
                     processes=True, dashboard_address=None,
                     env={"NUMBA_NUM_THREADS": share}, silence_logs=logging.ERROR,
                     # A terminal's Ctrl-C reaches the workers too; the command
                     # handles it alone (one line, no traceback per worker).
                     preload=["sphooc.analysis._dask_worker"],
                     scheduler_kwargs={"dashboard": False,
                                       "dashboard_address": "127.0.0.1:0"}) as cluster, \
            Client(cluster, set_as_default=False) as client:
        try:
            yield client
        except BaseException:
            # Interrupted (Ctrl-C, SIGTERM) or failed: a worker in the middle of a
            # compiled kernel finishes its task before it stops, and its nanny waits 4 s
            # (0.8 of its close timeout) before killing it. Its results are not wanted
            # any more: give it a moment, then it is killed.
            for nanny in list(cluster.workers.values()):
                nanny.close = functools.partial(nanny.close, timeout=_INTERRUPTED_CLOSE)
            raise
