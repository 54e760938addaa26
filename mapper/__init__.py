"""SPH-to-grid transformations: kernels, windows, SNSB binning, streaming gridders."""

from mapper.kernels import KERNEL_NAMES, get_kernel, kernel_function, kernel_values

__all__ = ["KERNEL_NAMES", "get_kernel", "kernel_function", "kernel_values"]
