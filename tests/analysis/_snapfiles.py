"""Writers of small snapshot files in every supported format, for round-trip tests.

They are written independently of the readers: h5py for HDF5, ``struct`` for the
Gadget binary records. Also the count of bytes this process has read, for the tests of
what a reader reads.
"""

from __future__ import annotations

import struct
from pathlib import Path

import h5py
import numpy as np

UNIT_LENGTH_CM = 3.085678e21
UNIT_MASS_G = 1.989e43
UNIT_VELOCITY_CM_S = 1e5

# name -> (length, mass, velocity, a, h) exponents as Gadget-4 writes them (cosmological)
GADGET4_SCALINGS = {
    "Coordinates": (1, 0, 0, 1.0, -1.0),
    "Velocities": (0, 0, 1, 0.5, 0.0),
    "Masses": (0, 1, 0, 0.0, -1.0),
    "Density": (-3, 1, 0, -3.0, 2.0),
    "SmoothingLength": (1, 0, 0, 1.0, -1.0),
    "InternalEnergy": (0, 0, 2, 0.0, 0.0),
}


def bytes_read() -> int:
    """Bytes this process has read through read()/pread() (h5py included), cached or not."""
    with open("/proc/self/io") as f:
        for line in f:
            if line.startswith("rchar:"):
                return int(line.split()[1])
    raise RuntimeError("no rchar in /proc/self/io")


def write_one_type_header(f: h5py.File, part_type: int, count: int, mass: float,
                          box: float) -> None:
    """A Gadget HDF5 ``Header`` of ``count`` particles of one type, of one mass each."""
    counts = np.zeros(6, dtype=np.uint64)
    counts[part_type] = count
    masses = np.zeros(6)
    masses[part_type] = mass
    header = f.create_group("Header")
    header.attrs["NumPart_ThisFile"] = counts.astype(np.uint32)
    header.attrs["NumPart_Total"] = counts
    header.attrs["MassTable"] = masses
    header.attrs["BoxSize"] = box
    header.attrs["Time"] = 1.0
    header.attrs["Redshift"] = 0.0
    header.attrs["NumFilesPerSnapshot"] = 1


def particles(rng: np.random.Generator, counts: dict[int, int], box: float = 100.0,
              dtype: str = "f4") -> dict[int, dict[str, np.ndarray]]:
    """Random fields for each type: Coordinates, Velocities, ParticleIDs; gas extras."""
    out: dict[int, dict[str, np.ndarray]] = {}
    first_id = 1
    for number, n in counts.items():
        fields = {
            "Coordinates": rng.uniform(0, box, (n, 3)).astype(dtype),
            "Velocities": rng.normal(0, 100, (n, 3)).astype(dtype),
            "ParticleIDs": np.arange(first_id, first_id + n, dtype=np.uint32),
        }
        first_id += n
        if number == 0:
            fields["InternalEnergy"] = rng.uniform(10, 1e4, n).astype(dtype)
            fields["Density"] = rng.uniform(1e-6, 1e-3, n).astype(dtype)
            fields["SmoothingLength"] = rng.uniform(1, 5, n).astype(dtype)
        out[number] = fields
    return out


