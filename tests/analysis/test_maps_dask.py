"""Maps of snapshots on Dask (``client=``): the workers read their own rows.

Every Dask map equals the in-process ``analysis.maps`` map to 1e-12, on files the
tests write (Gadget-4 HDF5 single and multi-file, SWIFT, Gadget binary) and on the
real Gadget-4 and SWIFT snapshots of ``../shared/data``.
"""

from __future__ import annotations

import contextlib
import os
import socket
from pathlib import Path

import cloudpickle
import numpy as np
import pytest
from _snapfiles import (
    SWIFT_EXPONENTS,
    particles,
    write_gadget_binary,
    write_gadget_hdf5,
    write_swift_hdf5,
)

import sphooc
from sphooc import ooc
from sphooc.analysis import Sphere, _dask_snapshot, maps
from sphooc.analysis._dask_snapshot import plan_rows, row_ranges, rows_view
from sphooc.analysis._halo_select import RowFilter
from sphooc.analysis.cli import main
from sphooc.analysis.filters import Filter
from sphooc.analysis.synthetic import clumpy_snapshot, write_gadget4_snapshot
from sphooc.errors import InputError, UnknownNameError

distributed = pytest.importorskip("distributed")

TOLERANCE = 1e-12
# A generous wait for the workers on a loaded machine (no fixed sleeps anywhere).
_WORKERS_TIMEOUT_S = 300


@pytest.fixture(scope="module")
def client():
    """A Client of a LocalCluster of 2 workers x 1 thread.

    Worker threads in this process, which share its compiled kernels, keep the tests
    quick; the command-line test with ``--workers 2`` runs worker processes (tasks
    pickled) end to end.
    """
    cluster = distributed.LocalCluster(
        n_workers=2, processes=False, threads_per_worker=1, dashboard_address=None,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
    )
    with distributed.Client(cluster, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=_WORKERS_TIMEOUT_S)
        yield c
    cluster.close()


@pytest.fixture(scope="module")
def gadget4(tmp_path_factory) -> Path:
    """A synthetic clumpy Gadget-4 snapshot (periodic, 1500 gas with H, 300 DM)."""
    snap = clumpy_snapshot(1500, 300, box_size=10_000.0, seed=5)
    rng = np.random.default_rng(5)
    hsml = rng.uniform(300.0, 1500.0, 1500)
    density = rng.uniform(1e-7, 1e-5, 1500)
    return write_gadget4_snapshot(tmp_path_factory.mktemp("g4") / "snap.hdf5", snap, hsml,
                                  density)


@pytest.fixture(scope="module")
def multi_file(tmp_path_factory) -> Path:
    """A Gadget-4 set of 3 files; gas masses from the MassTable, not stored."""
    rng = np.random.default_rng(11)
    fields = particles(rng, {0: 1200, 1: 200})
    stem = tmp_path_factory.mktemp("multi") / "snap"
    paths = write_gadget_hdf5(stem, fields, num_files=3, mass_table=[0.5, 2.0, 0, 0, 0, 0])
    return paths[1]


def _relative(dask_map, in_process):
    a, b = dask_map.to_numpy(), in_process.to_numpy()
    assert a.shape == b.shape
    return float(np.abs(a - b).max() / np.abs(b).max())


def _check_equal(dask_map, in_process):
    assert _relative(dask_map, in_process) <= TOLERANCE
    assert dask_map.unit == in_process.unit
    np.testing.assert_array_equal(dask_map.box, in_process.box)
    assert dask_map.info == in_process.info
    if in_process.field == "Density":
        assert abs(dask_map.mass_error - in_process.mass_error) <= TOLERANCE


# -- the row-range views, without a cluster ------------------------------------------


def _selection_cases(snap):
    gas = snap.gas
    median = np.median(gas["Density"].to("g/cm3"))  # physical, as masks compare
    return {
        "mask": gas[gas["Density"] > median],
        "expression": gas["InternalEnergy > 3000 * km**2 / s**2"],
        "sphere": gas[Sphere([5000.0, 5000.0, 5000.0], 3000.0)],
        "rows": gas.select(RowFilter({0: slice(100, 1100)})),
        "row_array": gas.select(RowFilter({0: np.arange(3, 1500, 7)})),
        "combined": gas[(gas["Density"] > median) | ~Sphere([0.0] * 3, 4000.0)],
        "chained": gas[Sphere([5000.0] * 3, 4000.0)][gas["Density"] < median],
    }


