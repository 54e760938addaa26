"""Whether the binning kernels are in numba's on-disk cache (or must compile first).

Every binning kernel is compiled with ``cache=True``: the first run on a machine (or
after an upgrade) compiles them, which takes tens of seconds; later processes load the
machine code from the cache in about a second. The command line says so in one line
before a cold start, so that a silent minute is not taken for a hang.
"""

from __future__ import annotations

from typing import Any

__all__ = ["deposit_kernels_cached", "is_cached"]


def is_cached(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds compiled code of ``dispatcher``.

    Parameters
    ----------
    dispatcher : numba dispatcher
        A function compiled with ``numba.njit(cache=True)``.

    Returns
    -------
    bool
        True when the cache index lists code of this very function (same bytecode and
        closure constants, this machine's code generator), for any signature; False
        for a cold cache, a function without ``cache=True``, or a stale index (its
        source changed).
    """
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None:
        return False
    try:
        # numba's own key, without the signature: (code generator, (bytecode, closure)).
        wanted = cache._index_key(None, dispatcher.targetctx.codegen())[1:]
        index = cache_file._load_index()
    except Exception:  # an unknown numba layout: say "not cached", at worst one line
        return False
    return any(tuple(key[1:]) == wanted for key in index)


def deposit_kernels_cached(ndim: int, kernel: str) -> bool:
    """Whether the binning kernel for ``ndim`` dimensions and ``kernel`` is cached.

    Parameters
    ----------
    ndim : int
        2 (projections) or 3 (grids).
    kernel : str
        SPH kernel name.

    Returns
    -------
    bool
        See :func:`is_cached`.
    """
    if ndim == 2:
        from sphooc.mapper._deposit2d import deposit_kernel_2d

        return is_cached(deposit_kernel_2d(kernel))
    from sphooc.mapper._deposit3d import deposit_kernel_3d

    return is_cached(deposit_kernel_3d(kernel))
