"""The ``sphooc demo`` job: a synthetic snapshot, analysed end to end under a small budget.

It writes a Gadget-4 HDF5 snapshot of clumpy gas and dark-matter halos in a periodic
box (smoothing lengths and densities from an SPH density estimate), then, under a memory
budget smaller than the particle data, streams it through the library: projected gas
density with SNSB beside classical SPH binning (the mass error of each printed), a
mass-weighted temperature map, friends-of-friends halos, a map and a density profile of
the largest halo, and the gas kinetic power spectrum; finally the out-of-core
statistics and the list of files written.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["make_demo_snapshot", "run_demo"]


def make_demo_snapshot(path: str | Path, n_gas: int = 60_000, n_dm: int = 60_000,
                       seed: int = 42) -> Path:
    """Write the demo's synthetic Gadget-4 snapshot.

    Smoothing lengths and densities are solved together as Gadget does: the support
    radius H of each gas particle holds a kernel-weighted 64 neighbours,
    ``(4 pi / 3) H^3 rho / m = 64``, with the periodic cubic-spline gather density.

    Parameters
    ----------
    path : str or Path
        HDF5 file to write.
    n_gas, n_dm : int
        Numbers of gas and dark-matter particles.
    seed : int
        Random seed (the file is deterministic).

    Returns
    -------
    Path
        The file written.
    """
    from sphooc.analysis.synthetic import clumpy_snapshot, write_with_sph_estimates

    return write_with_sph_estimates(path, clumpy_snapshot(n_gas, n_dm, seed=seed))


def _step(title: str, say: Callable[[str], None]) -> Callable[[], None]:
    start = time.perf_counter()
    say(f"- {title} ...")

    def done() -> None:
        say(f"  done in {time.perf_counter() - start:.1f} s")

    return done


def run_demo(out: str | Path = "sphooc-demo", *, memory_limit: str | int = "4MiB",
             resolution: int = 256, say: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the demo job and write its files into ``out``.

    Parameters
    ----------
    out : str or Path
        Output directory (created if needed).
    memory_limit : str or int
        Memory budget of the out-of-core manager, smaller than the particle data.
    resolution : int
        Pixels per side of the maps.
    say : callable
        Where progress lines go.

    Returns
    -------
    dict
        ``files`` (list of Path), ``mass_errors`` (method -> relative error),
        ``stats`` (the memory manager's counters).
    """
    from sphooc import ooc
    from sphooc.analysis import load, maps
    from sphooc.analysis.halos import fof
    from sphooc.analysis.output import write_map
    from sphooc.analysis.plot import save_map_figure
    from sphooc.analysis.power import kinetic_power_spectrum
    from sphooc.analysis.profiles import density_profile

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    done = _step("writing a synthetic Gadget-4 snapshot (60k gas, 60k dark matter)", say)
    snapshot_path = make_demo_snapshot(out / "snapshot_000.hdf5")
    files.append(snapshot_path)
    done()

    with ooc.MemoryManager(memory_limit, swap_dir=out) as manager:
        snap = load(snapshot_path, manager=manager)
        data_bytes = sum(
            snap.part(t)[name].dtype.itemsize * int(np.prod(snap.part(t)[name].shape))
            for t in snap.types for name in ("Coordinates", "Velocities", "Masses")
        )
        say(f"  {snap}\n  memory budget {ooc.format_size(manager.limit)}, particle data "
            f"{ooc.format_size(data_bytes)}")

        errors: dict[str, float] = {}
        density_maps = []
        for method in ("snsb", "sph"):
            done = _step(f"projecting gas density with {method} at {resolution}^2", say)
            result = maps.project(snap.gas, "Density", resolution=resolution, method=method,
                                  manager=manager)
            errors[method] = result.mass_error
            density_maps.append(result)
            files.append(write_map(result, out / f"gas_density_{method}.npy"))
            done()
        for method, error in errors.items():
            say(f"  mass error of the {method} map: {error:+.2e}")
        files.append(save_map_figure(
            density_maps, out / "gas_density.png",
            titles=[f"SNSB (mass error {errors['snsb']:+.1e})",
                    f"classical SPH (mass error {errors['sph']:+.1e})"]))

        done = _step("mass-weighted temperature map", say)
        temperature = maps.project(snap.gas, "Temperature", resolution=resolution,
                                   manager=manager)
        files.append(write_map(temperature, out / "gas_temperature.fits"))
        files.append(save_map_figure([temperature], out / "gas_temperature.png"))
        done()

        done = _step("friends-of-friends halos of the dark matter (b = 0.2)", say)
        halos = fof(snap, 0.2, min_members=32, manager=manager)
        say(f"  {len(halos)} halos; the largest has {halos.lengths[0]} particles")
        done()

        done = _step("map and dark-matter density profile of the largest halo", say)
        centre = halos.centres[0]
        half = 0.08 * float(snap.box_size[0])
        region = np.stack([centre - half, centre + half], axis=1)
        halo_map = maps.project(snap.gas, "Density", resolution=resolution, box=region,
                                manager=manager)
        files.append(save_map_figure([halo_map], out / "halo_0_gas_density.png",
                                     titles=["largest halo: gas surface density"]))
        dm_positions = np.asarray(snap.dm["Coordinates"])
        profile = density_profile(dm_positions, float(np.asarray(snap.dm["Masses"])[0]),
                                  centre, bins=np.geomspace(0.005 * half, half, 16),
                                  box_size=float(snap.box_size[0]))
        profile.write_csv(out / "halo_0_dm_profile.csv", name="density")
        files.append(out / "halo_0_dm_profile.csv")
        done()

        # The spectrum's grid and FFT get a budget of their own, in which they fit in
        # memory: faster than the out-of-core FFT that the 4 MiB budget would take.
        done = _step("gas kinetic power spectrum (SNSB, 64^3, in memory under 64 MiB)", say)
        with ooc.MemoryManager("64MiB", swap_dir=out) as spectrum_manager:
            spectrum = kinetic_power_spectrum(load(snapshot_path, manager=spectrum_manager),
                                              64, method="snsb")
        spectrum.write_csv(out / "gas_kinetic_spectrum.csv")
        files.append(out / "gas_kinetic_spectrum.csv")
        done()

        stats = manager.stats()
    say("out-of-core statistics:")
    for key in ("limit", "peak_resident_bytes", "source_bytes_read", "bytes_written",
                "bytes_read", "swap_outs", "swap_ins", "preemptive_hits", "misses"):
        if key in stats:
            value = stats[key]
            shown = ooc.format_size(value) if key.endswith(("bytes", "read", "written",
                                                             "limit")) else value
            say(f"  {key:<22} {shown}")
    say("files written:")
    for path in files:
        say(f"  {path}")
    return {"files": files, "mass_errors": errors, "stats": stats}