@pytest.mark.parametrize("case", ["mask", "expression", "sphere", "rows", "row_array",
                                  "combined", "chained"])
def test_row_range_views_select_what_the_whole_view_selects(gadget4, case):
    snap = sphooc.load(gadget4)
    species = _selection_cases(snap)[case]
    plan = plan_rows(species, ["Coordinates", "Masses", "Temperature"])
    # The plan travels pickled (as dask pickles it) to the workers: paths, not particles.
    plan = cloudpickle.loads(cloudpickle.dumps(plan))
    ranges = row_ranges(plan, threads=3)
    assert len(ranges) == 12 and ranges[0][0] == 0 and ranges[-1][1] == 1500
    pieces = [rows_view(plan, a, b) for a, b in ranges]
    for name in ("Coordinates", "Temperature"):
        joined = np.concatenate([np.asarray(p[name].values()) for p in pieces])
        np.testing.assert_array_equal(joined, species[name].values())
    assert sum(len(p) for p in pieces) == len(species) > 0


def test_row_ranges_keep_to_files(multi_file):
    plan = plan_rows(sphooc.load(multi_file).gas, ["Coordinates"])
    ranges = row_ranges(plan, threads=1)
    # 1200 gas in 3 files of 400; tasks of 300 rows, cut at the file bounds too.
    assert ranges == [(0, 300), (300, 400), (400, 700), (700, 800), (800, 1100),
                      (1100, 1200)]


class _Custom(Filter):
    def mask(self, view):
        return np.ones(len(view), dtype=bool)


def test_what_workers_cannot_evaluate_is_refused_before_any_work(multi_file, gadget4):
    snap = sphooc.load(multi_file)
    with pytest.raises(InputError, match=r"row range by row range.*without a client"):
        plan_rows(snap.gas.select(_Custom()), ["Coordinates"])
    # Dark matter without smoothing lengths gets an SPH estimate made in this process.
    with pytest.raises(InputError, match="'SmoothingLength' of particle type 1 is not "
                                         "stored in the files"):
        plan_rows(snap.dm, ["Coordinates", "SmoothingLength"])
    other = sphooc.load(gadget4).gas
    with pytest.raises(InputError, match="another snapshot"):
        plan_rows(snap.gas[other["Density"] > 0], ["Coordinates"])


def test_a_client_is_a_client_or_an_address(gadget4):
    with pytest.raises(InputError, match=r"client must be a distributed\.Client or a "
                                         r"scheduler address"):
        maps.project(sphooc.load(gadget4).gas, resolution=8, client=42)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_times_out_naming_its_address(gadget4):
    import dask

    address = f"tcp://127.0.0.1:{_free_port()}"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(TimeoutError, match=f"no Dask scheduler answered at '{address}'"):
        maps.project(sphooc.load(gadget4).gas, resolution=8, client=address)


def test_a_scheduler_without_workers_times_out_saying_so(gadget4):
    import dask

    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None,
                                  scheduler_kwargs={"dashboard": False,
                                                    "dashboard_address": "127.0.0.1:0"}
                                  ) as cluster, \
            dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(TimeoutError, match="has no workers"):
        maps.grid(sphooc.load(gadget4).gas, resolution=4, client=cluster.scheduler_address)


def test_the_cli_refuses_bad_dask_options(gadget4, tmp_path, capsys):
    assert main(["project", str(gadget4), "--workers", "0", "--out",
                 str(tmp_path / "m.npy")]) == 1
    assert "--workers must be at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["grid", str(gadget4), "--workers", "2", "--scheduler", "tcp://x:1",
              "--out", str(tmp_path / "g.npy")])
    assert "not allowed with argument" in capsys.readouterr().err


# -- maps on a 2-worker cluster ----------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("field", "view"), [
    ("Density", {}),
    ("Temperature", {}),
    ("Density", {"box": [[-2500.0, 3500.0], [0.0, 1e4], [2000.0, 8000.0]]}),
    ("InternalEnergy", {"los": (1.0, 2.0, 0.5), "box": [[0, 1e4], [0, 1e4], [0, 1e4]]}),
])
def test_project_equals_in_process(client, gadget4, field, view):
    gas = sphooc.load(gadget4).gas
    expected = maps.project(gas, field, resolution=24, **view)
    _check_equal(maps.project(gas, field, resolution=24, client=client, **view), expected)


