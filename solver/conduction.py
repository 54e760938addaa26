"""The implicit SPH conduction matrix (seed ch. VIII-3), matrix-free.

Code units throughout: ``du/dt = rho**-1 div(kappa grad T)`` with ``T = u / c_v`` and the
per-particle tensors of :mod:`sphooc.solver.conductivity`. Backward Euler in time gives
eq. VIII-47 for the new energies. Multiplying row ``i`` by ``m_i`` makes the system
symmetric:

    m_i u_i' + sum_j K_ij (u_i' - u_j') = m_i u_i,    K_ij = K_ji,

so the total energy ``sum m u`` is conserved up to the solver residual.
:class:`ConductionOperator` is this matrix as a :class:`scipy.sparse.linalg.LinearOperator`
that recomputes ``K_ij`` from the particles on every product (see
:mod:`sphooc.solver._conduction_kernels`). The time step that inverts it lives in
:mod:`sphooc.solver.stepping`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Literal

import numpy as np
from scipy.sparse import csr_matrix, diags
from scipy.sparse.linalg import LinearOperator

from sphooc.errors import InputError
from sphooc.solver import _conduction_kernels as _kernels
from sphooc.solver._checks import check_box_size, check_positions, per_particle
from sphooc.solver.conductivity import conduction_tensors
from sphooc.solver.neighbours import neighbour_lists
from sphooc.sph.kernels import get_kernel

__all__ = ["PIECE_PAIRS", "ConductionOperator", "conduction_operator"]

#: Bound on the neighbour pairs of one call of a compiled pair kernel (0.05-0.2 s on a
#: loaded core). Python handles signals (Ctrl-C, SIGTERM) only between two compiled
#: calls, so every product and pass over the pairs runs in pieces of whole rows.
PIECE_PAIRS: int = 1 << 21


class ConductionOperator(LinearOperator):
    """The mass-weighted implicit conduction matrix ``S = M + L``, matrix-free.

    ``(S x)_i = m_i x_i + sum_j K_ij (x_i - x_j)`` with the pair coefficients of
    :mod:`solver._conduction_kernels`, computed on every product in parallel numba over
    the symmetric neighbour lists. Build it with :func:`conduction_operator`.

    Attributes
    ----------
    masses : (n,) float64
    offsets : (n + 1,) int64
        CSR row starts of the symmetric neighbour lists (self excluded).
    indices : (nnz,) int64 array, or an object with ``iter_blocks(const=True)``
        Neighbour indices (an ``ooc.ManagedArray`` when stored out of core).
    """

    def __init__(
        self,
        positions: np.ndarray,
        masses: np.ndarray,
        volumes: np.ndarray,
        smoothing_lengths: np.ndarray,
        tensors: np.ndarray,
        dt: float,
        offsets: np.ndarray,
        indices: Any,
        *,
        box: np.ndarray | None,
        kernel: str,
    ) -> None:
        n = masses.size
        super().__init__(dtype=np.dtype(np.float64), shape=(n, n))
        self.positions = positions
        self.masses = masses
        self.volumes = volumes
        self.smoothing_lengths = smoothing_lengths
        self.tensors = tensors
        self.dt = float(dt)
        self.offsets = offsets
        self.indices = indices
        self.periodic = box is not None
        self.box = np.ones(3) if box is None else box
        self.kernel = kernel
        self._kernel_index = get_kernel(kernel).index
        self._inverse_hsml = 1.0 / smoothing_lengths
        self._matrix: Any = None

    def blocks(self) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield ``(start, stop, indices[start:stop])`` over the neighbour index array."""
        if hasattr(self.indices, "iter_blocks"):
            yield from self.indices.iter_blocks(const=True)
        else:
            yield 0, int(self.indices.size), self.indices

    def _each_block(self, run: Any) -> None:
        # Calls run(part, start, row_first, row_stop) for every non-empty index block, in
        # pieces of whole rows of at most PIECE_PAIRS pairs (a longer row is a piece of its
        # own), so that a signal acts between two calls. Each row's part of a block is
        # summed in one call, as without pieces: the results do not depend on them.
        offsets = self.offsets
        for start, stop, block in self.blocks():
            if stop <= start:
                continue
            row_first = max(int(np.searchsorted(offsets, start, side="right")) - 1, 0)
            row_stop = min(int(np.searchsorted(offsets, stop, side="left")), self.shape[0])
            block = np.ascontiguousarray(block, dtype=np.int64)
            row = row_first
            while row < row_stop:
                limit = max(int(offsets[row]), start) + PIECE_PAIRS
                end = int(np.searchsorted(offsets, limit, side="right")) - 1
                end = min(max(end, row + 1), row_stop)
                lo = max(int(offsets[row]), start)
                hi = min(int(offsets[end]), stop)
                run(block[lo - start : hi - start], lo, row, end)
                row = end

    def _pair_sums(
        self, action: int, x: np.ndarray, coefficients: np.ndarray | None = None
    ) -> np.ndarray:
        out = np.zeros(self.shape[0])
        unused = np.zeros(1)

        def run(block: np.ndarray, start: int, row_first: int, row_stop: int) -> None:
            _kernels.pair_sums(
                action,
                self._kernel_index,
                x,
                out,
                coefficients[start : start + block.size] if coefficients is not None else unused,
                block,
                start,
                self.offsets,
                row_first,
                row_stop,
                self.positions,
                self.box,
                self.periodic,
                self._inverse_hsml,
                self.volumes,
                self.tensors,
                self.dt,
            )

        self._each_block(run)
        return out

    def pair_coefficients(self) -> np.ndarray:
        """All ``K_ij`` in the order of the neighbour index array, (nnz,) float64."""
        coefficients = np.empty(int(self.offsets[-1]))
        self._pair_sums(_kernels.ACTION_COEFFICIENTS, np.zeros(self.shape[0]), coefficients)
        return coefficients

    def to_sparse(self) -> csr_matrix:
        """The matrix ``S`` as an explicit :class:`scipy.sparse.csr_matrix` (n, n).

        Costs 12 bytes per neighbour pair; meant for tests, diagnostics and repeated
        steps of small problems (see :meth:`store_matrix`).
        """
        n = self.shape[0]
        coefficients = self.pair_coefficients()
        indices = self.indices
        if hasattr(indices, "iter_blocks"):
            indices = np.concatenate([block for _, _, block in self.blocks()])
        off_diagonal = csr_matrix((-coefficients, indices, self.offsets), shape=(n, n))
        diagonal = self.masses - np.asarray(off_diagonal.sum(axis=1)).ravel()
        return (off_diagonal + diags(diagonal)).tocsr()

    def store_matrix(self) -> None:
        """Keep the explicit matrix and use it for all later products.

        Trades 12 bytes per pair of memory for much cheaper products when the same
        particles are stepped many times; the products equal the matrix-free ones to
        rounding.
        """
        self._matrix = self.to_sparse()

    def with_time_step(self, dt: float) -> ConductionOperator:
        """The same operator for another time step ``dt`` (the pair terms scale with dt).

        Shares the particle arrays and neighbour lists; a stored matrix is rescaled.
        """
        if not (np.isfinite(dt) and dt > 0.0):
            raise InputError(f"dt must be finite and positive, got {dt!r}")
        other = ConductionOperator(
            self.positions,
            self.masses,
            self.volumes,
            self.smoothing_lengths,
            self.tensors,
            dt,
            self.offsets,
            self.indices,
            box=self.box if self.periodic else None,
            kernel=self.kernel,
        )
        if self._matrix is not None:
            mass = diags(self.masses)
            other._matrix = ((self._matrix - mass) * (dt / self.dt) + mass).tocsr()
        return other

    def _matvec(self, x: np.ndarray) -> np.ndarray:
        vector = np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1))
        if self._matrix is not None:
            return self._matrix @ vector
        return self.masses * vector + self._pair_sums(_kernels.ACTION_APPLY, vector)

    def _rmatvec(self, x: np.ndarray) -> np.ndarray:
        return self._matvec(x)  # S is symmetric

    def diagonal(self) -> np.ndarray:
        """Diagonal ``m_i + sum_j K_ij`` of the matrix (the Jacobi preconditioner)."""
        if self._matrix is not None:
            return self._matrix.diagonal()
        return self.masses + self._pair_sums(_kernels.ACTION_DIAGONAL, np.zeros(self.shape[0]))

    def backward_flux(self, internal_energy: np.ndarray) -> tuple[float, float]:
        """Heat exchanged against the temperature difference, and all heat exchanged.

        Parameters
        ----------
        internal_energy : (n,) float64
            Specific internal energies.

        Returns
        -------
        backward : float
            ``sum over pairs with K_ij < 0 of |K_ij (u_i - u_j)|`` (energy units, per
            step, each pair counted once): heat flowing from cold to hot.
        total : float
            ``sum over all pairs of |K_ij (u_i - u_j)|``, counted once.
        """
        u = np.ascontiguousarray(internal_energy, dtype=np.float64)
        # Row sums count every pair twice.
        backward = max(0.0, -0.5 * float(self._pair_sums(_kernels.ACTION_BACKWARD, u).sum()))
        total = 0.5 * float(self._pair_sums(_kernels.ACTION_MAGNITUDE, u).sum())
        return backward, total

    def temperature_gradient(self, temperature: np.ndarray) -> np.ndarray:
        """SPH gather estimate of ``grad T`` per particle, (n, 3)."""
        values = np.ascontiguousarray(temperature, dtype=np.float64)
        out = np.zeros((self.shape[0], 3))

        def run(block: np.ndarray, start: int, row_first: int, row_stop: int) -> None:
            _kernels.gather_gradient(
                self._kernel_index,
                values,
                out,
                block,
                start,
                self.offsets,
                row_first,
                row_stop,
                self.positions,
                self.box,
                self.periodic,
                self.smoothing_lengths,
                self.volumes,
            )

        self._each_block(run)
        return out


