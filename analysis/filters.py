"""Selection filters: ``applies_to(view)`` and ``mask(view)``, combined with ``& | ~``.

A :class:`Mask` is a boolean expression (:mod:`sphooc.analysis.expressions`) over the
fields of a particle type, evaluated chunk by chunk; the spatial filters are in
:mod:`sphooc.analysis.regions`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sphooc.analysis.expressions import (
    BoolOp,
    Expr,
    Not,
    boolean_values,
    parse_expression,
    unit_named,
)
from sphooc.errors import InputError, UnknownNameError

__all__ = [
    "Filter",
    "Mask",
    "as_filter",
]


# --- filters ------------------------------------------------------------------------
class Filter:
    """Base of the selection filters; ``&``, ``|`` and ``~`` combine them."""

    def applies_to(self, view: Any) -> bool:
        """Whether particles of ``view``'s type can pass at all."""
        return True

    def mask(self, view: Any) -> np.ndarray:
        """Boolean per row of ``view``."""
        raise NotImplementedError

    def field_names(self, view: Any) -> list[str]:
        """Names of the fields of ``view`` that :meth:`mask` reads."""
        raise InputError(
            f"selection {self!r} cannot be evaluated row range by row range (as Dask "
            "workers do): it does not say which fields it reads; map it without a client"
        )

    def on_rows(self, start: int, stop: int, data: Any) -> Filter:
        """The same filter for a view of the stored rows ``start:stop`` only.

        Every row's truth value must stay what it is in the whole view, so that
        workers can each evaluate their own rows (a Dask map of a selection).

        Parameters
        ----------
        start, stop : int
            The stored rows the view holds (its row 0 is stored row ``start``).
        data : SnapshotData
            The description of the view's snapshot (masks are bound to one).

        Returns
        -------
        Filter
            The filter for that view.
        """
        raise InputError(
            f"selection {self!r} cannot be evaluated row range by row range (as Dask "
            "workers do); map it without a client"
        )

    def __and__(self, other: Any) -> Filter:
        return _Combined("and", (self, as_filter(other)))

    def __or__(self, other: Any) -> Filter:
        return _Combined("or", (self, as_filter(other)))

    def __invert__(self) -> Filter:
        return _Inverted(self)


@dataclass(frozen=True, eq=False)
class _Combined(Filter):
    op: str
    parts: tuple[Filter, ...]

    def applies_to(self, view: Any) -> bool:
        flags = [p.applies_to(view) for p in self.parts]
        return all(flags) if self.op == "and" else any(flags)

    def mask(self, view: Any) -> np.ndarray:
        masks = [
            p.mask(view) if p.applies_to(view) else np.zeros(len(view), dtype=bool)
            for p in self.parts
        ]
        combine = np.logical_and if self.op == "and" else np.logical_or
        result = masks[0]
        for m in masks[1:]:
            result = combine(result, m)
        return result

    def field_names(self, view: Any) -> list[str]:
        return sorted({name for p in self.parts for name in p.field_names(view)})

    def on_rows(self, start: int, stop: int, data: Any) -> Filter:
        return _Combined(self.op, tuple(p.on_rows(start, stop, data) for p in self.parts))


@dataclass(frozen=True, eq=False)
class _Inverted(Filter):
    part: Filter

    def applies_to(self, view: Any) -> bool:
        return True

    def mask(self, view: Any) -> np.ndarray:
        if not self.part.applies_to(view):
            return np.ones(len(view), dtype=bool)
        return np.logical_not(self.part.mask(view))

    def field_names(self, view: Any) -> list[str]:
        return self.part.field_names(view)

    def on_rows(self, start: int, stop: int, data: Any) -> Filter:
        return _Inverted(self.part.on_rows(start, stop, data))


