"""SPH kernels with compact support H (Dehnen & Aly 2012 convention), for every layer.

Every kernel is written as ``W(r, H) = w(q) / H**ndim`` with ``q = r / H`` and
``w(q) = 0`` for ``q >= 1``; ``w`` is normalised so that ``W`` integrates to one in
``ndim`` = 1, 2 or 3 dimensions. Smoothing lengths handed to sphooc are these support
radii H (Gadget's ``SmoothingLength``); readers of other conventions convert.

One way to get a compiled kernel for a name, in mapper, solver and analysis alike:
``get_kernel(name).index`` is the kernel's number, and the numba functions
:func:`kernel_w` and :func:`kernel_dw` (``w(q)`` and ``dw/dq`` normalised in ``ndim``
dimensions) take it as their first argument. Compiled code calls them with that number:

* passed as an ordinary argument, the call is a switch over the five kernels, so one
  compiled function serves every kernel and is cached on disk (``cache=True``) once;
* captured as a constant by a function that :func:`per_kernel` builds once per kernel
  name, the switch folds away and the call compiles to that one kernel (the deposit
  loops, where it lets the compiler vectorise).

Never pass a compiled kernel *function* to a compiled caller, nor capture one in a
closure: the caller could then not be cached on disk and would compile again in every
process.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numba
import numpy as np

from sphooc.errors import InputError

__all__ = [
    "KERNEL_NAMES",
    "Kernel",
    "get_kernel",
    "kernel_dw",
    "kernel_dw_call",
    "kernel_shape",
    "kernel_shape_dq",
    "kernel_values",
    "kernel_w",
    "kernel_w_call",
    "per_kernel",
]


@numba.njit(cache=True, inline="always")
def _cubic_spline(q: float) -> float:
    if q < 0.5:
        return 1.0 - 6.0 * q * q + 6.0 * q * q * q
    if q < 1.0:
        t = 1.0 - q
        return 2.0 * t * t * t
    return 0.0


@numba.njit(cache=True, inline="always")
def _cubic_spline_dq(q: float) -> float:
    if q < 0.5:
        return -12.0 * q + 18.0 * q * q
    if q < 1.0:
        t = 1.0 - q
        return -6.0 * t * t
    return 0.0


@numba.njit(cache=True, inline="always")
def _quintic_spline(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t1 = 1.0 - q
    value = t1 * t1 * t1 * t1 * t1
    if q < 2.0 / 3.0:
        t2 = 2.0 / 3.0 - q
        value -= 6.0 * t2 * t2 * t2 * t2 * t2
    if q < 1.0 / 3.0:
        t3 = 1.0 / 3.0 - q
        value += 15.0 * t3 * t3 * t3 * t3 * t3
    return value


@numba.njit(cache=True, inline="always")
def _quintic_spline_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t1 = 1.0 - q
    value = -5.0 * t1 * t1 * t1 * t1
    if q < 2.0 / 3.0:
        t2 = 2.0 / 3.0 - q
        value += 30.0 * t2 * t2 * t2 * t2
    if q < 1.0 / 3.0:
        t3 = 1.0 / 3.0 - q
        value -= 75.0 * t3 * t3 * t3 * t3
    return value


# Wendland functions: the 1D members differ from the 2D/3D ones (Wendland 1995).
@numba.njit(cache=True, inline="always")
def _wendland_c2_1d(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    return t * t * t * (1.0 + 3.0 * q)


@numba.njit(cache=True, inline="always")
def _wendland_c2_1d_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    return -12.0 * q * t * t


@numba.njit(cache=True, inline="always")
def _wendland_c2(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return t2 * t2 * (1.0 + 4.0 * q)


@numba.njit(cache=True, inline="always")
def _wendland_c2_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    return -20.0 * q * t * t * t


@numba.njit(cache=True, inline="always")
def _wendland_c4_1d(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return t2 * t2 * t * (1.0 + 5.0 * q + 8.0 * q * q)


@numba.njit(cache=True, inline="always")
def _wendland_c4_1d_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return -14.0 * q * t2 * t2 * (1.0 + 4.0 * q)


@numba.njit(cache=True, inline="always")
def _wendland_c4(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return t2 * t2 * t2 * (1.0 + 6.0 * q + 35.0 / 3.0 * q * q)


@numba.njit(cache=True, inline="always")
def _wendland_c4_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return -56.0 / 3.0 * q * t2 * t2 * t * (1.0 + 5.0 * q)


@numba.njit(cache=True, inline="always")
def _wendland_c6_1d(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return t2 * t2 * t2 * t * (1.0 + 7.0 * q + 19.0 * q * q + 21.0 * q * q * q)


@numba.njit(cache=True, inline="always")
def _wendland_c6_1d_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    return -6.0 * q * t2 * t2 * t2 * (3.0 + 18.0 * q + 35.0 * q * q)


@numba.njit(cache=True, inline="always")
def _wendland_c6(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    t4 = t2 * t2
    return t4 * t4 * (1.0 + 8.0 * q + 25.0 * q * q + 32.0 * q * q * q)


@numba.njit(cache=True, inline="always")
def _wendland_c6_dq(q: float) -> float:
    if q >= 1.0:
        return 0.0
    t = 1.0 - q
    t2 = t * t
    t4 = t2 * t2
    return -22.0 * q * t4 * t2 * t * (1.0 + 7.0 * q + 16.0 * q * q)


@numba.njit(cache=True, inline="always")
def kernel_shape(index: int, ndim: int, q: float) -> float:
    """Unnormalised shape ``f(q)`` of kernel number ``index`` in ``ndim`` dimensions.

    ``index`` is :attr:`Kernel.index`; when it and ``ndim`` are compile-time constants
    in the caller the branches fold to one kernel.
    """
    if index == 0:
        return _cubic_spline(q)
    if index == 1:
        return _quintic_spline(q)
    if ndim == 1:  # the Wendland functions of 1D differ from those of 2D and 3D
        if index == 2:
            return _wendland_c2_1d(q)
        if index == 3:
            return _wendland_c4_1d(q)
        return _wendland_c6_1d(q)
    if index == 2:
        return _wendland_c2(q)
    if index == 3:
        return _wendland_c4(q)
    return _wendland_c6(q)


@numba.njit(cache=True, inline="always")
def kernel_shape_dq(index: int, ndim: int, q: float) -> float:
    """Derivative ``df/dq`` of :func:`kernel_shape` (same arguments)."""
    if index == 0:
        return _cubic_spline_dq(q)
    if index == 1:
        return _quintic_spline_dq(q)
    if ndim == 1:
        if index == 2:
            return _wendland_c2_1d_dq(q)
        if index == 3:
            return _wendland_c4_1d_dq(q)
        return _wendland_c6_1d_dq(q)
    if index == 2:
        return _wendland_c2_dq(q)
    if index == 3:
        return _wendland_c4_dq(q)
    return _wendland_c6_dq(q)


# Normalisation constants C_d per kernel number (rows) and dimension (columns), so that
# w(q) = C_d f(q) integrates to one in d dimensions. Compiled callers see the array as a
# constant.
_NORMS = np.array([
    [4.0 / 3.0, 40.0 / (7.0 * math.pi), 8.0 / math.pi],
    [243.0 / 40.0, 15309.0 / (478.0 * math.pi), 2187.0 / (40.0 * math.pi)],
    [5.0 / 4.0, 7.0 / math.pi, 21.0 / (2.0 * math.pi)],
    [3.0 / 2.0, 9.0 / math.pi, 495.0 / (32.0 * math.pi)],
    [55.0 / 32.0, 78.0 / (7.0 * math.pi), 1365.0 / (64.0 * math.pi)],
])  # fmt: skip
_NORMS.setflags(write=False)


@numba.njit(cache=True, inline="always")
def kernel_w(index: int, ndim: int, q: float) -> float:
    """Normalised kernel ``w(q)``, ``q = r / H``: ``W(r, H) = w(r / H) / H**ndim``.

    Parameters
    ----------
    index : int
        Kernel number, :attr:`Kernel.index` of :func:`get_kernel`.
    ndim : int
        Dimension of the normalisation (1, 2 or 3).
    q : float
        Dimensionless radius ``r / H`` (non-negative); ``w = 0`` for ``q >= 1``.
    """
    return _NORMS[index, ndim - 1] * kernel_shape(index, ndim, q)


@numba.njit(cache=True, inline="always")
def kernel_dw(index: int, ndim: int, q: float) -> float:
    """``dw/dq`` of :func:`kernel_w`; the gradient of ``W`` is ``dw/dq / H**(ndim+1) * r/r``.

    Parameters
    ----------
    index, ndim, q :
        As for :func:`kernel_w`.
    """
    return _NORMS[index, ndim - 1] * kernel_shape_dq(index, ndim, q)


# Each call site of kernel_w / kernel_dw with a run-time kernel number inlines (and
# compiles) every kernel's branches: right in the hot per-pair loops of the solver, where
# the call would cost time, but seconds of compilation for nothing elsewhere. These
# twins are plain calls, compiled once per signature; the arithmetic is the same (none of
# their callers uses fastmath), so are the results.
@numba.njit(cache=True)
def kernel_w_call(index: int, ndim: int, q: float) -> float:
    """:func:`kernel_w` as a plain call, not inlined (for code off the hot path).

    Parameters
    ----------
    index, ndim, q :
        As for :func:`kernel_w`.
    """
    return kernel_w(index, ndim, q)


@numba.njit(cache=True)
def kernel_dw_call(index: int, ndim: int, q: float) -> float:
    """:func:`kernel_dw` as a plain call, not inlined (for code off the hot path).

    Parameters
    ----------
    index, ndim, q :
        As for :func:`kernel_w`.
    """
    return kernel_dw(index, ndim, q)


@dataclass(frozen=True, slots=True)
class Kernel:
    """One SPH kernel: its number for compiled code and its normalisation constants.

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"cubic_spline"``.
    index : int
        Its number, the first argument of :func:`kernel_w`, :func:`kernel_dw`,
        :func:`kernel_shape` and :func:`kernel_shape_dq`.
    default_neighbours : int
        The customary neighbour number in 3D for this kernel (Dehnen & Aly 2012).
    """

    name: str
    index: int
    default_neighbours: int

    @property
    def norms(self) -> tuple[float, float, float]:
        """Constants ``C_d`` with ``w(q) = C_d f(q)`` integrating to one in 1, 2, 3 D."""
        return tuple(float(c) for c in _NORMS[self.index])  # type: ignore[return-value]

    def norm(self, ndim: int) -> float:
        """Normalisation constant of the kernel in ``ndim`` dimensions (1, 2 or 3)."""
        return float(_NORMS[self.index, _check_ndim(ndim) - 1])


_KERNELS: dict[str, Kernel] = {
    kernel.name: kernel
    for kernel in (
        Kernel("cubic_spline", 0, 64),
        Kernel("quintic_spline", 1, 128),
        Kernel("wendland_c2", 2, 100),
        Kernel("wendland_c4", 3, 200),
        Kernel("wendland_c6", 4, 295),
    )
}

KERNEL_NAMES: tuple[str, ...] = tuple(_KERNELS)


def _check_ndim(ndim: int) -> int:
    if ndim not in (1, 2, 3):
        raise InputError(f"ndim must be 1, 2 or 3, got {ndim!r}")
    return ndim


def get_kernel(name: str) -> Kernel:
    """Return the :class:`Kernel` registered under ``name``.

    Parameters
    ----------
    name : str
        One of :data:`KERNEL_NAMES`.

    Returns
    -------
    Kernel
        Its number for compiled code and its normalisation.

    Raises
    ------
    sphooc.errors.InputError
        If ``name`` is not a known kernel; the message lists the known ones.
    """
    try:
        return _KERNELS[name]
    except (KeyError, TypeError):
        raise InputError(
            f"unknown kernel {name!r}; expected one of {', '.join(KERNEL_NAMES)}"
        ) from None


_Compiled = TypeVar("_Compiled")


def per_kernel(factory: Callable[[Kernel], _Compiled]) -> Callable[[str], _Compiled]:
    """Turn ``factory(kernel)`` into ``compiled(name)``, built once per kernel name.

    The factory returns a compiled function specialised to one kernel: a numba function
    with ``cache=True`` that captures only plain constants (``kernel.index``, a norm, a
    table) and calls :func:`kernel_w` and its kin with them, so that it compiles to that
    kernel alone and is cached on disk, keyed by those constants.

    Parameters
    ----------
    factory : callable
        ``factory(kernel: Kernel) -> compiled function``.

    Returns
    -------
    callable
        ``compiled(name)``: the factory's function for the kernel called ``name``, made
        on the first request (thread-safe) and kept; raises
        :class:`sphooc.errors.InputError` for an unknown name.
    """
    built: dict[str, _Compiled] = {}
    lock = threading.Lock()

    def compiled(name: str) -> _Compiled:
        kernel = get_kernel(name)
        with lock:
            if name not in built:
                built[name] = factory(kernel)
            return built[name]

    compiled.__name__ = compiled.__qualname__ = getattr(factory, "__name__", "compiled")
    compiled.__doc__ = factory.__doc__
    return compiled


@numba.njit(cache=True)
def _evaluate(index: int, ndim: int, derivative: bool, q: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.size):
        if derivative:
            out[i] = kernel_dw_call(index, ndim, q[i])
        else:
            out[i] = kernel_w_call(index, ndim, q[i])


def kernel_values(
    name: str, q: np.ndarray | float, ndim: int = 3, derivative: bool = False
) -> np.ndarray:
    """Evaluate the normalised kernel (or its q-derivative) on an array of ``q``.

    Parameters
    ----------
    name : str
        Kernel name, one of :data:`KERNEL_NAMES`.
    q : array_like
        Dimensionless radii ``r / H``, any shape, must be non-negative.
    ndim : int
        Dimension of the normalisation (1, 2 or 3).
    derivative : bool
        Return ``dw/dq`` instead of ``w``.

    Returns
    -------
    numpy.ndarray
        ``w(q)`` (or ``dw/dq``), float64, same shape as ``q``.
    """
    q_array = np.asarray(q, dtype=np.float64)
    if q_array.size and not np.all(q_array >= 0.0):
        raise InputError("q must be non-negative and not NaN")
    index = get_kernel(name).index
    out = np.empty(q_array.size, dtype=np.float64)
    _evaluate(index, _check_ndim(ndim), bool(derivative),
              np.ascontiguousarray(q_array).reshape(-1), out)
    return out.reshape(q_array.shape)
