"""The contact store: everything about contacts that a step hands to the next.

One ``ContactStore`` per simulation owns the Verlet pair list and, per pair and per particle and
wall, the contact slots (patch geometry, anchors: ``kernels.contacts``' columns), the tangential
springs and the node caches, with the pair results and the reference positions of the list's
build. Its kernel side (``lsdem.kernels.contacts``) holds the slot layout, the matching of a new
contact to an old slot and the carrying over of slots and caches when the pair list is rebuilt.

A checkpoint saves and restores the store as a unit (``SAVED``, ``arrays``, ``from_arrays``):
the slots, springs, pair list, pair results and reference, which the next step depends on. The
node caches and the pair incidence are not saved: the caches only choose which nodes are tested
(the result is bit for bit that of testing every node), and the incidence follows from the pairs.

Shapes: N particles, W walls, P pairs, MAX = kernels.contacts.MAX_PATCHES slots per pair (or
particle and wall), GEOMETRY floats a slot, SPRING floats a spring.
"""

from dataclasses import dataclass

import numpy as np

from .kernels.bundles import GEOMETRY, HOLDER, NORMAL, NORMAL_FORCE, OVERLAP, SPRING, PairContacts, WallContacts


def _kernels():
    """(cells, contacts) kernel modules, imported when a store is built: the checkpoints (and
    lsdem.write) read and write a store's arrays without importing numba."""
    from .kernels import cells, contacts

    return cells, contacts


