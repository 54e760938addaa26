"""Peak RSS of ``sphooc project`` writing a figure (PNG, PDF, SVG) against ``.npy``.

Each run is a fresh process (``python -m sphooc project SNAPSHOT --resolution R
--memory-limit B --out X``); its peak resident set comes from ``RUSAGE_CHILDREN``
of a wrapper process. The interpreter baseline is the same command at resolution 16.

    python bench/figure_memory.py ../shared/data/gadget4_lcdm_gas/snapshot_004.hdf5
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from command_peak import peak_mib


def main() -> None:
    """Print the baseline and the peak for .npy, .png, .pdf and .svg outputs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshot")
    parser.add_argument("--resolution", type=int, default=2048)
    parser.add_argument("--memory-limit", default="64MiB")
    parser.add_argument("--suffixes", nargs="+", default=[".npy", ".png", ".pdf", ".svg"])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        common = ["project", args.snapshot, "--memory-limit", args.memory_limit]
        base = peak_mib([*common, "--resolution", "16", "--out", str(Path(folder, "b.npy"))])
        print(f"baseline (resolution 16, .npy): {base:.0f} MiB")
        for suffix in args.suffixes:
            out = str(Path(folder, "map" + suffix))
            peak = peak_mib([*common, "--resolution", str(args.resolution), "--out", out])
            print(f"resolution {args.resolution}, {args.memory_limit}, {suffix}: {peak:.0f} MiB")


if __name__ == "__main__":
    main()