@pytest.mark.slow
@pytest.mark.parametrize("levels", [1, "auto"])
def test_levels_and_tolerance_reach_the_workers(client, gadget4, levels):
    # At 96^2 the supports span up to 14 pixels: "auto" deposits them on coarse levels.
    gas = sphooc.load(gadget4).gas
    options = {"resolution": 96, "levels": levels, "tolerance": 1e-2}
    expected = maps.project(gas, **options)
    _check_equal(maps.project(gas, client=client, **options), expected)
    if levels == "auto":
        single = maps.project(gas, resolution=96, levels=1)
        assert _relative(expected, single) > TOLERANCE  # the levels made a difference


@pytest.mark.slow
@pytest.mark.parametrize("case", ["mask", "sphere", "rows", "chained"])
def test_selections_equal_in_process(client, gadget4, case):
    species = _selection_cases(sphooc.load(gadget4))[case]
    expected = maps.grid(species, resolution=12)
    _check_equal(maps.grid(species, resolution=12, client=client), expected)
    expected = maps.project(species, "Temperature", axis="x", resolution=16, method="sph")
    _check_equal(maps.project(species, "Temperature", axis="x", resolution=16,
                              method="sph", client=client), expected)


@pytest.mark.slow
def test_an_empty_selection_is_refused_as_in_process(client, gadget4):
    gas = sphooc.load(gadget4).gas
    empty = gas["InternalEnergy > 1e30 * km**2 / s**2"]
    with pytest.raises(InputError, match="no particles of type 0 to map"):
        maps.project(empty, resolution=8, client=client)


@pytest.mark.slow
def test_multi_file_grid_and_project_equal_in_process(client, multi_file):
    snap = sphooc.load(multi_file)
    assert len(snap.files) == 3
    for method in ("snsb", "cic"):
        _check_equal(maps.grid(snap.gas, resolution=10, method=method, client=client),
                     maps.grid(snap.gas, resolution=10, method=method))
    _check_equal(maps.project(snap.gas, "InternalEnergy", resolution=20, client=client),
                 maps.project(snap.gas, "InternalEnergy", resolution=20))


@pytest.mark.slow
def test_a_grid_beyond_the_budget_is_gathered_slab_by_slab(client, multi_file):
    gas = sphooc.load(multi_file).gas
    manager = ooc.MemoryManager("1MiB")  # 48^3 float64 = 864 KiB: held as slabs
    try:
        expected = maps.grid(gas, resolution=48, manager=manager)
        result = maps.grid(gas, resolution=48, manager=manager, client=client)
        assert not result.in_core and not expected.in_core
        assert result.block_rows == expected.block_rows < 48
        _check_equal(result, expected)
        result.free()
        expected.free()
    finally:
        manager.close()


@pytest.mark.slow
def test_swift_and_gadget_binary_equal_in_process(client, tmp_path):
    rng = np.random.default_rng(2)
    n = 800
    swift = {0: {"Coordinates": rng.uniform(0, 10.0, (n, 3)),
                 "Masses": rng.uniform(1.0, 2.0, n),
                 "SmoothingLengths": rng.uniform(0.4, 1.2, n),
                 "InternalEnergies": rng.uniform(1.0, 5.0, n),
                 "ParticleIDs": np.arange(n)}}
    assert set(swift[0]) <= set(SWIFT_EXPONENTS)
    write_swift_hdf5(tmp_path / "swift.hdf5", swift, kernel="Cubic spline (M4)")
    binary = particles(rng, {0: n})
    write_gadget_binary(tmp_path / "snap.bin", binary, mass_table=[0.3, 0, 0, 0, 0, 0])
    for path in (tmp_path / "swift.hdf5", tmp_path / "snap.bin"):
        gas = sphooc.load(path).gas
        field = "InternalEnergies" if path.suffix == ".hdf5" else "InternalEnergy"
        _check_equal(maps.project(gas, resolution=16, client=client),
                     maps.project(gas, resolution=16))
        _check_equal(maps.grid(gas, field, resolution=8, client=client),
                     maps.grid(gas, field, resolution=8))


