"""A compact matrix-free implicit solver for SPH (anisotropic) thermal conduction."""
