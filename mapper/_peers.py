"""Adapters that run peer packages' projections in sphooc's conventions (comparisons only).

Every adapter takes particles in the unit box, projects along z onto ``res x res``
pixels over [0, 1]^2 and returns amount per unit area indexed ``[ix, iy]`` as float64,
so maps can be compared with :func:`mapper.project` directly. Support radii H are
converted to each peer's smoothing-length convention. The peers are optional: the
adapters import them lazily and :func:`available_peers` lists those installed.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable

import numba
import numpy as np

from sphooc.errors import InputError

__all__ = ["PEER_KERNELS", "available_peers", "peer_projection", "swiftsimio_voxels"]

#: The sphooc kernel that matches each peer's kernel (used for our side of a comparison).
PEER_KERNELS: dict[str, str] = {
    "swiftsimio-fast": "wendland_c2",
    "swiftsimio-renormalised": "wendland_c2",
    "swiftsimio-subsampled": "wendland_c2",
    "sarracen": "cubic_spline",
    "sarracen-exact": "cubic_spline",
    # py-sphviewer2's kernel (support H) is none of sphooc's; the cubic spline is the
    # nearest in shape, so its L1 difference includes the kernel difference.
    "py-sphviewer2": "cubic_spline",
}


def _swiftsimio(backend: str) -> Callable[..., np.ndarray]:
    def run(pos: np.ndarray, hsml: np.ndarray, amounts: np.ndarray, res: int) -> np.ndarray:
        from swiftsimio.visualisation.projection_backends import backends_parallel
        from swiftsimio.visualisation.projection_backends.kernels import kernel_gamma

        # swiftsimio's h times its kernel_gamma is the support radius H.
        image = backends_parallel[backend](
            pos[:, 0].astype(np.float64), pos[:, 1].astype(np.float64),
            amounts.astype(np.float32), (hsml / float(kernel_gamma)).astype(np.float32), res,
        )  # fmt: skip
        return np.asarray(image, dtype=np.float64)

    return run


def _sarracen(exact: bool) -> Callable[..., np.ndarray]:
    def run(pos: np.ndarray, hsml: np.ndarray, amounts: np.ndarray, res: int) -> np.ndarray:
        import pandas as pd
        import sarracen

        # sarracen's cubic spline has support 2h; with target rho, m_j/rho_j * rho_j = m_j.
        frame = pd.DataFrame({
            "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "h": hsml / 2.0,
            "m": amounts, "rho": np.ones(pos.shape[0]),
        })  # fmt: skip
        data = sarracen.SarracenDataFrame(frame)
        image = sarracen.interpolate.interpolate_3d_proj(
            data, "rho", x_pixels=res, y_pixels=res, xlim=(0.0, 1.0), ylim=(0.0, 1.0),
            exact=exact, normalize=False, dens_weight=False, backend="cpu",
        )  # fmt: skip
        return np.asarray(image, dtype=np.float64).T  # sarracen images are [iy, ix]

    return run


def _sphviewer2(pos: np.ndarray, hsml: np.ndarray, amounts: np.ndarray, res: int) -> np.ndarray:
    import sphviewer2

    # Its h is the support radius H; its images are [iy, ix], amount per unit area; the
    # resolution must be a power of two (2^r_max pixels per side).
    levels = int(np.rint(np.log2(res)))
    if 2**levels != res:
        raise InputError(f"py-sphviewer2 needs a power of two pixels per side, not {res}")
    image, _ = sphviewer2.render(
        pos[:, 0], pos[:, 1], pos[:, 2], hsml, amounts, Lbox=1.0, periodic=False,
        r_max=levels, num_threads=numba.get_num_threads(),
    )  # fmt: skip
    return np.ascontiguousarray(np.asarray(image, dtype=np.float64).T)


_ADAPTERS: dict[str, tuple[str, Callable[..., np.ndarray]]] = {
    "swiftsimio-fast": ("swiftsimio", _swiftsimio("fast")),
    "swiftsimio-renormalised": ("swiftsimio", _swiftsimio("renormalised")),
    "swiftsimio-subsampled": ("swiftsimio", _swiftsimio("subsampled")),
    "sarracen": ("sarracen", _sarracen(exact=False)),
    "sarracen-exact": ("sarracen", _sarracen(exact=True)),
    "py-sphviewer2": ("sphviewer2", _sphviewer2),
}


def available_peers() -> list[str]:
    """Names of the peer projections whose package is installed."""
    return [name for name, (module, _) in _ADAPTERS.items()
            if importlib.util.find_spec(module) is not None]


def peer_projection(
    name: str, pos: np.ndarray, hsml: np.ndarray, amounts: np.ndarray, res: int
) -> np.ndarray:
    """Project with a peer, in sphooc's conventions (see the module docstring).

    Parameters
    ----------
    name : str
        One of :data:`PEER_KERNELS`.
    pos : numpy.ndarray, shape (N, 3)
        Positions in the unit box.
    hsml : numpy.ndarray, shape (N,)
        Kernel support radii H.
    amounts : numpy.ndarray, shape (N,)
        Masses.
    res : int
        Pixels per side.

    Returns
    -------
    numpy.ndarray, shape (res, res)
        Surface density, ``[ix, iy]``.
    """
    if name not in _ADAPTERS:
        raise InputError(f"unknown peer {name!r}; expected one of {', '.join(_ADAPTERS)}")
    return _ADAPTERS[name][1](pos, hsml, amounts, res)


def swiftsimio_voxels(
    pos: np.ndarray, hsml: np.ndarray, amounts: np.ndarray, res: int
) -> np.ndarray:
    """swiftsimio's 3D voxel scatter (Wendland C2) onto ``res^3`` cells of the unit box.

    Returns amount per unit volume indexed ``[ix, iy, iz]``, float64.
    """
    from swiftsimio.visualisation.slice_backends.sph import kernel_gamma
    from swiftsimio.visualisation.volume_render_backends.scatter import scatter_parallel

    cube = scatter_parallel(
        pos[:, 0].astype(np.float64), pos[:, 1].astype(np.float64),
        pos[:, 2].astype(np.float64), amounts.astype(np.float32),
        (hsml / float(kernel_gamma)).astype(np.float32), res,
    )  # fmt: skip
    return np.asarray(cube, dtype=np.float64)