@pytest.mark.slow
def test_bad_rows_in_a_file_name_the_file_and_rows(client, tmp_path):
    rng = np.random.default_rng(4)
    fields = particles(rng, {0: 600})
    fields[0]["SmoothingLength"][450] = np.nan
    (path,) = write_gadget_hdf5(tmp_path / "bad.hdf5", fields, mass_table=[1.0] + [0.0] * 5)
    with pytest.raises(InputError, match=r"bad\.hdf5, particle type 0, rows \d+:\d+: .*"
                                         "smoothing"):
        maps.project(sphooc.load(path).gas, resolution=8,
                     box=[[0, 100], [0, 100], [0, 100]], client=client)


@pytest.mark.slow
def test_a_missing_field_is_named_before_any_work(client, gadget4):
    with pytest.raises(UnknownNameError, match="has no field 'Metallicity'"):
        maps.project(sphooc.load(gadget4).gas, "Metallicity", resolution=8, client=client)


@pytest.mark.slow
def test_real_gadget4_snapshot_equals_in_process(client, shared_data):
    path = shared_data / "gadget4_lcdm_gas" / "snapshot_004.hdf5"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    # Masses from the MassTable, a periodic comoving box, Temperature derived.
    snap = sphooc.load(path, mean_molecular_weight=0.59)
    _check_equal(maps.project(snap.gas, resolution=48, client=client),
                 maps.project(snap.gas, resolution=48))
    _check_equal(maps.grid(snap.gas, "Temperature", resolution=12, client=client),
                 maps.grid(snap.gas, "Temperature", resolution=12))
    zoom = [[10_000.0, 30_000.0], [-5_000.0, 15_000.0], [0.0, 50_000.0]]
    _check_equal(maps.project(snap.gas, resolution=32, box=zoom, client=client),
                 maps.project(snap.gas, resolution=32, box=zoom))


@pytest.mark.slow
def test_real_halo_and_group_selections_equal_in_process(client, shared_data):
    path = shared_data / "gadget4_lcdm_gas" / "snapshot_004.hdf5"
    catalogue = (shared_data / "groupcats" / "gadget4_lcdm_gas_fof_subfind"
                 / "fof_subhalo_tab_004.hdf5")
    if not path.exists() or not catalogue.exists():
        pytest.skip(f"{path} or {catalogue} is absent")
    snap = sphooc.load(path, catalogue=catalogue, mean_molecular_weight=0.59)
    names = ["Coordinates", "SmoothingLength", "Masses", "Temperature"]
    # What the client sends: paths, datasets and units, not the 768 KiB of positions.
    assert len(cloudpickle.dumps(plan_rows(snap.gas, names))) < 16 * 1024
    halo = snap.halo(0).gas  # a sphere about the catalogue centre
    group = snap.group(0).gas  # the group's rows, by catalogue offsets
    for species in (halo, group):
        assert len(species) > 100
        _check_equal(maps.project(species, resolution=24, client=client),
                     maps.project(species, resolution=24))
        _check_equal(maps.grid(species, "Temperature", resolution=8, client=client),
                     maps.grid(species, "Temperature", resolution=8))


@pytest.mark.slow
def test_real_swift_snapshot_equals_in_process(client, shared_data):
    path = shared_data / "swift_robertsflow_g32" / "g32_randB_withVP.hdf5"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    gas = sphooc.load(path).gas
    _check_equal(maps.project(gas, resolution=32, client=client),
                 maps.project(gas, resolution=32))


@pytest.mark.slow
def test_the_cli_maps_on_a_scheduler(client, gadget4, tmp_path, capsys):
    address = client.scheduler.address
    main(["project", str(gadget4), "--resolution", "20", "--out", str(tmp_path / "a.npy")])
    main(["project", str(gadget4), "--resolution", "20", "--scheduler", address,
          "--out", str(tmp_path / "b.npy")])
    a, b = np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy")
    assert np.abs(a - b).max() <= TOLERANCE * np.abs(a).max()
    main(["grid", str(gadget4), "--resolution", "8", "--out", str(tmp_path / "a3.npy")])
    main(["grid", str(gadget4), "--resolution", "8", "--scheduler", address,
          "--out", str(tmp_path / "b3.npy")])
    a, b = np.load(tmp_path / "a3.npy"), np.load(tmp_path / "b3.npy")
    assert np.abs(a - b).max() <= TOLERANCE * np.abs(a).max()
    capsys.readouterr()


