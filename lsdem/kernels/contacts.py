"""The contact store's kernel side: the layout of a contact slot, history matching, and carrying
the slots and node caches over to a rebuilt pair list.

A contact slot (one patch of a pair, or of a particle and a wall) stores GEOMETRY floats: the
overlap, the normal force, the unit normal, the anchor and which member holds the nodes (the
columns below), and its tangential spring (3, m, world frame) apart. The anchor is the contact
point in a frame fixed to one body: the grid holder's for particle pairs, the particle's for
walls. A new contact inherits the spring of the old slot of the same pair (or particle and wall)
whose anchor is nearest, if nearer than the matching distance (``anchor_gap2``): separate
patches of a concave pair stay apart from step to step without searching the whole contact list.
The Python side is ``lsdem.contacts.ContactStore``.
"""

import numpy as np
from numba import prange

from . import narrowphase
from ._jit import allocating_kernel, inline_kernel, parallel_kernel

from .bundles import ANCHOR, GEOMETRY, HOLDER, NORMAL, NORMAL_FORCE, OVERLAP, POSE, SPRING  # noqa: F401 (the layout)

MAX_PATCHES = narrowphase.MAX_PATCHES


@inline_kernel
def anchor_gap2(a0, a1, a2, o0, o1, o2):
    """Squared distance (m^2) between a new contact's anchor a and an old slot's anchor o: the
    old slot's spring is inherited when this is below the squared matching distance (the
    nearest unused one, ``forces.respond``; the only one, ``spheres``)."""
    e0 = a0 - o0
    e1 = a1 - o1
    e2 = a2 - o2
    return e0 * e0 + e1 * e1 + e2 * e2


def empty_wall_cache(particle_count, wall_count):
    """Per particle and wall node caches (pose, nodes, count), all to be chosen at first use."""
    return (np.full((particle_count, wall_count, POSE), np.nan),
            np.zeros((particle_count, wall_count, narrowphase.CACHE_NODES), dtype=np.int16),
            np.zeros((particle_count, wall_count), dtype=np.int64))


@allocating_kernel
def empty_bin_cache(pair_count):
    """A pair list's node caches (pose, nodes, count), all to be chosen at first use. Only
    pairs with a level-set body use them: with exact spheres alone, pass 0 (for 35,000 pairs
    of 10,000 spheres the caches are 12.6 MB, 0.46 ms to fill at every rebuild)."""
    return (np.full((pair_count, POSE), np.nan), np.zeros((pair_count, narrowphase.CACHE_NODES), dtype=np.int16),
            np.zeros(pair_count, dtype=np.int64))


@parallel_kernel
def matching_rows(old_pairs, new_pairs, particle_count):
    """(new pairs,) the row of each new pair in the old list, -1 for a pair new to it (both lists
    sorted). Parallel over the new pairs, each looking up its old self among the old pairs of its
    first member (a serial merge of the two lists would be a fifth of a rebuild)."""
    old_start = np.zeros(particle_count + 1, dtype=np.int64)
    for a in range(old_pairs.shape[0]):
        old_start[old_pairs[a, 0] + 1] += 1
    for p in range(particle_count):
        old_start[p + 1] += old_start[p]
    row = np.empty(new_pairs.shape[0], dtype=np.int64)
    for b in prange(new_pairs.shape[0]):
        i, j = new_pairs[b, 0], new_pairs[b, 1]
        row[b] = -1
        for a in range(old_start[i], old_start[i + 1]):
            if old_pairs[a, 1] >= j:
                if old_pairs[a, 1] == j:
                    row[b] = a
                break
    return row


@parallel_kernel
def remap_slots(old_row, old_count, old_geometry, old_spring):
    """Contact slots (count, geometry, spring) of a rebuilt pair list, carried over from the old
    one (old_row: ``matching_rows``); rows past a slot count are zero."""
    count = np.empty(old_row.shape[0], dtype=np.int64)
    geometry = np.empty((old_row.shape[0], MAX_PATCHES, GEOMETRY))
    spring = np.empty((old_row.shape[0], MAX_PATCHES, SPRING))
    for b in prange(old_row.shape[0]):
        a = old_row[b]
        kept = old_count[a] if a >= 0 else 0
        for c in range(kept):
            for e in range(GEOMETRY):
                geometry[b, c, e] = old_geometry[a, c, e]
            for e in range(SPRING):
                spring[b, c, e] = old_spring[a, c, e]
        count[b] = kept
        for c in range(kept, MAX_PATCHES):
            for e in range(GEOMETRY):
                geometry[b, c, e] = 0.0
            for e in range(SPRING):
                spring[b, c, e] = 0.0
    return count, geometry, spring


@parallel_kernel
def remap_bin_cache(old_row, old_pose, old_nodes, old_count):
    """The node caches (pose, nodes, count) of a rebuilt pair list: a pair of the old list keeps
    its own (a cache holds for its pair's relative pose, whichever list the pair is in), a new
    pair starts empty. Emptied caches would be chosen again for every pair in reach at every
    rebuild (13 in the bench bed's 1000 steps): most choices would then be forced by rebuilds.
    Called only with a level-set body: exact spheres keep the empty caches of
    ``empty_bin_cache(0)``."""
    rows = old_row.shape[0]
    pose = np.empty((rows, POSE))
    nodes = np.empty((rows, narrowphase.CACHE_NODES), dtype=np.int16)
    count = np.zeros(rows, dtype=np.int64)
    for b in prange(rows):
        a = old_row[b]
        if a < 0:
            for e in range(POSE):
                pose[b, e] = np.nan
            continue
        for e in range(POSE):
            pose[b, e] = old_pose[a, e]
        count[b] = old_count[a]
        for c in range(max(old_count[a], 0)):
            nodes[b, c] = old_nodes[a, c]
    return pose, nodes, count
