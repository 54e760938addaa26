"""The SPH core below mapper and solver: the kernels and the one way to compile them.

:mod:`sphooc.sph.kernels` holds the kernel shapes, their normalisations and the one way
to get a compiled kernel for a name (:func:`~sphooc.sph.kernels.get_kernel`,
:func:`~sphooc.sph.kernels.kernel_w`, :func:`~sphooc.sph.kernels.per_kernel`), used by
:mod:`sphooc.mapper`, :mod:`sphooc.solver` and :mod:`sphooc.analysis` alike. The
line-of-sight projected kernels are built from it by :mod:`sphooc.mapper.kernels2d`,
their only user. :mod:`sphooc.sph.threads` runs a compiled ``nogil`` kernel's per-thread
shares on Python threads (:func:`~sphooc.sph.threads.run_per_thread`), so that the
kernels compile without numba's parallel pipeline. It depends on numpy and numba only.
"""

from sphooc.sph.kernels import KERNEL_NAMES, Kernel, get_kernel, kernel_values, per_kernel

__all__ = [
    "KERNEL_NAMES",
    "Kernel",
    "get_kernel",
    "kernel_values",
    "per_kernel",
]