def write_gadget_hdf5(
    path: Path,
    fields: dict[int, dict[str, np.ndarray]],
    *,
    mass_table: list[float] | None = None,
    num_files: int = 1,
    time: float = 0.5,
    box: float = 100.0,
    hubble: float = 0.7,
    unit_attributes: bool = True,
    ntypes: int = 6,
    high_word: list[int] | None = None,
    total_override: list[int] | None = None,
) -> list[Path]:
    """Write a Gadget-4 style HDF5 snapshot, split over ``num_files`` files.

    With ``num_files > 1`` the files are ``path.0.hdf5`` ... (``path`` is the stem).
    """
    mass_table = list(mass_table or [0.0] * ntypes)
    counts = [len(fields[t]["ParticleIDs"]) if t in fields else 0 for t in range(ntypes)]
    paths = (
        [path] if num_files == 1 else [Path(f"{path}.{i}.hdf5") for i in range(num_files)]
    )
    for i, file_path in enumerate(paths):
        this_file = []
        with h5py.File(file_path, "w") as f:
            for t in range(ntypes):
                n = counts[t]
                lo, hi = n * i // num_files, n * (i + 1) // num_files
                this_file.append(hi - lo)
                if t not in fields or hi == lo:
                    continue
                group = f.create_group(f"PartType{t}")
                for name, values in fields[t].items():
                    dataset = group.create_dataset(name, data=values[lo:hi])
                    if unit_attributes and name in GADGET4_SCALINGS:
                        length, mass, velocity, a, h = GADGET4_SCALINGS[name]
                        dataset.attrs["length_scaling"] = float(length)
                        dataset.attrs["mass_scaling"] = float(mass)
                        dataset.attrs["velocity_scaling"] = float(velocity)
                        dataset.attrs["a_scaling"] = a
                        dataset.attrs["h_scaling"] = h
                        dataset.attrs["to_cgs"] = (
                            UNIT_LENGTH_CM**length * UNIT_MASS_G**mass
                            * UNIT_VELOCITY_CM_S**velocity
                        )
            header = f.create_group("Header")
            header.attrs["BoxSize"] = box
            header.attrs["MassTable"] = np.asarray(mass_table, dtype=np.float64)
            header.attrs["NumPart_ThisFile"] = np.asarray(this_file, dtype=np.uint32)
            total = np.asarray(total_override or counts, dtype=np.uint64)
            if high_word is not None:
                header.attrs["NumPart_Total"] = (total & np.uint64(0xFFFFFFFF)).astype(np.uint32)
                header.attrs["NumPart_Total_HighWord"] = np.asarray(high_word, dtype=np.uint32)
            else:
                header.attrs["NumPart_Total"] = total
            header.attrs["NumFilesPerSnapshot"] = np.int32(num_files)
            header.attrs["Time"] = time
            header.attrs["Redshift"] = 1.0 / time - 1.0
            parameters = f.create_group("Parameters")
            parameters.attrs["HubbleParam"] = hubble
            parameters.attrs["ComovingIntegrationOn"] = np.int32(1)
            parameters.attrs["BoxSize"] = box
            parameters.attrs["UnitLength_in_cm"] = UNIT_LENGTH_CM
            parameters.attrs["UnitMass_in_g"] = UNIT_MASS_G
            parameters.attrs["UnitVelocity_in_cm_per_s"] = UNIT_VELOCITY_CM_S
            config = f.create_group("Config")
            config.attrs["PERIODIC"] = np.bytes_(b"")
            config.attrs["NTYPES"] = float(ntypes)
    return paths


SWIFT_EXPONENTS = {
    # name -> (U_L, U_M, U_t, U_T, a, h)
    "Coordinates": (1, 0, 0, 0, 1.0, 0.0),
    "Velocities": (1, 0, -1, 0, 0.0, 0.0),
    "Masses": (0, 1, 0, 0, 0.0, 0.0),
    "Densities": (-3, 1, 0, 0, -3.0, 0.0),
    "SmoothingLengths": (1, 0, 0, 0, 1.0, 0.0),
    "InternalEnergies": (2, 0, -2, 0, -2.0, 0.0),
    "Temperatures": (0, 0, 0, 1, 0.0, 0.0),
    "ParticleIDs": (0, 0, 0, 0, 0.0, 0.0),
}
SWIFT_UNITS = {"U_L": 3.08567758e24, "U_M": 1.98841e43, "U_t": 3.08567758e19, "U_T": 1.0}


def write_swift_hdf5(
    path: Path,
    fields: dict[int, dict[str, np.ndarray]],
    *,
    scale_factor: float = 0.5,
    hubble: float = 0.6777,
    box: float = 10.0,
    kernel: str = "Quartic spline (M5)",
) -> None:
    """Write a SWIFT-style HDF5 snapshot (plural field names, unit attributes)."""
    counts = [len(fields[t]["ParticleIDs"]) if t in fields else 0 for t in range(7)]
    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs["BoxSize"] = np.full(3, box)
        header.attrs["NumPart_ThisFile"] = np.asarray(counts, dtype=np.uint64)
        header.attrs["NumPart_Total"] = np.asarray(counts, dtype=np.uint64)
        header.attrs["NumPart_Total_HighWord"] = np.zeros(7, dtype=np.uint32)
        header.attrs["MassTable"] = np.zeros(7)
        header.attrs["NumFilesPerSnapshot"] = np.int32(1)
        header.attrs["Scale-factor"] = np.array([scale_factor])
        header.attrs["Time"] = np.array([0.1])
        header.attrs["Redshift"] = np.array([1.0 / scale_factor - 1.0])
        header.attrs["Dimension"] = np.array([3])
        code = f.create_group("Code")
        code.attrs["Code"] = np.bytes_(b"SWIFT")
        cosmology = f.create_group("Cosmology")
        cosmology.attrs["Scale-factor"] = np.array([scale_factor])
        cosmology.attrs["h"] = np.array([hubble])
        cosmology.attrs["Redshift"] = np.array([1.0 / scale_factor - 1.0])
        cosmology.attrs["Cosmological run"] = np.array([1])
        units = f.create_group("Units")
        units.attrs["Unit length in cgs (U_L)"] = np.array([SWIFT_UNITS["U_L"]])
        units.attrs["Unit mass in cgs (U_M)"] = np.array([SWIFT_UNITS["U_M"]])
        units.attrs["Unit time in cgs (U_t)"] = np.array([SWIFT_UNITS["U_t"]])
        units.attrs["Unit current in cgs (U_I)"] = np.array([1.0])
        units.attrs["Unit temperature in cgs (U_T)"] = np.array([1.0])
        hydro = f.create_group("HydroScheme")
        hydro.attrs["Kernel function"] = np.bytes_(kernel.encode())
        parameters = f.create_group("Parameters")
        parameters.attrs["InitialConditions:periodic"] = np.bytes_(b"1")
        for t, group_fields in fields.items():
            group = f.create_group(f"PartType{t}")
            for name, values in group_fields.items():
                dataset = group.create_dataset(name, data=values)
                l, m, tt, temp, a, h = SWIFT_EXPONENTS[name]
                dataset.attrs["U_L exponent"] = np.array([float(l)])
                dataset.attrs["U_M exponent"] = np.array([float(m)])
                dataset.attrs["U_t exponent"] = np.array([float(tt)])
                dataset.attrs["U_I exponent"] = np.array([0.0])
                dataset.attrs["U_T exponent"] = np.array([float(temp)])
                dataset.attrs["a-scale exponent"] = np.array([a])
                dataset.attrs["h-scale exponent"] = np.array([h])
                factor = (SWIFT_UNITS["U_L"] ** l * SWIFT_UNITS["U_M"] ** m
                          * SWIFT_UNITS["U_t"] ** tt)
                dataset.attrs[
                    "Conversion factor to CGS (not including cosmological corrections)"
                ] = np.array([factor])


