"""Spatial filters on ``Coordinates``: spheres, boxes, slabs and cylinders.

Plain numbers are code units (comoving); astropy Quantities are converted with the
snapshot's units. Distances wrap in a periodic box.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import astropy.units as u
import numpy as np

from sphooc.analysis.filters import Filter
from sphooc.errors import InputError

__all__ = [
    "Box",
    "Cylinder",
    "Region",
    "Slab",
    "Sphere",
]


def _code_length(value: Any, view: Any, what: str) -> np.ndarray:
    """Lengths in the code unit of ``view``'s Coordinates (comoving)."""
    if isinstance(value, u.Quantity):
        field = view["Coordinates"]
        factor = field.field_unit.factor(view.scale_factor, view.hubble)
        try:
            return np.asarray(value.to_value(field.unit) / factor, dtype=np.float64)
        except u.UnitConversionError as error:
            raise u.UnitConversionError(f"region {what}: {error}") from None
    return np.asarray(value, dtype=np.float64)


def _separation(positions: np.ndarray, centre: np.ndarray, view: Any) -> np.ndarray:
    delta = positions.astype(np.float64) - centre
    if view.periodic and view.box_size is not None:
        box = view.box_size
        delta -= box * np.round(delta / box)
    return delta


class Region(Filter):
    """A spatial filter on ``Coordinates``; plain numbers are code units (comoving)."""

    def applies_to(self, view: Any) -> bool:
        return "Coordinates" in view

    def mask(self, view: Any) -> np.ndarray:
        params = self._parameters(view)
        out = np.empty(len(view), dtype=bool)
        for start, stop, positions in view["Coordinates"].iter_blocks():
            out[start:stop] = self._inside(positions, view, *params)
        return out

    def field_names(self, view: Any) -> list[str]:
        return ["Coordinates"]

    def on_rows(self, start: int, stop: int, data: Any) -> Region:
        # Elementwise in the positions: the same region.
        return self

    def _parameters(self, view: Any) -> tuple[Any, ...]:
        raise NotImplementedError

    def _inside(self, positions: np.ndarray, view: Any, *params: Any) -> np.ndarray:
        raise NotImplementedError


def _check_vector(value: np.ndarray, what: str) -> np.ndarray:
    if value.shape != (3,) or not np.all(np.isfinite(value)):
        raise InputError(f"region {what} must be 3 finite numbers, got {value!r}")
    return value


def _check_axis(axis: int | str) -> int:
    names = {"x": 0, "y": 1, "z": 2}
    if isinstance(axis, str):
        if axis not in names:
            raise InputError(f"axis must be 0, 1, 2 or 'x', 'y', 'z', got {axis!r}")
        return names[axis]
    if axis not in (0, 1, 2):
        raise InputError(f"axis must be 0, 1, 2 or 'x', 'y', 'z', got {axis!r}")
    return int(axis)


class Sphere(Region):
    """Particles within ``radius`` of ``centre`` (periodic distances in periodic boxes).

    Parameters
    ----------
    centre : sequence of 3 floats or Quantity
        Centre (code units, or a physical Quantity).
    radius : float or Quantity
        Radius.
    """

    def __init__(self, centre: Sequence[float] | u.Quantity, radius: float | u.Quantity):
        self.centre, self.radius = centre, radius

    def _parameters(self, view: Any) -> tuple[Any, ...]:
        centre = _check_vector(_code_length(self.centre, view, "centre"), "centre")
        radius = float(_code_length(self.radius, view, "radius"))
        if not radius >= 0:
            raise InputError(f"sphere radius must be >= 0, got {self.radius!r}")
        return centre, radius

    def _inside(self, positions: np.ndarray, view: Any, centre: Any, radius: Any) -> np.ndarray:
        delta = _separation(positions, centre, view)
        return np.einsum("ij,ij->i", delta, delta) <= radius * radius

    def __repr__(self) -> str:
        return f"Sphere(centre={self.centre!r}, radius={self.radius!r})"


