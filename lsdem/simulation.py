"""Simulation: particles, walls and contacts advanced by the numba time loop.

The Python side validates, owns the arrays and I/O; ``Simulation.advance`` is the entry point
of the numba time loop (the private ``kernels.step._advance``), which does many steps per call
on the named bundles of ``kernels.bundles`` that it builds from the simulation's arrays. A run
is a list of scheduled operations (frames, thermo rows, checkpoints) around ``advance`` calls of
as many steps as fit before the next scheduled one (see ``lsdem.run``).
"""

import operator
from dataclasses import dataclass, field

import numba
import numpy as np

from .contacts import ContactStore
from .kernels import cells, narrowphase, step
from .kernels.bundles import Bodies, ParticleTable, Scratch, Templates, World
from .state import DRUM_CYLINDER, Particles, State
from .laws import material_vector
from .physics import effective_modulus
from .templates import TemplateTable

PENETRATION_CAPACITY = 512
"""Rows of contact scratch a Simulation starts with: the nodes within the band of one contact
search (a pair, or a particle and a wall) that one thread can hold. A search that finds more
makes ``advance`` grow the scratch and run the call again (see ``Simulation.advance``)."""


@dataclass(frozen=True)
class MaterialLaw:
    """Table 1 parameters (SI): E* = E / (2 (1 - nu^2))."""

    youngs_modulus: float
    poisson_ratio: float
    friction: float
    rolling_friction: float
    damping_normal: float
    damping_tangential: float

    @property
    def effective_modulus(self):
        return effective_modulus(self.youngs_modulus, self.poisson_ratio)

    def vector(self):
        """The kernels' material vector (kernels.contact_law's columns) of Table 1's law."""
        return material_vector(self.effective_modulus, self.poisson_ratio, self.friction, self.rolling_friction,
                               self.damping_normal, self.damping_tangential)


@dataclass
class Walls:
    """Wall rows for the kernels (see ``kernels.walls``): (W, 8)."""

    rows: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))
    ids: list = field(default_factory=list)  # output id per row (-1 for the drum)

    @classmethod
    def drum(cls, radius, length):
        rows = np.array([
            [0, 0, 0, 0, 0, 0, 0, radius],
            [1, 0, 0, -0.5 * length, 0, 0, 1, 0],
            [1, 0, 0, 0.5 * length, 0, 0, -1, 0],
        ], dtype=float)
        return cls(rows, [DRUM_CYLINDER] * 3)

    def with_plane(self, point, normal, wall_id):
        normal = np.asarray(normal, float)
        normal = normal / np.linalg.norm(normal)
        row = np.concatenate([[2.0], np.asarray(point, float), normal, [0.0]])
        return Walls(np.vstack([self.rows, row]), self.ids + [wall_id])


CACHE_LINE = 64  # bytes


