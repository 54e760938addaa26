"""Compiled balanced k-d tree: the search structure behind :mod:`solver.neighbours`.

The tree is a complete binary tree in heap layout (node ``i`` has children ``2 i + 1``
and ``2 i + 2``; the last ``2**depth`` nodes are the leaves). Each node owns a
contiguous range of the tree-ordered particles, split at the median along the widest
axis of its points, and stores the tight bounding box of those points. Cells therefore
follow the particle density, whatever the spread of the support radii: a query visits
only leaves whose box reaches its sphere. Pruning by box is conservative, and every
particle found is tested with the same minimum-image arithmetic, so the result does not
depend on how the tree was cut.
"""

from __future__ import annotations

import numba
import numpy as np

from sphooc.sph.kernels import kernel_w
from sphooc.sph.threads import thread_share, threaded

# What a walk does with every particle found: count it, record it, or add its kernel
# weighted mass to the density of the query.
ACTION_COUNT = 0
ACTION_FILL = 1
ACTION_DENSITY = 2
# As ACTION_FILL, leaving each row in walk order (for callers that only sum over it).
ACTION_FILL_UNSORTED = 3

# Depth-first walks keep at most one pending sibling per level on their stack.
_STACK = 128
# Queries walked together (consecutive in visit order), and the most leaves collected
# for such a block before its queries fall back to walking the tree one by one.
BLOCK = 16
_MAX_LEAVES = 2048


def tree_depth(n: int, leaf_size: int) -> int:
    """Number of median splits so that every leaf holds at most ``leaf_size`` particles."""
    depth = 0
    while (n + (1 << depth) - 1) >> depth > leaf_size:
        depth += 1
    return depth