class Mask(Filter):
    """A property filter: a boolean expression over the fields of a particle type.

    Made by comparing fields (``snap.gas["Density"] > 1e-28 * u.g / u.cm**3``), combining
    masks with ``& | ~``, or parsing a string. Fields are compared in physical units.

    Parameters
    ----------
    expr : Expr
        The expression.
    number : int, optional
        Particle type the mask was made for (None: any type that has the fields).
    data : SnapshotData, optional
        The snapshot the fields came from; applying the mask to another is an error.
    """

    def __init__(self, expr: Expr, number: int | None = None, data: Any = None):
        self.expr = expr
        self.number = number
        self.data = data

    def _merge(self, other: Mask) -> tuple[int | None, Any]:
        if self.number is not None and other.number is not None and self.number != other.number:
            raise InputError(
                f"cannot combine a mask of type {self.number} with one of type {other.number}"
            )
        if self.data is not None and other.data is not None and self.data is not other.data:
            raise InputError("cannot combine masks made from different snapshots")
        number = self.number if self.number is not None else other.number
        return number, self.data if self.data is not None else other.data

    def __and__(self, other: Any) -> Filter:
        if isinstance(other, Mask):
            return Mask(BoolOp("and", (self.expr, other.expr)), *self._merge(other))
        return super().__and__(other)

    def __or__(self, other: Any) -> Filter:
        if isinstance(other, Mask):
            return Mask(BoolOp("or", (self.expr, other.expr)), *self._merge(other))
        return super().__or__(other)

    def __invert__(self) -> Mask:
        return Mask(Not(self.expr), self.number, self.data)

    def __bool__(self) -> bool:
        raise TypeError(
            "a field comparison is a lazy mask, not a truth value; combine masks with & | ~"
        )

    def field_names(self, view: Any) -> list[str]:
        """Names in the expression that are fields of ``view`` (others must be units)."""
        return sorted(name for name in self.expr.names() if name in view)

    def on_rows(self, start: int, stop: int, data: Any) -> Mask:
        # Elementwise: the same expression, bound to the view's description.
        return Mask(self.expr, self.number, None if self.data is None else data)

    def applies_to(self, view: Any) -> bool:
        if self.data is not None and view.data is not self.data:
            raise InputError(
                f"mask {self.expr} was made from another snapshot than {view.path}"
            )
        if self.number is not None and view.number != self.number:
            return False
        for name in self.expr.names():
            if name not in view:
                try:
                    unit_named(name)
                except KeyError:
                    return False
        return True

    def mask(self, view: Any) -> np.ndarray:
        names = self.field_names(view)
        if not names:
            value = boolean_values(self.expr.evaluate({}), self.expr)
            return np.broadcast_to(value, (len(view),)).copy()
        fields = {name: view[name] for name in names}
        out = np.empty(len(view), dtype=bool)
        position = 0
        for chunk in view.iter_chunks(names):
            env = {name: fields[name].quantity_of(chunk[name]) for name in names}
            result = self.expr.evaluate(env)
            value = boolean_values(result, self.expr)
            n = len(next(iter(chunk.values())))
            if value.shape != (n,):
                raise InputError(
                    f"selection {self.expr} gives shape {value.shape} per chunk of {n} rows; "
                    "it must give one truth value per particle (vector field compared?)"
                )
            out[position : position + n] = value
            position += n
        return out

    def validate(self, known_fields: set[str]) -> None:
        """Raise KeyError for a name that is no field of any type and no unit."""
        for name in self.expr.names():
            if name not in known_fields:
                try:
                    unit_named(name)
                except KeyError:
                    raise UnknownNameError(
                        f"selection {self.expr}: {name!r} is neither a field "
                        f"(known: {', '.join(sorted(known_fields))}) nor a unit"
                    ) from None

    def __repr__(self) -> str:
        return f"<Mask {self.expr} (type {self.number})>"


def as_filter(value: Any) -> Filter:
    """A filter from a Filter or an expression string.

    Parameters
    ----------
    value : Filter or str
        The filter, or a selection expression (see :func:`parse_expression`).

    Returns
    -------
    Filter
        The filter.
    """
    if isinstance(value, Filter):
        return value
    if isinstance(value, str):
        return Mask(parse_expression(value))
    raise TypeError(
        f"cannot select with {type(value).__name__}; use a region, a field comparison or "
        "an expression string"
    )
