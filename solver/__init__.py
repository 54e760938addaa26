"""A compact matrix-free implicit solver for SPH (anisotropic) thermal conduction.

Modules: :mod:`solver.neighbours` (cell-list neighbour search, CSR lists),
:mod:`solver.sph` (gather densities and Gadget smoothing lengths).
"""

from solver.neighbours import CellGrid, check_box_size, neighbour_lists
from solver.sph import kernel_neighbour_numbers, smoothing_lengths, sph_density

__all__ = [
    "CellGrid",
    "check_box_size",
    "kernel_neighbour_numbers",
    "neighbour_lists",
    "smoothing_lengths",
    "sph_density",
]