@pytest.mark.slow
def test_the_cli_starts_and_closes_a_local_cluster(gadget4, tmp_path, capsys, monkeypatch):
    started = {}
    start = _dask_snapshot.local_cluster

    @contextlib.contextmanager
    def recorded(workers):
        with start(workers) as client:
            started["client"] = client
            started["threads"] = client.run(lambda: os.environ.get("NUMBA_NUM_THREADS"))
            yield client

    monkeypatch.setattr(_dask_snapshot, "local_cluster", recorded)
    # Worker processes: the plan, the derived Temperature and the tasks travel pickled.
    out = tmp_path / "grid.npy"
    status = main(["grid", str(gadget4), "--resolution", "8", "--field", "Temperature",
                   "--workers", "2", "--out", str(out)])
    printed = capsys.readouterr()
    assert status == 0, printed.err
    assert "wrote" in printed.out
    assert started["client"].status == "closed"
    # Two workers share the cores: their kernels do not oversubscribe them.
    share = str(max(1, len(os.sched_getaffinity(0)) // 2))
    assert list(started["threads"].values()) == [share, share]
    expected = maps.grid(sphooc.load(gadget4).gas, "Temperature", resolution=8)
    assert np.abs(np.load(out) - expected.to_numpy()).max() <= (
        TOLERANCE * np.abs(expected.to_numpy()).max())


_CTRL_C_TO_THE_GROUP = """
import os, signal, sys
from sphooc.analysis import _dask_snapshot
from sphooc.analysis.cli import main

real_map_rows = _dask_snapshot.map_rows
def map_rows(*args, **kwargs):
    # The cluster is up, its workers started: Ctrl-C as a terminal sends it, to the
    # whole process group (this process and its worker processes).
    os.killpg(os.getpgrp(), signal.SIGINT)
    return real_map_rows(*args, **kwargs)
_dask_snapshot.map_rows = map_rows
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_ctrl_c_with_workers_prints_one_line(gadget4, tmp_path):
    """A terminal's Ctrl-C reaches the worker processes too: they leave it to the
    command, which stops with one line and no traceback of any process."""
    import subprocess
    import sys

    out = tmp_path / "m.npy"
    done = subprocess.run(
        [sys.executable, "-c", _CTRL_C_TO_THE_GROUP, "project", str(gadget4),
         "--resolution", "16", "--workers", "2", "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=_WORKERS_TIMEOUT_S,
        start_new_session=True,  # its own process group: the signal reaches no one else
    )  # fmt: skip
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines() == [
        "sphooc project: stopped by Ctrl-C; no partial output was kept"]
    assert not out.exists()


def test_a_cluster_interrupted_while_starting_is_closed_quietly():
    # Ctrl-C while the workers start: Dask's exit handler would close the half-started
    # cluster with a traceback (AssertionError: Status.init); it is closed here instead.
    from distributed.deploy.spec import SpecCluster

    closed: list[float] = []

    class Starting:
        def __init__(self, **options):
            SpecCluster._instances.add(self)  # registered for Dask's exit handler
            raise KeyboardInterrupt

        def close(self, timeout=None):
            closed.append(timeout)
            raise AssertionError("Status.init")  # as Dask's close of a starting cluster

    with pytest.raises(KeyboardInterrupt):
        _dask_snapshot._started(Starting)
    assert len(closed) == 1
    assert not any(isinstance(c, Starting) for c in SpecCluster._instances)


@pytest.mark.slow
def test_an_interrupted_local_cluster_gives_its_workers_a_short_close():
    # A worker inside a kernel finishes its task before it stops; after an interrupt
    # its nanny waits a fraction of a second for that, not its 4 s default.
    with pytest.raises(KeyboardInterrupt), _dask_snapshot.local_cluster(1) as live:
        nannies = list(live.cluster.workers.values())
        assert nannies
        raise KeyboardInterrupt
    for nanny in nannies:
        assert nanny.close.keywords["timeout"] == _dask_snapshot._INTERRUPTED_CLOSE
        assert nanny.status.name == "closed"
