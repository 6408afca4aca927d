"""Simulation: particles, walls and contacts advanced by the numba time loop.

The Python side validates, owns the arrays and I/O; ``kernels.step.advance``
does many steps per call. A run is a list of scheduled operations (frames,
thermo rows, checkpoints) around ``advance`` calls of as many steps as fit
before the next scheduled one (see ``lsdem.run``).
"""

from dataclasses import dataclass, field

import numba
import numpy as np

from .kernels import cells, narrowphase, step
from .kernels.forces import GEOMETRY
from .state import DRUM_CYLINDER, Particles, State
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
        return self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio ** 2))

    def vector(self):
        return np.array([self.effective_modulus, self.poisson_ratio, self.friction, self.rolling_friction,
                         self.damping_normal, self.damping_tangential])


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
    """Contact scratch of ``capacity`` rows per thread (raised to SCRATCH_MIN_ROWS) in the order
    ``kernels.step.evaluate_forces`` unpacks it."""
    capacity = max(int(capacity), SCRATCH_MIN_ROWS)
    patches = narrowphase.MAX_PATCHES
    return (
        _per_thread(threads, (capacity,), np.int64),
        _per_thread(threads, (capacity,)),
        _per_thread(threads, (capacity, 6)),  # partner's grad(phi), minus the node's normal
        _per_thread(threads, (capacity, 3)),
        _per_thread(threads, (capacity,), np.int64),
        _per_thread(threads, (capacity,), np.int64),
        _per_thread(threads, (capacity,), np.int64),
        _per_thread(threads, (patches,), np.int64),
        _per_thread(threads, (narrowphase.FIT_WORK + capacity,)),  # the fit's work space, then d delta / d d_a
        _per_thread(threads, (patches,)),
        _per_thread(threads, (patches, 3)),
        _per_thread(threads, (patches, 3)),
        _per_thread(threads, (patches, 3)),
        _per_thread(threads, (patches, 3)),
        _per_thread(threads, (patches, 3)),
        _per_thread(threads, (patches, 3)),
        _per_thread(threads, (patches,), np.bool_),
        _per_thread(threads, (3, 3)),
        _per_thread(threads, (3,)),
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
        w = len(self.walls.rows)
        self.wall_count = np.zeros((n, w), dtype=np.int64)
        self.wall_geometry = np.zeros((n, w, narrowphase.MAX_PATCHES, GEOMETRY))
        self.wall_spring = np.zeros((n, w, narrowphase.MAX_PATCHES, 3))
        self.wall_cache = step.empty_wall_cache(n, w)
        self.rebuilds = 0
        self.overflow = 0
        self._build_pairs()
        if initialize:  # a resumed run restores forces and contacts instead
            self.evaluate_forces()

    # -- pair list -------------------------------------------------------------------------
    def _build_pairs(self):
        x = self.state.position
        self.pairs = cells.build_pairs(x, self.particles.bounding_radius + 0.5 * self.skin, len(self._scratch[0]))
        old = getattr(self, "pair_count", None)
        if old is None:
            self.pair_count = np.zeros(len(self.pairs), dtype=np.int64)
            self.pair_geometry = np.zeros((len(self.pairs), narrowphase.MAX_PATCHES, GEOMETRY))
            self.pair_spring = np.zeros((len(self.pairs), narrowphase.MAX_PATCHES, 3))
        self.incidence = cells.pair_incidence(self.pairs, self.particles.count)
        self.bin_cache = step.empty_bin_cache(self._bin_cache_rows())
        self.pair_force = np.zeros((len(self.pairs), 3))
        self.pair_torque = np.zeros((len(self.pairs), 2, 3))
        self.reference = x.copy()

    def _bin_cache_rows(self):
        """Rows of node cache the pair list needs: none when every template is an exact sphere."""
        return 0 if bool(np.all(self.table.is_sphere)) else len(self.pairs)

    def _common(self):
        p, s = self.particles, self.state
        return (s.position, s.velocity, s.quaternion, s.angular_momentum, s.force, s.torque, self.omega,
                p.template, p.mass, p.inertia, p.radius, p.bounding_radius,
                *self.table.kernel_arguments(), self.material.vector(), self.walls.rows)

    @property
    def contact_capacity(self):
        """Rows of contact scratch each thread has now."""
        return self._scratch[0].shape[1]

    def _changed_in_place(self):
        """The arrays a kernel call may write into: state, omega, contact slots, results and node
        caches. The pair list and its incidence are only read (a rebuild returns new ones), and
        what the call returns is assigned only once the call has dropped nothing."""
        s = self.state
        return [s.position, s.velocity, s.quaternion, s.angular_momentum, s.force, s.torque, self.omega,
                self.pair_count, self.pair_geometry, self.pair_spring, self.pair_force, self.pair_torque,
                self.reference, self.wall_count, self.wall_geometry, self.wall_spring, *self.bin_cache,
                *self.wall_cache]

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
        step.update_angular_velocity(s.quaternion, s.angular_momentum, p.inertia, self.omega)
        bounds = step.lane_splits(len(self._scratch[0]), s.position, p.template, self.table.is_sphere, p.radius,
                                  p.bounding_radius, self.table.link, self.walls.rows, self.pairs, self.pair_count,
                                  self.incidence[0], self.wall_count)

        def call():
            return None, step.evaluate_forces(
                self.dt, self.gravity, self.omega_drum, s.position, s.velocity, s.quaternion, self.omega,
                s.force, s.torque, p.template, p.mass, p.inertia, p.radius, p.bounding_radius,
                *self.table.kernel_arguments(), self.material.vector(), self.walls.rows,
                self.pairs, self.pair_count, self.pair_geometry, self.pair_spring, *self.bin_cache, *self.incidence,
                self.wall_count, self.wall_geometry, self.wall_spring, *self.wall_cache, self._scratch,
                self.pair_force, self.pair_torque, *bounds, s.angular_momentum, self.reference,
                np.zeros(len(bounds[0]) - 1), 0.0, False)

        self._without_overflow(call)

    def advance(self, n_steps):
        """Run ``n_steps`` time steps inside numba (with more contact scratch if the steps need it:
        ``_without_overflow``)."""
        def call():
            result = step.advance(
                int(n_steps), self.dt, self.skin, self.gravity, self.omega_drum, self.drum_angle, *self._common(),
                self.pairs, self.pair_count, self.pair_geometry, self.pair_spring, *self.bin_cache, *self.incidence,
                self.reference, self.wall_count, self.wall_geometry, self.wall_spring, *self.wall_cache,
                self._scratch, self.pair_force, self.pair_torque)
            return result, result[-1]

        (self.drum_angle, self.pairs, self.pair_count, self.pair_geometry, self.pair_spring, pose, bins, count,
         off, idx, side, self.pair_force, self.pair_torque, rebuilds, _) = self._without_overflow(call)
        self.bin_cache = (pose, bins, count)
        self.incidence = (off, idx, side)
        self.rebuilds += rebuilds

    # -- exact restart --------------------------------------------------------------------
    CONTACT_ARRAYS = ("pairs", "pair_count", "pair_geometry", "pair_spring", "pair_force", "pair_torque",
                      "reference", "wall_count", "wall_geometry", "wall_spring")

    def contact_arrays(self):
        """Everything besides State that the next step depends on (for checkpoints)."""
        return {name: getattr(self, name) for name in self.CONTACT_ARRAYS}

    def restore_contacts(self, arrays):
        for name in self.CONTACT_ARRAYS:
            # a copy: the simulation updates these in place, and a caller may restore the same
            # arrays into a second simulation (seen in a test: the two shared one contact history)
            setattr(self, name, np.array(arrays[name], order="C", copy=True))
        self.incidence = cells.pair_incidence(self.pairs, self.particles.count)
        # caches: results do not depend on them
        self.bin_cache = step.empty_bin_cache(self._bin_cache_rows())
        self.wall_cache = step.empty_wall_cache(self.particles.count, len(self.walls.rows))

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
        rows_i, rows_j, fn, normal, overlap = [], [], [], [], []
        k, c = np.nonzero(np.arange(self.pair_geometry.shape[1])[None, :] < self.pair_count[:, None])
        if len(k):
            geometry = self.pair_geometry[k, c]
            sign = np.where(geometry[:, 8] == 0.0, 1.0, -1.0)
            rows_i.append(self.pairs[k, 0])
            rows_j.append(self.pairs[k, 1])
            fn.append(geometry[:, 1])
            normal.append(geometry[:, 2:5] * sign[:, None])
            overlap.append(geometry[:, 0])
        p, w, c = np.nonzero(np.arange(self.wall_geometry.shape[2])[None, None, :] < self.wall_count[:, :, None])
        if len(p):
            geometry = self.wall_geometry[p, w, c]
            rows_i.append(p)
            rows_j.append(np.asarray(self.walls.ids, dtype=np.int64)[w])
            fn.append(geometry[:, 1])
            normal.append(geometry[:, 2:5])
            overlap.append(geometry[:, 0])
        if not rows_i:
            return {"i": np.zeros(0, np.int64), "j": np.zeros(0, np.int64), "normal_force": np.zeros(0),
                    "normal": np.zeros((0, 3)), "overlap": np.zeros(0)}
        return {"i": np.concatenate(rows_i), "j": np.concatenate(rows_j), "normal_force": np.concatenate(fn),
                "normal": np.concatenate(normal), "overlap": np.concatenate(overlap)}