class Box(Region):
    """Particles with ``lower <= x < upper`` per axis (wrapping around periodic boxes).

    Parameters
    ----------
    lower, upper : sequence of 3 floats or Quantity
        Corners; in a periodic box ``upper`` may exceed the box (wrapped).
    """

    def __init__(self, lower: Sequence[float] | u.Quantity, upper: Sequence[float] | u.Quantity):
        self.lower, self.upper = lower, upper

    def _parameters(self, view: Any) -> tuple[Any, ...]:
        lower = _check_vector(_code_length(self.lower, view, "lower"), "lower")
        upper = _check_vector(_code_length(self.upper, view, "upper"), "upper")
        if np.any(upper < lower):
            raise InputError(f"box upper {upper} must not be below lower {lower}")
        return lower, upper

    def _inside(self, positions: np.ndarray, view: Any, lower: Any, upper: Any) -> np.ndarray:
        offset = positions.astype(np.float64) - lower
        if view.periodic and view.box_size is not None:
            offset = np.mod(offset, view.box_size)
            full = (upper - lower) >= view.box_size
            return np.all((offset < upper - lower) | full, axis=1)
        return np.all((offset >= 0) & (offset < upper - lower), axis=1)

    def __repr__(self) -> str:
        return f"Box(lower={self.lower!r}, upper={self.upper!r})"


class Slab(Region):
    """Particles with ``lower <= x[axis] < upper`` (wrapping in periodic boxes).

    Parameters
    ----------
    axis : int or {"x", "y", "z"}
        The axis.
    lower, upper : float or Quantity
        Bounds along it.
    """

    def __init__(self, axis: int | str, lower: float | u.Quantity, upper: float | u.Quantity):
        self.axis = _check_axis(axis)
        self.lower, self.upper = lower, upper

    def _parameters(self, view: Any) -> tuple[Any, ...]:
        lower = float(_code_length(self.lower, view, "lower"))
        upper = float(_code_length(self.upper, view, "upper"))
        if upper < lower:
            raise InputError(f"slab upper {upper} must not be below lower {lower}")
        return lower, upper

    def _inside(self, positions: np.ndarray, view: Any, lower: Any, upper: Any) -> np.ndarray:
        offset = positions[:, self.axis].astype(np.float64) - lower
        if view.periodic and view.box_size is not None:
            box = view.box_size[self.axis]
            if upper - lower >= box:
                return np.ones(len(positions), dtype=bool)
            return np.mod(offset, box) < upper - lower
        return (offset >= 0) & (offset < upper - lower)

    def __repr__(self) -> str:
        return f"Slab(axis={self.axis}, lower={self.lower!r}, upper={self.upper!r})"


class Cylinder(Region):
    """Particles within ``radius`` of the line through ``centre`` along ``axis``.

    Parameters
    ----------
    centre : sequence of 3 floats or Quantity
        A point on the axis (also the middle of the cylinder along it).
    radius : float or Quantity
        Radius.
    axis : int or {"x", "y", "z"}
        Direction of the cylinder axis.
    half_length : float or Quantity, optional
        Half of its length; infinite when omitted.
    """

    def __init__(
        self,
        centre: Sequence[float] | u.Quantity,
        radius: float | u.Quantity,
        axis: int | str = "z",
        half_length: float | u.Quantity | None = None,
    ):
        self.centre, self.radius = centre, radius
        self.axis = _check_axis(axis)
        self.half_length = half_length

    def _parameters(self, view: Any) -> tuple[Any, ...]:
        centre = _check_vector(_code_length(self.centre, view, "centre"), "centre")
        radius = float(_code_length(self.radius, view, "radius"))
        if not radius >= 0:
            raise InputError(f"cylinder radius must be >= 0, got {self.radius!r}")
        half = np.inf if self.half_length is None else float(
            _code_length(self.half_length, view, "half_length")
        )
        return centre, radius, half

    def _inside(
        self, positions: np.ndarray, view: Any, centre: Any, radius: Any, half: Any
    ) -> np.ndarray:
        delta = _separation(positions, centre, view)
        across = [a for a in range(3) if a != self.axis]
        r2 = delta[:, across[0]] ** 2 + delta[:, across[1]] ** 2
        return (r2 <= radius * radius) & (np.abs(delta[:, self.axis]) <= half)

    def __repr__(self) -> str:
        return (f"Cylinder(centre={self.centre!r}, radius={self.radius!r}, axis={self.axis}, "
                f"half_length={self.half_length!r})")
