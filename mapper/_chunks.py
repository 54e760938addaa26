"""Particle chunks for the streaming drivers: validation and iteration.

A chunk is a triple ``(positions, smoothing_lengths, amounts)``. The streaming
drivers take any iterable of such triples, or a triple of ``ooc.ManagedArray`` (or
any array objects with ``shape`` and row slicing, such as h5py datasets), which is
then read block by block. Every error names the chunk index, so that a bad block in a
file of ten thousand is found without bisecting.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from sphooc.errors import InputError
from sphooc.mapper._checks import check_particles

__all__ = ["Chunk", "iter_chunks", "n_chunks_hint", "n_particles_hint", "validate_chunk"]

Chunk = tuple[np.ndarray, np.ndarray, np.ndarray]

# Rows read at a time from a triple of plain row-sliceable arrays (h5py datasets ...)
# that carry no block structure of their own.
_DEFAULT_ROWS = 1 << 20


def validate_chunk(index: int, chunk: Any) -> Chunk:
    """Check one particle chunk and convert it to contiguous float64 arrays.

    Parameters
    ----------
    index : int
        Position of the chunk in its stream; named in every error.
    chunk : tuple
        ``(positions, smoothing_lengths, amounts)``: positions shape (n, 3), smoothing
        lengths (kernel support radii H, > 0) shape (n,), amounts shape (n,).

    Returns
    -------
    tuple of numpy.ndarray
        The three arrays as C-contiguous float64.

    Raises
    ------
    ValueError
        When the chunk is not a triple, or as :func:`mapper._checks.check_particles`
        (shapes disagree, a value is NaN/infinite, a smoothing length is not
        positive), the message starting ``chunk {index}:``.
    """
    try:
        positions, smoothing_lengths, amounts = chunk
    except (TypeError, ValueError):
        raise InputError(
            f"chunk {index}: expected a (positions, smoothing_lengths, amounts) triple"
        ) from None
    pos, hsml, arrays = check_particles(
        positions, smoothing_lengths, {"amounts": amounts}, allow_empty=True,
        where=f"chunk {index}",
    )  # fmt: skip
    return pos, hsml, arrays["amounts"]


def _is_array_triple(chunks: Any) -> bool:
    # A triple of array objects (numpy, ManagedArray, h5py/zarr datasets) whose first
    # member is 2-D: one big particle set to read in blocks.
    if not isinstance(chunks, tuple | list) or len(chunks) != 3:
        return False
    first = chunks[0]
    return (
        hasattr(first, "shape")
        and hasattr(first, "__getitem__")
        and len(first.shape) == 2
    )


def _row_bounds(array: Any, n: int) -> list[tuple[int, int]]:
    if hasattr(array, "block_bounds") and hasattr(array, "n_blocks"):
        return [tuple(array.block_bounds(i)) for i in range(array.n_blocks)]
    step = _DEFAULT_ROWS
    chunks = getattr(array, "chunks", None)
    if isinstance(chunks, tuple) and chunks and isinstance(chunks[0], int):
        step = max(chunks[0], (_DEFAULT_ROWS // chunks[0]) * chunks[0])
    return [(start, min(start + step, n)) for start in range(0, n, step)]


def _read_rows(array: Any, start: int, stop: int) -> np.ndarray:
    return np.asarray(array[start:stop])


def n_chunks_hint(chunks: Any) -> int | None:
    """Number of chunks in ``chunks`` when it can be known without consuming it."""
    if _is_array_triple(chunks):
        return len(_row_bounds(chunks[0], int(chunks[0].shape[0])))
    try:
        return len(chunks)
    except TypeError:
        return None


def n_particles_hint(chunks: Any) -> int | None:
    """Number of particles in ``chunks`` when it can be known without reading them."""
    if _is_array_triple(chunks):
        return int(chunks[0].shape[0])
    if isinstance(chunks, list | tuple):
        try:
            return sum(int(np.shape(chunk[0])[0]) for chunk in chunks)
        except (TypeError, IndexError, ValueError):
            return None
    return None


def iter_chunks(chunks: Iterable[Any] | tuple[Any, Any, Any]) -> Iterator[Any]:
    """Yield raw particle chunks from a stream or from a triple of big arrays.

    Parameters
    ----------
    chunks : iterable or tuple
        Either an iterable of ``(positions, smoothing_lengths, amounts)`` triples, or
        one triple of array objects with a ``shape`` and row slicing (numpy arrays,
        ``ooc.ManagedArray``, h5py or zarr datasets) read block by block along the
        blocks of the positions array.

    Yields
    ------
    tuple
        ``(positions, smoothing_lengths, amounts)`` per chunk, not yet validated.
    """
    if not _is_array_triple(chunks):
        yield from chunks
        return
    positions, smoothing_lengths, amounts = chunks
    n = int(positions.shape[0])
    for name, array in (("smoothing_lengths", smoothing_lengths), ("amounts", amounts)):
        if int(array.shape[0]) != n:
            raise InputError(
                f"chunk 0: arrays disagree in length: positions has {n} rows, "
                f"{name} has {array.shape[0]}"
            )
    for start, stop in _row_bounds(positions, n):
        yield (
            _read_rows(positions, start, stop),
            _read_rows(smoothing_lengths, start, stop),
            _read_rows(amounts, start, stop),
        )