@dataclass
class ContactStore:
    """The contacts of N particles and W walls.

    pairs (P, 2) int64: the Verlet list (i < j, sorted); pair_count (P,) int64 slots in use,
    pair_geometry (P, MAX, GEOMETRY), pair_spring (P, MAX, SPRING) m; pair_force (P, 3) N on i and
    pair_torque (P, 2, 3) N m on i and j, the pairs' last results; reference (N, 3) m the
    positions at the list's build; wall_count (N, W) int64, wall_geometry (N, W, MAX, GEOMETRY),
    wall_spring (N, W, MAX, SPRING) m. pair_cache: (pose (P', 12), nodes (P', CACHE_NODES) int16,
    count (P',)), P' = P with a level-set body (``node_caches``) and 0 without; wall_cache:
    (pose (N, W, 12), nodes (N, W, CACHE_NODES) int16, count (N, W)); incidence: the pairs per
    particle (``cells.pair_incidence``: offset (N + 1,), index and side (2 P,)).
    """

    pairs: np.ndarray
    pair_count: np.ndarray
    pair_geometry: np.ndarray
    pair_spring: np.ndarray
    pair_force: np.ndarray
    pair_torque: np.ndarray
    reference: np.ndarray
    wall_count: np.ndarray
    wall_geometry: np.ndarray
    wall_spring: np.ndarray
    node_caches: bool
    pair_cache: tuple
    wall_cache: tuple
    incidence: tuple

    SAVED = ("pairs", "pair_count", "pair_geometry", "pair_spring", "pair_force", "pair_torque", "reference",
             "wall_count", "wall_geometry", "wall_spring")
    """The arrays a checkpoint holds: everything the next step depends on."""

    @classmethod
    def empty(cls, pairs, positions, wall_count, node_caches):
        """No contact yet: a pair list ``pairs`` built at ``positions`` (N, 3), ``wall_count``
        walls; node caches for the pairs when ``node_caches`` (a level-set body is present)."""
        pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        patches = _kernels()[1].MAX_PATCHES
        n, p = len(positions), len(pairs)
        arrays = dict(pairs=pairs, pair_count=np.zeros(p, np.int64),
                      pair_geometry=np.zeros((p, patches, GEOMETRY)), pair_spring=np.zeros((p, patches, SPRING)),
                      pair_force=np.zeros((p, 3)), pair_torque=np.zeros((p, 2, 3)), reference=np.array(positions),
                      wall_count=np.zeros((n, wall_count), np.int64),
                      wall_geometry=np.zeros((n, wall_count, patches, GEOMETRY)),
                      wall_spring=np.zeros((n, wall_count, patches, SPRING)))
        return cls.from_arrays(arrays, node_caches, copy=False)

    @classmethod
    def from_arrays(cls, arrays, node_caches, copy=True):
        """A store of the ``SAVED`` arrays in ``arrays`` (a mapping: ``arrays()``, a checkpoint's),
        copied unless ``copy`` is False, with the incidence of its pairs and empty node caches."""
        missing = [name for name in cls.SAVED if name not in arrays]
        if missing:
            raise KeyError(f"contact store arrays lack {', '.join(missing)}")
        held = {name: np.array(arrays[name], order="C", copy=True) if copy else arrays[name] for name in cls.SAVED}
        n, walls = held["wall_count"].shape
        cells, kernels = _kernels()
        return cls(**held, node_caches=bool(node_caches),
                   pair_cache=kernels.empty_bin_cache(len(held["pairs"]) if node_caches else 0),
                   wall_cache=kernels.empty_wall_cache(n, walls), incidence=cells.pair_incidence(held["pairs"], n))

    def arrays(self):
        """{name: array} of the ``SAVED`` arrays (the store's own, not copies)."""
        return {name: getattr(self, name) for name in self.SAVED}

    def copy(self):
        """A store of copies of every array (caches included)."""
        return ContactStore(**{name: np.array(getattr(self, name)) for name in self.SAVED},
                            node_caches=self.node_caches, pair_cache=tuple(np.array(a) for a in self.pair_cache),
                            wall_cache=tuple(np.array(a) for a in self.wall_cache),
                            incidence=tuple(np.array(a) for a in self.incidence))

    def written_by_kernels(self):
        """The arrays a kernel call may write into (slots, results, reference, caches); the pair
        list and its incidence are only read: a rebuild makes new ones."""
        return [self.pair_count, self.pair_geometry, self.pair_spring, self.pair_force, self.pair_torque,
                self.reference, self.wall_count, self.wall_geometry, self.wall_spring, *self.pair_cache,
                *self.wall_cache]

    # -- kernel bundles ------------------------------------------------------------------------
    def pair_bundle(self):
        """bundles.PairContacts of the store's arrays (the kernels write into them)."""
        return PairContacts(self.pairs, self.pair_count, self.pair_geometry, self.pair_spring, *self.pair_cache,
                            *self.incidence, self.pair_force, self.pair_torque, self.reference)

    def wall_bundle(self):
        """bundles.WallContacts of the store's arrays (the kernels write into them)."""
        return WallContacts(self.wall_count, self.wall_geometry, self.wall_spring, *self.wall_cache)

    def take_pairs(self, bundle):
        """Hold the arrays of a bundles.PairContacts that a kernel call returned (a rebuilt list)."""
        self.pairs, self.pair_count, self.pair_geometry, self.pair_spring = (bundle.pairs, bundle.count,
                                                                             bundle.geometry, bundle.spring)
        self.pair_cache = (bundle.cache_pose, bundle.cache_nodes, bundle.cache_count)
        self.incidence = (bundle.incidence_offset, bundle.incidence_index, bundle.incidence_side)
        self.pair_force, self.pair_torque, self.reference = bundle.force, bundle.torque, bundle.reference

    # -- observables ---------------------------------------------------------------------------
    def listing(self, wall_ids):
        """Current contacts as flat arrays: i, j (< 0: a wall, ``wall_ids`` per wall row),
        normal_force (N), normal (., 3), overlap (m). The normal is the direction of the normal
        force on i."""
        rows_i, rows_j, fn, normal, overlap = [], [], [], [], []
        k, c = np.nonzero(np.arange(self.pair_geometry.shape[1])[None, :] < self.pair_count[:, None])
        if len(k):
            geometry = self.pair_geometry[k, c]
            sign = np.where(geometry[:, HOLDER] == 0.0, 1.0, -1.0)
            rows_i.append(self.pairs[k, 0])
            rows_j.append(self.pairs[k, 1])
            fn.append(geometry[:, NORMAL_FORCE])
            normal.append(geometry[:, NORMAL:NORMAL + 3] * sign[:, None])
            overlap.append(geometry[:, OVERLAP])
        p, w, c = np.nonzero(np.arange(self.wall_geometry.shape[2])[None, None, :] < self.wall_count[:, :, None])
        if len(p):
            geometry = self.wall_geometry[p, w, c]
            rows_i.append(p)
            rows_j.append(np.asarray(wall_ids, dtype=np.int64)[w])
            fn.append(geometry[:, NORMAL_FORCE])
            normal.append(geometry[:, NORMAL:NORMAL + 3])
            overlap.append(geometry[:, OVERLAP])
        if not rows_i:
            return {"i": np.zeros(0, np.int64), "j": np.zeros(0, np.int64), "normal_force": np.zeros(0),
                    "normal": np.zeros((0, 3)), "overlap": np.zeros(0)}
        return {"i": np.concatenate(rows_i), "j": np.concatenate(rows_j), "normal_force": np.concatenate(fn),
                "normal": np.concatenate(normal), "overlap": np.concatenate(overlap)}
