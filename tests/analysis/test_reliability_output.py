"""Nothing the user had is lost, nothing half-written looks complete: the CLI's outputs.

The reproductions run on a copy of ``gadget4_lcdm_gas/snapshot_004.hdf5``; a full disk
is simulated by an ``OSError(ENOSPC)`` at the write.
"""

from __future__ import annotations

import errno

import h5py
import numpy as np
import pytest

from sphooc.analysis.cli import main


def _no_space(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_grid_never_deletes_a_directory_it_did_not_write(snapshot, tmp_path, capsys):
    victim = tmp_path / "victim.zarr"
    victim.mkdir()
    (victim / "important.txt").write_text("precious\n")
    assert main(["grid", str(snapshot), "--resolution", "8", "--out", str(victim)]) == 1
    assert "not a store sphooc wrote" in capsys.readouterr().err
    assert (victim / "important.txt").read_text() == "precious\n"
    assert _listing(victim) == ["important.txt"]
    # A grid sphooc wrote is replaced by the next run.
    mine = tmp_path / "mine.zarr"
    for _ in range(2):
        assert main(["grid", str(snapshot), "--resolution", "8", "--out", str(mine)]) == 0
    assert _listing(tmp_path) == ["S.hdf5", "mine.zarr", "victim.zarr"]


def test_halo_catalogue_on_a_full_disk_leaves_nothing(snapshot, tmp_path, monkeypatch):
    out = tmp_path / "cat.hdf5"
    real_setitem = h5py.Dataset.__setitem__

    def full_at_group_numbers(self, key, value):
        # The disk fills while the particles' group numbers are written.
        if self.name == "/Particles/GroupNumber":
            _no_space()
        real_setitem(self, key, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", full_at_group_numbers)
    assert main(["halos", str(snapshot), "--out", str(out)]) == 1
    assert _listing(tmp_path) == ["S.hdf5"]
    # An old catalogue stays as it was.
    monkeypatch.undo()
    assert main(["halos", str(snapshot), "--out", str(out)]) == 0
    before = out.read_bytes()
    monkeypatch.setattr(h5py.Dataset, "__setitem__", full_at_group_numbers)
    assert main(["halos", str(snapshot), "--out", str(out)]) == 1
    assert out.read_bytes() == before
    with h5py.File(out) as f:
        assert f["Header"].attrs["Ngroups_Total"] == 65
    assert _listing(tmp_path) == ["S.hdf5", "cat.hdf5"]


def test_png_overwrite_on_a_full_disk_keeps_the_old_png(snapshot, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    out = tmp_path / "map.png"
    assert main(["project", str(snapshot), "--resolution", "16", "--out", str(out)]) == 0
    before = out.read_bytes()

    def truncated_savefig(self, fname, *args, **kwargs):
        with open(fname, "wb") as handle:
            handle.write(before[:100])  # a PNG header that still opens
        _no_space()

    monkeypatch.setattr(Figure, "savefig", truncated_savefig)
    assert main(["project", str(snapshot), "--resolution", "16", "--out", str(out)]) == 1
    assert out.read_bytes() == before
    assert _listing(tmp_path) == ["S.hdf5", "map.png"]


@pytest.mark.parametrize("suffix", [".npy", ".fits"])
def test_maps_on_a_full_disk_leave_no_junk(snapshot, tmp_path, monkeypatch, suffix):
    from sphooc.analysis import output

    out = tmp_path / f"map{suffix}"
    out.write_bytes(b"old map")

    def half_written(fileobj, *_args, **_kwargs):
        fileobj.write(b"\x93NUMPY half")
        _no_space()

    def half_written_fits(values, stream):
        stream.write(values.tobytes()[:100])  # after the header: data cut short
        _no_space()

    monkeypatch.setattr(np.lib.format, "write_array", half_written)
    monkeypatch.setattr(output, "_write_fits_data", half_written_fits)
    assert main(["project", str(snapshot), "--resolution", "16", "--out", str(out)]) == 1
    assert out.read_bytes() == b"old map"
    assert _listing(tmp_path) == ["S.hdf5", f"map{suffix}"]


def test_power_csv_on_a_full_disk_leaves_no_empty_file(snapshot, tmp_path, monkeypatch):
    out = tmp_path / "pw.csv"

    def nothing_written(fname, *_args, **_kwargs):
        open(fname, "w").close()
        _no_space()

    monkeypatch.setattr(np, "savetxt", nothing_written)
    assert main(["power", str(snapshot), "--resolution", "8", "--out", str(out)]) == 1
    assert _listing(tmp_path) == ["S.hdf5"]