BINARY_ORDER = ("POS", "VEL", "ID", "MASS", "U", "RHO", "HSML")
BINARY_FIELD = {
    "POS": "Coordinates", "VEL": "Velocities", "ID": "ParticleIDs", "MASS": "Masses",
    "U": "InternalEnergy", "RHO": "Density", "HSML": "SmoothingLength",
}


def _record(order: str, payload: bytes) -> bytes:
    marker = struct.pack(f"{order}i", len(payload))
    return marker + payload + marker


def binary_header(order: str, npart: list[int], mass: list[float], *, time: float = 0.5,
                  redshift: float = 1.0, total: list[int] | None = None, num_files: int = 1,
                  box: float = 100.0, omega0: float = 0.3, hubble: float = 0.7,
                  high_word: list[int] | None = None) -> bytes:
    """The 256-byte Gadget-2 header, packed with struct."""
    total = total if total is not None else npart
    payload = struct.pack(f"{order}6i", *npart)
    payload += struct.pack(f"{order}6d", *mass)
    payload += struct.pack(f"{order}dd", time, redshift)
    payload += struct.pack(f"{order}ii", 0, 0)
    payload += struct.pack(f"{order}6I", *[t & 0xFFFFFFFF for t in total])
    payload += struct.pack(f"{order}ii", 0, num_files)
    payload += struct.pack(f"{order}4d", box, omega0, 0.7, hubble)
    payload += struct.pack(f"{order}ii", 0, 0)
    payload += struct.pack(f"{order}6I", *(high_word or [0] * 6))
    payload += struct.pack(f"{order}i", 0)
    return payload + b"\0" * (256 - len(payload))


def write_gadget_binary(
    path: Path,
    fields: dict[int, dict[str, np.ndarray]],
    *,
    mass_table: list[float] | None = None,
    order: str = "<",
    fmt: int = 1,
    trailing: bytes = b"",
    **header: object,
) -> None:
    """Write a Gadget binary snapshot (format 1 or 2) with struct records."""
    mass_table = list(mass_table or [0.0] * 6)
    npart = [len(fields[t]["ParticleIDs"]) if t in fields else 0 for t in range(6)]
    blob = b""

    def label(name: str, size: int) -> bytes:
        if fmt == 1:
            return b""
        return _record(order, name.ljust(4).encode() + struct.pack(f"{order}i", size + 8))

    head = binary_header(order, npart, mass_table, **header)  # type: ignore[arg-type]
    blob += label("HEAD", len(head)) + _record(order, head)
    for block in BINARY_ORDER:
        name = BINARY_FIELD[block]
        if block == "MASS":
            types = [t for t in range(6) if npart[t] and mass_table[t] == 0]
        elif block in ("U", "RHO", "HSML"):
            types = [0] if npart[0] else []
        else:
            types = [t for t in range(6) if npart[t]]
        arrays = [fields[t][name] for t in types if name in fields[t]]
        if not arrays or len(arrays) != len(types):
            continue
        data = np.concatenate(arrays)
        kind = data.dtype.kind
        dtype = np.dtype(f"{order}{kind}{data.dtype.itemsize}")
        payload = data.astype(dtype).tobytes()
        blob += label(block, len(payload)) + _record(order, payload)
    Path(path).write_bytes(blob + trailing)