def _per_thread(threads, shape, dtype=np.float64):
    """Zeroed (threads, *shape) scratch, one block per thread, the blocks' first axis padded so
    that two threads never write into one cache line: the contact scratch is written for every
    pair, and threads that share a line (false sharing) slow each other down."""
    dtype = np.dtype(dtype)
    inner = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
    rows = max(shape[0], -(-2 * CACHE_LINE // inner))
    return np.zeros((threads, rows) + tuple(shape[1:]), dtype=dtype)


SCRATCH_MIN_ROWS = -(-2 * CACHE_LINE // np.dtype(np.int64).itemsize)
"""Fewest rows of contact scratch: with fewer, ``_per_thread`` would pad the one-column blocks
to more rows than the wider ones, and the kernels read the capacity from the first block."""


def _scratch(threads, capacity):
    """bundles.Scratch of ``capacity`` rows per thread (raised to SCRATCH_MIN_ROWS)."""
    capacity = max(int(capacity), SCRATCH_MIN_ROWS)
    patches = narrowphase.MAX_PATCHES
    return Scratch(
        hit_index=_per_thread(threads, (capacity,), np.int64),
        hit_depth=_per_thread(threads, (capacity,)),
        hit_gradient=_per_thread(threads, (capacity, 6)),  # partner's grad(phi), minus the node's normal
        hit_point=_per_thread(threads, (capacity, 3)),
        parent=_per_thread(threads, (capacity,), np.int64),
        label=_per_thread(threads, (capacity,), np.int64),
        patch=_per_thread(threads, (capacity,), np.int64),
        deepest=_per_thread(threads, (patches,), np.int64),
        fit=_per_thread(threads, (narrowphase.fit_scratch(capacity),)),  # the fit's work space and rows
        contact_delta=_per_thread(threads, (patches,)),
        contact_normal=_per_thread(threads, (patches, 3)),
        contact_point=_per_thread(threads, (patches, 3)),
        contact_force=_per_thread(threads, (patches, 3)),
        contact_torque=_per_thread(threads, (patches, 3)),
        old_anchor=_per_thread(threads, (patches, 3)),
        old_spring=_per_thread(threads, (patches, 3)),
        used=_per_thread(threads, (patches,), np.bool_),
        accumulate=_per_thread(threads, (3, 3)),
        wall_axis=_per_thread(threads, (3,)),
    )


class Simulation:
    """Particles of given templates with a contact law, optional drum and planes.

    templates : list of shtools ParticleTemplate; particles : Particles;
    state : State (modified in place); material : MaterialLaw; walls : Walls;
    gravity (3,) m/s^2; dt (s); skin (m) of the Verlet list (default 0.2 of the
    smallest equivalent radius); contact_capacity: rows of contact scratch to start
    with (default PENETRATION_CAPACITY; it grows as a run needs, see ``advance``).

    No contact is ever dropped: a kernel call whose contact search finds more nodes
    within the band than the scratch holds is run again from the same state with more
    scratch (``advance``). ``scratch_growths`` lists each growth as (rows before, rows
    after, nodes that did not fit); ``overflow`` counts those nodes over all growths.
    """

    def __init__(self, templates, particles, state, material, walls=None, gravity=(0.0, 0.0, 0.0), dt=1e-5,
                 skin=None, omega_drum=0.0, drum_angle=0.0, initialize=True, contact_capacity=None):
        self.templates = list(templates)
        self.table = TemplateTable.from_templates(self.templates)
        self.particles = particles
        self.state = state
        self.material = material
        self.walls = walls if walls is not None else Walls()
        self.gravity = np.asarray(gravity, dtype=float)
        self.dt = float(dt)
        self.skin = float(skin) if skin is not None else 0.2 * float(particles.radius.min())
        self.omega_drum = float(omega_drum)
        self.drum_angle = float(drum_angle)
        n = particles.count
        self.omega = np.zeros((n, 3))
        step.update_angular_velocity(state.quaternion, state.angular_momentum, particles.inertia, self.omega)
        capacity = PENETRATION_CAPACITY if contact_capacity is None else int(contact_capacity)
        if capacity < 1:
            raise ValueError(f"contact_capacity must be a positive number of rows, not {contact_capacity}")
        self._scratch = _scratch(numba.config.NUMBA_NUM_THREADS, capacity)
        # the most nodes one contact search can find: every node of the largest level-set body
        # (exact spheres give no nodes: their pairs and walls are analytic)
        node_counts = np.diff(self.table.node_offset)[~self.table.is_sphere]
        self.node_limit = int(node_counts.max()) if len(node_counts) else 0
        self.scratch_growths = []
        self._shapes = Templates(
            is_sphere=self.table.is_sphere, radius=self.table.radius, grid_offset=self.table.grid_offset,
            grid_dims=self.table.grid_dims, grid_origin=self.table.grid_origin, grid_spacing=self.table.grid_spacing,
            grid_values=self.table.grid_values, node_offset=self.table.node_offset, nodes=self.table.nodes,
            node_normals=self.table.node_normals, link=self.table.link, bins=self.table.bins,
            bin_axis=self.table.bin_axis, bin_angle=self.table.bin_angle, bin_nodes=self.table.bin_nodes,
            bin_centre=self.table.bin_centre, bin_radius=self.table.bin_radius, lipschitz=self.table.lipschitz)
        self.rebuilds = 0
        self.overflow = 0
        self._build_pairs()
        if initialize:  # a resumed run restores forces and contacts instead
            self.evaluate_forces()

    # -- pair list -------------------------------------------------------------------------
    def _build_pairs(self):
        """A new Verlet list at the current positions, with a fresh (empty) contact store."""
        x = self.state.position
        pairs = cells.build_pairs(x, self.particles.bounding_radius + 0.5 * self.skin, self.lanes)
        self.contact_store = ContactStore.empty(pairs, x, len(self.walls.rows), self._node_caches())

    def _node_caches(self):
        """Whether the pair list keeps node caches: not when every template is an exact sphere."""
        return not bool(np.all(self.table.is_sphere))

    @property
    def lanes(self):
        """Blocks of the force pass: one per scratch block (thread)."""
        return self._scratch.hit_index.shape[0]

    @property
    def contact_capacity(self):
        """Rows of contact scratch each thread has now."""
        return self._scratch.hit_index.shape[1]

    # -- kernel bundles ----------------------------------------------------------------------
    def _bundles(self):
        """(world, bodies, particles, templates) of kernels.bundles for one kernel call, after
        checking what the kernels take on trust: shapes, dtypes and C order of the arrays."""
        s, p = self.state, self.particles
        n = p.count
        for name, array, shape, dtype in (
                ("state.position", s.position, (n, 3), np.float64), ("state.velocity", s.velocity, (n, 3), np.float64),
                ("state.quaternion", s.quaternion, (n, 4), np.float64),
                ("state.angular_momentum", s.angular_momentum, (n, 3), np.float64),
                ("state.force", s.force, (n, 3), np.float64), ("state.torque", s.torque, (n, 3), np.float64),
                ("particles.template", p.template, (n,), np.integer), ("particles.mass", p.mass, (n,), np.float64),
                ("particles.inertia", p.inertia, (n, 3), np.float64), ("particles.radius", p.radius, (n,), np.float64),
                ("particles.bounding_radius", p.bounding_radius, (n,), np.float64),
                ("walls.rows", self.walls.rows, (len(self.walls.rows), 8), np.float64)):
            if not isinstance(array, np.ndarray) or array.shape != shape or not np.issubdtype(array.dtype, dtype) \
                    or not array.flags.c_contiguous:
                got = (f"{array.dtype} {array.shape}{'' if array.flags.c_contiguous else ' not C-contiguous'}"
                       if isinstance(array, np.ndarray) else type(array).__name__)
                raise ValueError(f"{name} must be a C-contiguous {dtype.__name__} array of shape {shape}, not {got}")
        if self.walls.rows.shape[0] != self.contact_store.wall_count.shape[1]:
            raise ValueError(f"{len(self.walls.rows)} walls, but the contact store holds slots for "
                             f"{self.contact_store.wall_count.shape[1]}")
        if n and (p.template.min() < 0 or p.template.max() >= len(self.templates)):
            raise ValueError(f"particles.template must index the {len(self.templates)} templates")
        world = World(self.dt, np.ascontiguousarray(self.gravity, dtype=np.float64), self.omega_drum,
                      self.material.vector(), self.walls.rows)
        bodies = Bodies(s.position, s.velocity, s.quaternion, s.angular_momentum, s.force, s.torque, self.omega)
        particles = ParticleTable(p.template, p.mass, p.inertia, p.radius, p.bounding_radius)
        return world, bodies, particles, self._shapes

    def _changed_in_place(self):
        """The arrays a kernel call may write into: state, omega, contact slots, results and node
        caches. The pair list and its incidence are only read (a rebuild returns new ones), and
        what the call returns is assigned only once the call has dropped nothing."""
        s = self.state
        return [s.position, s.velocity, s.quaternion, s.angular_momentum, s.force, s.torque, self.omega,
                *self.contact_store.written_by_kernels()]

    def _without_overflow(self, call):
        """``call()``, a kernel call returning (result, penetrating nodes that did not fit the
        scratch), repeated with more scratch until it drops none; returns its result.

        Before the first try the arrays it changes are copied; a try that drops nodes is undone
        (the copies written back) and run again with max(2, 1 + dropped / rows) times the rows,
        at most ``node_limit``, where no search can drop a node. The scratch's size changes no
        arithmetic, so the result is bit for bit that of a scratch that never overflowed. With
        ``node_limit`` rows already (templates of few nodes, exact spheres) nothing is copied."""
        saved = None
        if self.contact_capacity < self.node_limit:
            saved = [a.copy() for a in self._changed_in_place()]
        while True:
            result, dropped = call()
            if dropped == 0:
                return result
            if saved is None:
                raise RuntimeError(f"{dropped} penetrating nodes did not fit {self.contact_capacity} rows of "
                                   f"contact scratch, which hold every node of the largest body ({self.node_limit})")
            for live, copy in zip(self._changed_in_place(), saved):
                np.copyto(live, copy)
            before = self.contact_capacity
            rows = min(max(2 * before, before + int(dropped)), self.node_limit)
            self._scratch = _scratch(numba.config.NUMBA_NUM_THREADS, rows)
            self.overflow += int(dropped)
            self.scratch_growths.append((before, self.contact_capacity, int(dropped)))

    def evaluate_forces(self):
        """Forces and torques at the current state (used before the first step)."""
        s, p = self.state, self.particles
        world, bodies, particles, shapes = self._bundles()
        step.update_angular_velocity(s.quaternion, s.angular_momentum, p.inertia, self.omega)
        store = self.contact_store
        lanes = step.lane_splits(self.lanes, world, bodies, particles, shapes, store.pair_bundle(),
                                 store.wall_bundle())

        def call():
            return None, step._evaluate_forces(world, bodies, particles, shapes, store.pair_bundle(),
                                               store.wall_bundle(), self._scratch, lanes,
                                               np.zeros(len(lanes.pairs) - 1), 0.0, False)

        self._without_overflow(call)

    def advance(self, n_steps):
        """Run ``n_steps`` (a whole number >= 0) time steps inside numba (with more contact scratch
        if the steps need it: ``_without_overflow``)."""
        try:
            n_steps = operator.index(n_steps)
        except TypeError:
            raise TypeError(f"n_steps must be a whole number of steps, not {n_steps!r}") from None
        if n_steps < 0:
            raise ValueError(f"n_steps must be >= 0, not {n_steps}")
        world, bodies, particles, shapes = self._bundles()
        if not np.isfinite(self.skin) or self.skin <= 0.0:
            raise ValueError(f"skin must be a positive length (m), not {self.skin}")
        store = self.contact_store

        def call():
            drum_angle, pair_contacts, rebuilds, overflow = step._advance(
                n_steps, self.skin, float(self.drum_angle), world, bodies, particles, shapes, store.pair_bundle(),
                store.wall_bundle(), self._scratch)
            return (drum_angle, pair_contacts, rebuilds), overflow

        self.drum_angle, pair_contacts, rebuilds = self._without_overflow(call)
        store.take_pairs(pair_contacts)
        self.rebuilds += rebuilds

    # -- exact restart --------------------------------------------------------------------
    def contact_arrays(self):
        """Everything besides State that the next step depends on (for checkpoints):
        the contact store's ``SAVED`` arrays."""
        return self.contact_store.arrays()

    def restore_contacts(self, arrays):
        """Take the contacts of ``arrays`` (a ContactStore, or a mapping of its ``SAVED`` arrays),
        copied: the simulation updates them in place, and a caller may restore the same arrays
        into a second simulation (seen in a test: the two shared one contact history). The node
        caches start empty: results do not depend on them."""
        if isinstance(arrays, ContactStore):
            arrays = arrays.arrays()
        self.contact_store = ContactStore.from_arrays(arrays, self._node_caches())

    # -- observables -------------------------------------------------------------------------
    def angular_velocity(self):
        return self.state.angular_velocity(self.particles.inertia)

    def kinetic_energy(self):
        """(translational, rotational) kinetic energy, J."""
        s, p = self.state, self.particles
        translational = 0.5 * float(np.sum(p.mass * np.sum(s.velocity ** 2, axis=1)))
        rotational = 0.5 * float(np.sum(s.angular_momentum ** 2 / p.inertia))
        return translational, rotational

    def contacts(self):
        """Current contacts as flat arrays: i, j (< 0: a wall), normal_force (N), normal (., 3),
        overlap (m). The normal is the direction of the normal force on i."""
        return self.contact_store.listing(self.walls.ids)
