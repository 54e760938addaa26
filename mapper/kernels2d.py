"""Line-of-sight projected SPH kernels w2D (eq. VI-23, VI-24), tabulated in q^2.

The projection of a kernel with support H along one axis is
``W2D(b, H) = w2D(b / H) / H**2`` with

    w2D(b) = integral over l from -sqrt(1 - b^2) to sqrt(1 - b^2) of w3(sqrt(b^2 + l^2)) dl

(eq. VI-24, ``w3`` the kernel normalised in three dimensions). It is tabulated once per
kernel on ``TABLE_SIZE + 1`` equidistant nodes in ``u = b^2`` (so a compiled caller needs
no square root per pixel) and evaluated by linear interpolation in ``u``. The table is
rescaled so that the interpolant itself integrates to exactly one in 2D
(``pi * trapezoid(table) == 1``); the rescaling is ~1e-10, far below the quadrature
agreement that the tests check.

The nodes are computed with Gauss-Legendre quadrature (``scipy.special.roots_legendre``)
after the substitution ``l = b sinh(s)``, which makes the integrand an entire function
of ``s`` on each polynomial piece of the kernel, so the quadrature converges to rounding.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
from functools import cache
from pathlib import Path

import numpy as np
from scipy.special import roots_legendre

from sphooc.errors import InputError
from sphooc.sph.kernels import get_kernel, kernel_values

__all__ = [
    "TABLE_SIZE",
    "projected_kernel_quad",
    "projected_kernel_table",
    "projected_kernel_values",
]

#: Number of intervals of the table in u = (b/H)^2; 2^16 keeps the linear interpolation
#: within ~3e-9 of the peak value while the table (512 KiB) stays cache-sized, and under
#: numba's limit (1 MB) for constant arrays in functions cached on disk.
TABLE_SIZE: int = 1 << 16

# Breaks of the piecewise polynomial kernels (a superset for all of them).
_BREAKS = (0.0, 1.0 / 3.0, 0.5, 2.0 / 3.0, 1.0)
_SUBINTERVALS = 16
_ORDER = 20


# Nodes of the table evaluated together: the quadrature's temporaries are (nodes,
# _ORDER) arrays, so all 2^16 at once took about 65 MiB beside a command's budget.
_NODES_AT_ONCE = 4096


def _projected_nodes(name: str, b: np.ndarray) -> np.ndarray:
    """w2D(b) for ``b`` in (0, 1) by Gauss-Legendre in s, with l = b sinh(s)."""
    return np.concatenate([_projected_nodes_at_once(name, b[i:i + _NODES_AT_ONCE])
                           for i in range(0, b.size, _NODES_AT_ONCE)] or [np.zeros(0)])


def _projected_nodes_at_once(name: str, b: np.ndarray) -> np.ndarray:
    nodes, weights = roots_legendre(_ORDER)
    total = np.zeros(b.size)
    for qa, qb in itertools.pairwise(_BREAKS):
        active = b < qb
        if not np.any(active):
            continue
        bb = b[active]
        s_lo = np.arccosh(np.maximum(qa, bb) / bb)
        s_hi = np.arccosh(qb / bb)
        width = (s_hi - s_lo) / _SUBINTERVALS
        piece = np.zeros(bb.size)
        for k in range(_SUBINTERVALS):
            centre = s_lo + (k + 0.5) * width
            s = centre[:, None] + 0.5 * width[:, None] * nodes[None, :]
            q = bb[:, None] * np.cosh(s)
            # Rounding can put q a hair outside [qa, qb]: clip into the piece so that the
            # polynomial of this piece is the one evaluated.
            q = np.clip(q, qa, qb)
            integrand = kernel_values(name, q, 3) * q
            piece += 0.5 * width * (integrand @ weights)
        total[active] += 2.0 * piece
    return total


def _projected_at_zero(name: str) -> float:
    nodes, weights = roots_legendre(_ORDER)
    total = 0.0
    for qa, qb in itertools.pairwise(_BREAKS):
        l = 0.5 * (qb - qa) * nodes + 0.5 * (qa + qb)
        total += 0.5 * (qb - qa) * float(weights @ kernel_values(name, l, 3))
    return 2.0 * total


def _table_cache_file(name: str) -> Path | None:
    """Where the table of ``name`` is kept between processes (beside numba's cache).

    The name carries a hash of the code that computes it (this module and the SPH
    kernels), so that a changed kernel or quadrature never reads an old table.
    """
    from sphooc.sph import kernels as sph_kernels

    digest = hashlib.sha256()
    for module in (__file__, sph_kernels.__file__):
        digest.update(Path(module).read_bytes())
    stem = f"w2d-{name}-{TABLE_SIZE}-{digest.hexdigest()[:16]}.npy"
    configured = os.environ.get("NUMBA_CACHE_DIR")
    places = [Path(configured)] if configured else []
    places += [Path(__file__).parent / "__pycache__",
               Path.home() / ".cache" / "sphooc"]
    for place in places:
        try:
            place.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(place, os.W_OK):
            return place / stem
    return None


def _load_table(path: Path | None) -> np.ndarray | None:
    if path is None or not path.exists():
        return None
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    ok = values.shape == (TABLE_SIZE + 2,) and values.dtype == np.float64
    return values if ok and np.all(np.isfinite(values)) else None


def _save_table(path: Path | None, values: np.ndarray) -> None:
    if path is None:
        return
    partial = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(partial, "wb") as handle:
            np.save(handle, values, allow_pickle=False)
        os.replace(partial, path)  # whole or absent, also with other processes at it
    except OSError:
        partial.unlink(missing_ok=True)


@cache
def projected_kernel_table(name: str) -> np.ndarray:
    """Tabulated projected kernel of ``name`` on nodes ``u_i = i / TABLE_SIZE``.

    Parameters
    ----------
    name : str
        Kernel name, one of :data:`sphooc.sph.kernels.KERNEL_NAMES`.

    Returns
    -------
    numpy.ndarray
        Read-only float64 array of length ``TABLE_SIZE + 2``: ``w2D(sqrt(u_i))`` for
        ``i = 0 .. TABLE_SIZE`` (the last node, ``u = 1``, is zero) and one more zero so
        that interpolation at ``u = 1`` reads inside the array. Dimensionless;
        ``W2D(b, H) = table(b^2 / H^2) / H^2`` integrates to one over the plane.
    """
    get_kernel(name)  # validates the name
    # Computing the table takes seconds; a later process loads it from disk instead.
    where = _table_cache_file(name)
    values = _load_table(where)
    if values is None:
        values = _compute_table(name)
        _save_table(where, values)
    values.setflags(write=False)
    return values


def _compute_table(name: str) -> np.ndarray:
    """The table of :func:`projected_kernel_table`, computed by quadrature."""
    u = np.arange(TABLE_SIZE + 1, dtype=np.float64) / TABLE_SIZE
    values = np.zeros(TABLE_SIZE + 2)
    values[0] = _projected_at_zero(name)
    values[1:TABLE_SIZE] = _projected_nodes(name, np.sqrt(u[1:TABLE_SIZE]))
    # The 2D integral of the linear interpolant in u: 2 pi b db = pi du.
    integral = math.pi * (values[:TABLE_SIZE + 1].sum() - 0.5 * values[0]) / TABLE_SIZE
    values /= integral
    return values


def projected_kernel_values(name: str, b: np.ndarray | float) -> np.ndarray:
    """Interpolated projected kernel ``w2D(b)`` (the values compiled callers see).

    Parameters
    ----------
    name : str
        Kernel name.
    b : array_like
        Dimensionless impact parameters ``b / H`` (non-negative), any shape.

    Returns
    -------
    numpy.ndarray
        ``w2D(b)``, float64, same shape as ``b``; zero for ``b >= 1``.
    """
    b_array = np.asarray(b, dtype=np.float64)
    if b_array.size and not np.all(b_array >= 0.0):
        raise InputError("b must be non-negative and not NaN")
    table = projected_kernel_table(name)
    x = np.minimum(b_array * b_array, 1.0) * TABLE_SIZE
    k = x.astype(np.int64)
    frac = x - k
    return table[k] + frac * (table[k + 1] - table[k])


def projected_kernel_quad(name: str, b: float) -> float:
    """Direct adaptive quadrature (scipy ``quad``) of eq. VI-24 at one ``b``.

    Slow; meant for checking the table.

    Parameters
    ----------
    name : str
        Kernel name.
    b : float
        Dimensionless impact parameter ``b / H`` in [0, 1).

    Returns
    -------
    float
        ``w2D(b)`` (dimensionless).
    """
    from scipy.integrate import quad

    if not 0.0 <= b < 1.0:
        return 0.0
    half = math.sqrt(1.0 - b * b)
    points = [math.sqrt(q * q - b * b) for q in _BREAKS[1:-1] if q > b]

    def integrand(l: float) -> float:
        return float(kernel_values(name, math.sqrt(b * b + l * l), 3))

    value, _ = quad(integrand, 0.0, half, points=points or None, epsabs=1e-15, epsrel=1e-13,
                    limit=200)
    return 2.0 * value

