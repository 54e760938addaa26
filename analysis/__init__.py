"""Snapshots, units, selections, halos, profiles, power spectra and the command line."""

from analysis.io import detect_format
from analysis.select import Box, Cylinder, Mask, Slab, Sphere, parse_expression
from analysis.snapshot import SPECIES, Field, Snapshot, Species, load
from analysis.units import CodeUnits, FieldUnit

__all__ = [
    "SPECIES",
    "Box",
    "CodeUnits",
    "Cylinder",
    "Field",
    "FieldUnit",
    "Mask",
    "Slab",
    "Snapshot",
    "Species",
    "Sphere",
    "detect_format",
    "load",
    "parse_expression",
]