def conduction_operator(
    positions: np.ndarray,
    masses: np.ndarray | float,
    densities: np.ndarray,
    smoothing_lengths: np.ndarray,
    dt: float,
    conductivity: np.ndarray | float,
    *,
    magnetic_field: np.ndarray | None = None,
    mode: Literal["isotropic", "anisotropic", "isotropised"] = "isotropic",
    box_size: float | np.ndarray | None = None,
    kernel: str = "cubic_spline",
    heat_capacity: float = 1.0,
    perpendicular_fraction: float = 0.0,
    neighbours: tuple[np.ndarray, Any] | None = None,
) -> ConductionOperator:
    """Build the implicit conduction matrix for one step ``dt`` (see module docstring).

    Parameters
    ----------
    positions : (n, 3) array_like
        Particle positions, length units.
    masses : (n,) array_like or float
        Particle masses.
    densities : (n,) array_like
        SPH densities, mass / length**3, positive.
    smoothing_lengths : (n,) array_like
        Kernel support radii H, length units.
    dt : float
        Time step, positive.
    conductivity : float or (n,) array_like
        ``kappa`` per particle in code units (positive), already evaluated.
    magnetic_field : (3,) or (n, 3) array_like, optional
        Needed by the anisotropic modes; only its direction matters.
    mode : {"isotropic", "anisotropic", "isotropised"}
    box_size : float or (3,) array_like, optional
        Periodic box length(s).
    kernel : str
        Kernel name (see :mod:`sphooc.sph.kernels`).
    heat_capacity : float
        ``c_v`` with ``T = u / c_v``, positive.
    perpendicular_fraction : float
        ``kappa_perp / kappa`` for the anisotropic modes.
    neighbours : (offsets, indices), optional
        Symmetric neighbour lists without self, e.g. from :func:`neighbour_lists` (the
        indices may be an ``ooc.ManagedArray``); computed when absent.

    Returns
    -------
    ConductionOperator
    """
    points = check_positions(positions)
    if points.shape[1] != 3:
        raise InputError(f"positions must be three-dimensional, got shape {points.shape}")
    n = points.shape[0]
    mass = per_particle(masses, n, "masses", positive=True)
    rho = per_particle(densities, n, "densities", positive=True)
    hsml = per_particle(smoothing_lengths, n, "smoothing_lengths", positive=True)
    kappa = per_particle(conductivity, n, "conductivity", positive=True)
    if not (np.isfinite(dt) and dt > 0.0):
        raise InputError(f"dt must be finite and positive, got {dt!r}")
    if not (np.isfinite(heat_capacity) and heat_capacity > 0.0):
        raise InputError(f"heat_capacity must be finite and positive, got {heat_capacity!r}")
    box = check_box_size(box_size, 3)
    if box is not None:
        points = np.mod(points, box)
    tensors = conduction_tensors(
        kappa / heat_capacity, magnetic_field, mode, perpendicular_fraction=perpendicular_fraction
    )
    if neighbours is None:
        offsets, indices = neighbour_lists(
            points, hsml, box_size=box, mode="symmetric", include_self=False
        )
    else:
        offsets, indices = neighbours
        offsets = np.asarray(offsets, dtype=np.int64)
        if offsets.shape != (n + 1,):
            raise InputError(f"neighbour offsets must have shape ({n + 1},), got {offsets.shape}")
    return ConductionOperator(
        np.ascontiguousarray(points),
        mass,
        mass / rho,
        hsml,
        tensors,
        dt,
        offsets,
        indices,
        box=box,
        kernel=kernel,
    )