@numba.njit(cache=True)
def _select(perm, points, axis, left, right, kth):
    """Reorder ``perm[left:right + 1]`` so that slot ``kth`` splits it by coordinate."""
    while right > left:
        a = points[perm[left], axis]
        b = points[perm[(left + right) // 2], axis]
        c = points[perm[right], axis]
        pivot = max(min(a, b), min(max(a, b), c))
        i = left
        j = right
        while i <= j:
            while points[perm[i], axis] < pivot:
                i += 1
            while points[perm[j], axis] > pivot:
                j -= 1
            if i <= j:
                swap = perm[i]
                perm[i] = perm[j]
                perm[j] = swap
                i += 1
                j -= 1
        if kth <= j:
            right = j
        elif kth >= i:
            left = i
        else:
            break


@numba.njit(cache=True)
def _bounds(perm, points, start, stop, low, high, node):
    for axis in range(3):
        low[node, axis] = np.inf
        high[node, axis] = -np.inf
    for slot in range(start, stop):
        p = perm[slot]
        for axis in range(3):
            x = points[p, axis]
            if x < low[node, axis]:
                low[node, axis] = x
            if x > high[node, axis]:
                high[node, axis] = x


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _split_nodes_share(points, perm, node_start, node_stop, low, high, first, last, thread,
                       threads):  # fmt: skip
    """Split nodes ``[first, last)`` (one level) at the median of their widest axis."""
    share_lo, share_hi = thread_share(first, last, thread, threads)
    for node in range(share_lo, share_hi):
        start = node_start[node]
        stop = node_stop[node]
        _bounds(perm, points, start, stop, low, high, node)
        axis = 0
        widest = -1.0
        for d in range(3):
            extent = high[node, d] - low[node, d]
            if extent > widest:
                widest = extent
                axis = d
        middle = start + (stop - start) // 2
        if stop - start > 1:
            _select(perm, points, axis, start, stop - 1, middle)
        node_start[2 * node + 1] = start
        node_stop[2 * node + 1] = middle
        node_start[2 * node + 2] = middle
        node_stop[2 * node + 2] = stop


_split_nodes = threaded(_split_nodes_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _leaf_bounds_share(points, perm, node_start, node_stop, low, high, first, last, thread,
                       threads):  # fmt: skip
    """Bounding boxes of the leaves ``[first, last)``."""
    share_lo, share_hi = thread_share(first, last, thread, threads)
    for node in range(share_lo, share_hi):
        _bounds(perm, points, node_start[node], node_stop[node], low, high, node)


_leaf_bounds = threaded(_leaf_bounds_share)


def build_tree(
    points: np.ndarray,
    depth: int,
    perm: np.ndarray,
    node_start: np.ndarray,
    node_stop: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
) -> None:
    """Cut the tree: fill ``perm`` (tree order), node ranges and node bounding boxes.

    One compiled call per level (its nodes shared among the threads), so that a signal
    acts between two levels.

    Parameters
    ----------
    points : (n, 3) float64
        Particle positions.
    depth : int
        Number of levels of splits; there are ``2**(depth + 1) - 1`` nodes.
    perm : (n,) int64
        Output: particle index of each tree slot.
    node_start, node_stop : (nnodes,) int64
        Output: slot range of each node.
    low, high : (nnodes, 3) float64
        Output: tight bounding box of each node's particles.
    """
    n = points.shape[0]
    perm[:] = np.arange(n, dtype=np.int64)
    node_start[0] = 0
    node_stop[0] = n
    arrays = (points, perm, node_start, node_stop, low, high)
    for level in range(depth):
        first = (1 << level) - 1
        _split_nodes(*arrays, first, 2 * first + 1)
    first_leaf = (1 << depth) - 1
    _leaf_bounds(*arrays, first_leaf, 2 * first_leaf + 1)


@numba.njit(cache=True, inline="always")
def _wrap(delta: float, box: float, periodic: bool) -> float:
    if periodic:
        return delta - box * np.rint(delta / box)
    return delta


@numba.njit(cache=True, inline="always")
def _box_gap_far(x, lo, hi, box, inverse_box, periodic):
    """Along one axis: nearest distance to ``[lo, hi]``, an upper bound on the farthest,
    and the periodic shift (a multiple of ``box``) that brings the interval's centre
    nearest to ``x``."""
    half = 0.5 * (hi - lo)
    delta = x - 0.5 * (lo + hi)
    shift = box * np.rint(delta * inverse_box) if periodic else 0.0
    delta = abs(delta - shift)
    return max(delta - half, 0.0), delta + half, shift


@numba.njit(cache=True, nogil=True, error_model="numpy")
def walk_tree_share(
    action,
    kernel,
    visit,
    query_positions,
    query_radii,
    reach,
    sorted_positions,
    sorted_radii,
    sorted_masses,
    order,
    rank,
    node_start,
    node_stop,
    low,
    high,
    depth,
    box,
    periodic,
    slack,
    include_self_index,
    offsets,
    indices,
    result,
    thread,
    threads,
):
    """Visit, for every query, the particles strictly within its radius.

    Parameters
    ----------
    action : int
        ``ACTION_COUNT`` writes the number found to ``result[q]``; ``ACTION_FILL`` writes
        the particle indices to ``indices[offsets[q]:offsets[q + 1]]``, sorted
        (``ACTION_FILL_UNSORTED``: in walk order);
        ``ACTION_DENSITY`` writes ``sum_j m_j w(r / R) / R**3`` to ``result[q]``.
    kernel : int
        Kernel number (:attr:`sphooc.sph.kernels.Kernel.index`) of the 3D kernel ``w``
        (only used by ``ACTION_DENSITY``).
    visit : (k,) int64
        The queries to walk, in this order (a permutation of ``range(m)``, or a
        consecutive part of one: the caller walks it in pieces); queries close in space
        walked together share cached tree nodes.
    query_positions : (m, 3) float64
    query_radii : (m,) float64
        Search radius per query (length units of the positions).
    reach : float
        When positive, the symmetric criterion: a particle ``j`` counts when it lies
        within ``max(query_radii[q], sorted_radii[j])``; the nodes searched then extend
        to ``max(query_radii[q], reach)``, so ``reach`` must bound ``sorted_radii``.
    sorted_positions : (n, 3) float64
        Particle positions in tree order.
    sorted_radii : (n,) float64
        Support radii in tree order (only used when ``reach > 0``).
    sorted_masses : (n,) float64
        Masses in tree order (only used by ``ACTION_DENSITY``).
    order : (n,) int64
        Caller's index of each tree slot.
    rank : (n,) int64
        Tree slot of each particle (inverse of ``order``).
    node_start, node_stop : (nnodes,) int64
        Slot range of each node.
    low, high : (nnodes, 3) float64
        Bounding box of each node.
    depth : int
        Tree depth (leaves are the last ``2**depth`` nodes).
    box : (3,) float64
        Box length per axis (periodic axes).
    periodic : bool
        Minimum-image distances on every axis.
    slack : float
        Absolute length added to the pruning radius, so that rounding in the box
        distances never drops a particle that the exact test would accept.
    include_self_index : (m,) int64
        For query ``q``, the particle index to leave out, or ``-1``.
    offsets : (m + 1,) int64
        Row starts for ``ACTION_FILL``.
    indices : (nnz,) int64
        Output of ``ACTION_FILL``.
    result : (m,) float64
        Output of ``ACTION_COUNT`` and ``ACTION_DENSITY``.
    """
    nquery = visit.shape[0]
    first_leaf = (1 << depth) - 1
    fill = action in (ACTION_FILL, ACTION_FILL_UNSORTED)
    half_box = 0.5 * box - slack
    inverse_box = 1.0 / box
    nblocks = (nquery + BLOCK - 1) // BLOCK
    share_lo, share_hi = thread_share(0, nblocks, thread, threads)
    for block in range(share_lo, share_hi):
        stack = np.empty(_STACK, dtype=np.int64)
        leaves = np.empty(_MAX_LEAVES, dtype=np.int64)
        first = block * BLOCK
        last = min(nquery, first + BLOCK)
        # One walk per block of consecutive queries collects the leaves that any of
        # their spheres may reach; each query then only tests those leaves' boxes.
        block_low = np.full(3, np.inf)
        block_high = np.full(3, -np.inf)
        block_radius = reach
        for t in range(first, last):
            q = visit[t]
            block_radius = max(block_radius, query_radii[q])
            for axis in range(3):
                block_low[axis] = min(block_low[axis], query_positions[q, axis])
                block_high[axis] = max(block_high[axis], query_positions[q, axis])
        block_search = block_radius + slack
        nleaves = 0
        overflow = False
        top = 1
        stack[0] = 0
        while top > 0:
            top -= 1
            node = stack[top]
            gap2 = 0.0
            for axis in range(3):
                delta = 0.5 * (block_low[axis] + block_high[axis] - low[node, axis]
                               - high[node, axis])
                if periodic:
                    delta -= box[axis] * np.rint(delta * inverse_box[axis])
                gap = abs(delta) - 0.5 * (block_high[axis] - block_low[axis]
                                          + high[node, axis] - low[node, axis])
                if gap > 0.0:
                    gap2 += gap * gap
            if gap2 >= block_search * block_search:
                continue
            if node < first_leaf:
                stack[top] = 2 * node + 2
                stack[top + 1] = 2 * node + 1
                top += 2
                continue
            if nleaves == _MAX_LEAVES:
                overflow = True
                break
            leaves[nleaves] = node
            nleaves += 1
        for t in range(first, last):
            q = visit[t]
            xq = query_positions[q, 0]
            yq = query_positions[q, 1]
            zq = query_positions[q, 2]
            radius = query_radii[q]
            radius2 = radius * radius
            inverse_radius = 1.0 / radius
            search = max(radius, reach) + slack
            search2 = search * search
            # A node whose farthest corner is this close lies entirely inside the sphere.
            inner = max(radius - slack, 0.0)
            inner2 = inner * inner
            skip = include_self_index[q]
            found = 0
            total = 0.0
            cursor = offsets[q] if fill else 0
            # Too many leaves for the block's list (very large radii): walk the tree.
            top = 0
            if overflow:
                top = 1
                stack[0] = 0
            listed = 0
            while True:
                if overflow:
                    if top == 0:
                        break
                    top -= 1
                    node = stack[top]
                else:
                    if listed == nleaves:
                        break
                    node = leaves[listed]
                    listed += 1
                gx, fx, sx = _box_gap_far(
                    xq, low[node, 0], high[node, 0], box[0], inverse_box[0], periodic
                )
                gy, fy, sy = _box_gap_far(
                    yq, low[node, 1], high[node, 1], box[1], inverse_box[1], periodic
                )
                gz, fz, sz = _box_gap_far(
                    zq, low[node, 2], high[node, 2], box[2], inverse_box[2], periodic
                )
                if gx * gx + gy * gy + gz * gz >= search2:
                    continue
                start = node_start[node]
                stop = node_stop[node]
                if action == ACTION_COUNT and fx * fx + fy * fy + fz * fz < inner2:
                    # The left-out particle is taken off once the walk is done.
                    found += stop - start
                    continue
                if fill and fx * fx + fy * fy + fz * fz < inner2:
                    for slot in range(start, stop):
                        particle = order[slot]
                        if particle != skip:
                            indices[cursor] = particle
                            cursor += 1
                    continue
                if node < first_leaf:
                    stack[top] = 2 * node + 2
                    stack[top + 1] = 2 * node + 1
                    top += 2
                    continue
                # When the whole leaf lies within half a box of the query on every axis,
                # one shift per axis is every particle's minimum image: the same
                # arithmetic as the per-particle rounding, without a division each.
                each = periodic and not (
                    fx < half_box[0] and fy < half_box[1] and fz < half_box[2]
                )
                if not each and reach <= 0.0 and not fill:
                    # Lean loops (no lists, no symmetric test) that LLVM can vectorise.
                    if action == ACTION_COUNT:
                        for slot in range(start, stop):
                            dx = (xq - sorted_positions[slot, 0]) - sx
                            dy = (yq - sorted_positions[slot, 1]) - sy
                            dz = (zq - sorted_positions[slot, 2]) - sz
                            if dx * dx + dy * dy + dz * dz < radius2:
                                found += 1
                    else:
                        for slot in range(start, stop):
                            dx = (xq - sorted_positions[slot, 0]) - sx
                            dy = (yq - sorted_positions[slot, 1]) - sy
                            dz = (zq - sorted_positions[slot, 2]) - sz
                            r2 = dx * dx + dy * dy + dz * dz
                            if r2 < radius2:
                                ratio = np.sqrt(r2) * inverse_radius
                                total += sorted_masses[slot] * kernel_w(kernel, 3, ratio)
                    continue
                for slot in range(start, stop):
                    dx = xq - sorted_positions[slot, 0]
                    dy = yq - sorted_positions[slot, 1]
                    dz = zq - sorted_positions[slot, 2]
                    if each:
                        dx = _wrap(dx, box[0], True)
                        dy = _wrap(dy, box[1], True)
                        dz = _wrap(dz, box[2], True)
                    else:
                        dx -= sx
                        dy -= sy
                        dz -= sz
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 >= radius2:
                        if reach <= 0.0:
                            continue
                        other = sorted_radii[slot]
                        if r2 >= other * other:
                            continue
                    if action == ACTION_COUNT:
                        found += 1
                        continue
                    particle = order[slot]
                    if particle == skip:
                        continue
                    if fill:
                        indices[cursor] = particle
                        cursor += 1
                    else:
                        total += sorted_masses[slot] * kernel_w(kernel, 3, np.sqrt(r2) / radius)
            if action == ACTION_COUNT and skip >= 0:
                # Counts above included the left-out particle wherever it lies inside.
                slot = rank[skip]
                dx = _wrap(xq - sorted_positions[slot, 0], box[0], periodic)
                dy = _wrap(yq - sorted_positions[slot, 1], box[1], periodic)
                dz = _wrap(zq - sorted_positions[slot, 2], box[2], periodic)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 < radius2 or (reach > 0.0 and r2 < sorted_radii[slot] ** 2):
                    found -= 1
            if action == ACTION_COUNT:
                result[q] = found
            elif action == ACTION_DENSITY:
                result[q] = total / (radius2 * radius)
            elif action == ACTION_FILL:
                # Sorted rows make the lists reproducible and the symmetric merge simple.
                indices[offsets[q] : offsets[q + 1]].sort()


walk_tree = threaded(walk_tree_share)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def radius_guess_share(
    order, node_start, node_stop, low, high, depth, ndim, target, guess, thread, threads
):
    """First search radius per particle from the density of its smallest node holding
    at least ``target`` particles: ``(target V / (4 pi / 3 count))**(1 / ndim)``-like.

    Parameters
    ----------
    order : (n,) int64
        Particle index of each tree slot.
    node_start, node_stop : (nnodes,) int64
    low, high : (nnodes, 3) float64
    depth : int
    ndim : int
        Number of spatial axes that carry extent (1..3).
    target : float
        Wanted number of particles inside the radius.
    guess : (n,) float64
        Output, in the caller's particle order (``inf`` where no node gives a volume).
    """
    first_leaf = (1 << depth) - 1
    nleaves = first_leaf + 1
    ball = (4.0 * np.pi / 3.0, np.pi, 2.0)
    share_lo, share_hi = thread_share(0, nleaves, thread, threads)
    for leaf_index in range(share_lo, share_hi):
        node = first_leaf + leaf_index
        value = np.inf
        while True:
            count = node_stop[node] - node_start[node]
            volume = 1.0
            for axis in range(ndim):
                volume *= high[node, axis] - low[node, axis]
            if count >= target and volume > 0.0:
                unit = ball[3 - ndim]
                value = (target * volume / (unit * count)) ** (1.0 / ndim)
                break
            if node == 0:
                break
            node = (node - 1) // 2
        for slot in range(node_start[first_leaf + leaf_index], node_stop[first_leaf + leaf_index]):
            guess[order[slot]] = value


radius_guess = threaded(radius_guess_share)
