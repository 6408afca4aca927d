"""Broad phase: a cell list that builds a Verlet pair list with a skin.

A pair (i, j), i < j, is listed when |x_i - x_j| < reach_i + reach_j with
reach = bounding radius + skin / 2; the list stays valid until some particle
has moved more than skin / 2 (rotation does not matter: bounding spheres are
centred on the centroid). Build cost is O(N).
"""

import numpy as np
from numba import prange

from ._jit import allocating_kernel, kernel, parallel_kernel


@allocating_kernel
def _cell_members(position, reach):
    """Particles binned into cells 2 max(reach) wide.

    Returns (coords (N, 3) int, dims (3,) int, start (C+1,) int, members (N,) int): particle
    p lies in cell (coords[p, 0] dims[1] + coords[p, 1]) dims[2] + coords[p, 2], and cell c holds
    members[start[c]:start[c + 1]], ascending.
    """
    n = position.shape[0]
    size = 2.0 * reach.max()
    low = np.empty(3)
    extent = np.empty(3)
    for a in range(3):
        low[a] = position[:, a].min() - 1e-12
        extent[a] = position[:, a].max() - low[a]
    # never more than ~8 cells per particle: one particle far away (an escaped
    # one, say) must not make the grid as large as its bounding box
    volume = (extent[0] + size) * (extent[1] + size) * (extent[2] + size)
    if volume / size ** 3 > 8.0 * n + 64.0:
        size = (volume / (8.0 * n + 64.0)) ** (1.0 / 3.0)
    dims = np.empty(3, dtype=np.int64)
    for a in range(3):
        dims[a] = int(extent[a] / size) + 1
    ncell = dims[0] * dims[1] * dims[2]
    cell = np.empty(n, dtype=np.int64)
    coords = np.empty((n, 3), dtype=np.int64)
    for p in range(n):
        for a in range(3):
            coords[p, a] = min(int((position[p, a] - low[a]) / size), dims[a] - 1)
        cell[p] = (coords[p, 0] * dims[1] + coords[p, 1]) * dims[2] + coords[p, 2]
    start = np.zeros(ncell + 1, dtype=np.int64)
    for p in range(n):
        start[cell[p] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    members = np.empty(n, dtype=np.int64)
    fill = start[:-1].copy()
    for p in range(n):  # ascending p: each cell's members are sorted
        members[fill[cell[p]]] = p
        fill[cell[p]] += 1
    return coords, dims, start, members


@kernel
def _partners(i, position, reach, coords, dims, start, members, blocks, lane, m, capacity):
    """Append particle i's partners j > i, ascending, to block ``lane`` from row m on, as far as
    ``capacity`` allows. Returns m plus the number of partners, which may pass capacity (the
    caller then tries again with more room). The block is indexed, not passed as blocks[lane]:
    in the parallel region each such view counts a reference."""
    first_m = m
    cx, cy, cz = coords[i, 0], coords[i, 1], coords[i, 2]
    for dx in range(max(cx - 1, 0), min(cx + 2, dims[0])):
        for dy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
            for dz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                c = (dx * dims[1] + dy) * dims[2] + dz
                # a cell's members are ascending: skip those <= i in one run (a test per
                # member would mispredict half the time)
                first = start[c]
                while first < start[c + 1] and members[first] <= i:
                    first += 1
                for k in range(first, start[c + 1]):
                    j = members[k]
                    d0 = position[i, 0] - position[j, 0]
                    d1 = position[i, 1] - position[j, 1]
                    d2 = position[i, 2] - position[j, 2]
                    limit = reach[i] + reach[j]
                    if d0 * d0 + d1 * d1 + d2 * d2 < limit * limit:
                        if m < capacity:
                            blocks[lane, m, 0] = i
                            blocks[lane, m, 1] = j
                        m += 1
    if m > capacity:
        return m
    # partners come cell by cell; sort them so the list is canonical (an insertion sort in
    # place: a handful each, where np.sort would copy them for every particle)
    for a in range(first_m + 1, m):
        j = blocks[lane, a, 1]
        b = a
        while b > first_m and blocks[lane, b - 1, 1] > j:
            blocks[lane, b, 1] = blocks[lane, b - 1, 1]
            b -= 1
        blocks[lane, b, 1] = j
    return m


@parallel_kernel
def build_pairs(position, reach, lanes):
    """Sorted pair list (P, 2) int64 of all i < j with |x_i - x_j| < reach_i + reach_j.

    position (N, 3) m; reach (N,) m; lanes: how many contiguous ranges of particles to list
    in parallel, one per thread, each into its own block. The blocks are joined in order, so
    the list does not depend on lanes. (A serial build would be a third of a falling fill's
    step on 2 threads.) Cells are 2 max(reach) wide, so only the 27 neighbouring cells can
    hold a partner.
    """
    n = position.shape[0]
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    coords, dims, start, members = _cell_members(position, reach)
    # the caller says how many: numba.get_num_threads() here would stop numba caching the
    # time loop that calls this ("uses dynamic globals")
    lanes = max(1, min(lanes, n))
    capacity = 8 * (n // lanes + 1) + 16
    while True:
        blocks = np.empty((lanes, capacity, 2), dtype=np.int64)
        counts = np.zeros(lanes, dtype=np.int64)
        for lane in prange(lanes):
            m = 0
            for i in range(lane * n // lanes, (lane + 1) * n // lanes):
                m = _partners(i, position, reach, coords, dims, start, members, blocks, lane, m, capacity)
            counts[lane] = m
        if counts.max() <= capacity:
            break
        capacity = counts.max()  # a lane ran out of room: again, with room for the largest
    pairs = np.empty((counts.sum(), 2), dtype=np.int64)
    m = 0
    for lane in range(lanes):
        pairs[m:m + counts[lane]] = blocks[lane, :counts[lane]]
        m += counts[lane]
    return pairs


@allocating_kernel
def pair_incidence(pairs, n):
    """CSR of the pairs each particle belongs to, in pair order.

    Returns (offsets (n+1,), pair_index (2P,), side (2P,)) with side 0 where the
    particle is the pair's first member and 1 where it is the second. Summing a
    particle's contributions in this fixed order makes the force reduction
    race-free and independent of the thread count.
    """
    count = np.zeros(n + 1, dtype=np.int64)
    for k in range(pairs.shape[0]):
        count[pairs[k, 0] + 1] += 1
        count[pairs[k, 1] + 1] += 1
    for p in range(n):
        count[p + 1] += count[p]
    index = np.empty(2 * pairs.shape[0], dtype=np.int64)
    side = np.empty(2 * pairs.shape[0], dtype=np.int64)
    fill = count[:-1].copy()
    for k in range(pairs.shape[0]):
        for s in range(2):
            p = pairs[k, s]
            index[fill[p]] = k
            side[fill[p]] = s
            fill[p] += 1
    return count, index, side


@kernel
def max_displacement_squared(position, reference):
    """Largest squared distance any particle moved since ``reference`` (m^2)."""
    best = 0.0
    for p in range(position.shape[0]):
        d0 = position[p, 0] - reference[p, 0]
        d1 = position[p, 1] - reference[p, 1]
        d2 = position[p, 2] - reference[p, 2]
        d = d0 * d0 + d1 * d1 + d2 * d2
        if d > best:
            best = d
    return best
