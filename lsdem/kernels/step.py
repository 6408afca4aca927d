"""The time loop: many velocity-Verlet steps per call, all inside numba.

Loop order of one step (HOOMD-style, documented so checkpoints can resume it):
 1. half kick: v += dt/2 F/m, L_body += dt/2 R^T T (forces of the last step);
 2. drift: x += dt v; rotate q and L_body by the free-rotor splitting
    (quaternion.free_rotation); world angular velocity from the new state;
 3. drum angle += omega dt;
 4. if some particle moved more than skin/2 since the last build, rebuild the
    Verlet pair list and carry the contact slots over;
 5. forces: particle pairs in parallel (a contiguous block of the pair list per
    thread, cut by estimated cost: lane_splits), each pair writing only its own
    slots and results; then per particle in parallel (blocks likewise): gravity,
    the sum of its pair results in pair order (race-free, thread-count
    independent), and walls;
 6. half kick with the new forces.
Stages 1-2 of every step but a call's first run in the particle pass of stage 5 of the step
before, right after that particle's stage 6 (_evaluate_forces' ``chain``): the same arithmetic
in two parallel regions a step instead of four. A call ends after a stage 6, so between calls
(frames, checkpoints) positions and velocities belong to the same time, and how the steps are
split into calls never changes a result (tests/lsdem/test_energy.py).
Kernels take their arrays in the named bundles of kernels/bundles.py (bodies, particle table,
templates, world, pair and wall contacts, scratch), built once per call by
``lsdem.simulation.Simulation``, the entry point that checks them. A call between kernels still
passes each array of its bundles as its fields (a 2-D array is 7 words): a call with ~60 arrays
costs ~250 ns before any work, more than the whole contact of two exact spheres. So stage 5
tests reach inline (bounding spheres apart, a wall out of reach) and calls a kernel only for
level-set pairs and walls in reach; exact spheres (pairs and walls) are inlined whole
(kernels/spheres.py).
Nothing in the loop depends on the thread count, so the same input gives the
same bits on any number of threads.
"""

import numba
import numpy as np
from numba import prange

from . import cells, forces, narrowphase, quaternion, spheres, walls as wallkernels
from ._jit import allocating_kernel, inline_kernel, kernel, parallel_kernel
from .bundles import Grid, Lanes, NodeCache, NodeSet, PairContacts, Work
from .contacts import HOLDER, matching_rows, remap_bin_cache, remap_slots

MAX_PATCHES = narrowphase.MAX_PATCHES
SPLIT_COST_REACH = 4.0
"""Cost (in units of a pair whose bounding spheres are apart) of an exact-sphere pair in reach."""
SPLIT_COST_SPHERE_WALL = 2.0
"""Cost (in units of a particle's own work: gravity, kicks, drift) of an exact sphere's wall in reach.
The value that balances the two lanes' particle blocks of a settled 1000-sphere bed (cycles per
lane counted on one thread; a larger weight leaves the lane with more walls short)."""
SPLIT_COST_LEVELSET = 1000.0
"""Cost of a level-set pair (wall) in reach, and again of each of its contacts: a narrow phase of
~3 us against ~3 ns for the test that finds a pair apart."""
CACHE_MARGIN = 0.02
"""How far (in node-holder equivalent radii) a pair's nodes may move relative to the partner
before its cached candidate nodes (narrowphase.levelset_pair_cached) are chosen again.
A wider margin keeps more candidates that are tested every step, a narrower one chooses more
often (~4 us a choice at 1000 nodes). At 0.02 the bench bed (bench/solver.py, 1000 nodes)
tests ~20,000 nodes a step for ~15,000 in the band, and a pair chooses again every ~40 steps;
it was the fastest of 0.01, 0.02 and 0.05 there (bench/RESULTS.md)."""


@inline_kernel
def _pair_contact(k, tid, world, bodies, particles, shapes, contacts, scratch):
    """Pair k of ``contacts`` (bundles.PairContacts) with at least one level-set body: narrow
    phase and response, in scratch block tid. Returns (deepest overlap, overflow)."""
    x, q, bound, template = bodies.x, bodies.q, particles.bound, particles.template
    t_sphere = shapes.is_sphere
    i = contacts.pairs[k, 0]
    j = contacts.pairs[k, 1]
    # node holder n, grid holder g (see narrowphase's docstring)
    if t_sphere[template[j]] or (not t_sphere[template[i]] and bound[i] <= bound[j]):
        n, g = i, j
    else:
        n, g = j, i
    tn = template[n]
    tg = template[g]
    r_star = forces.harmonic(particles.radius[n], particles.radius[g])
    grid = Grid(t_sphere[tg], shapes.radius[tg], shapes.lipschitz[tg], shapes.grid_values, shapes.grid_offset[tg],
                shapes.grid_dims[tg, 0], shapes.grid_dims[tg, 1], shapes.grid_dims[tg, 2], shapes.grid_origin[tg],
                shapes.grid_spacing[tg], bound[g])
    cache = NodeCache(contacts.cache_pose[k], contacts.cache_nodes[k], contacts.cache_count[k:k + 1])
    count, overflow = narrowphase.levelset_pair_cached(
        _node_set(shapes, tn), x[n], q[n], bound[n], CACHE_MARGIN * particles.radius[n],
        world.material[forces.E_STAR], r_star, grid, x[g], q[g], cache, _thread_work(scratch, tid))
    if count == 0 and contacts.count[k] == 0:  # nothing now or before: force and torques are zero already
        return 0.0, overflow
    deepest = _respond_pair(k, tid, n, g, count, r_star, world, bodies, particles, contacts, scratch)
    return deepest, overflow


@inline_kernel
def _node_set(shapes, t):
    """bundles.NodeSet of template t's nodes and direction bins."""
    return NodeSet(shapes.nodes, shapes.node_normals, shapes.bins[t], shapes.bins[t + 1], shapes.bin_axis,
                   shapes.bin_angle, shapes.bin_nodes, shapes.bin_centre, shapes.bin_radius, shapes.link[t])


@inline_kernel
def _thread_work(scratch, tid):
    """bundles.Work: thread tid's block of the contact search's scratch (views, no copies)."""
    s = scratch
    return Work(s.hit_index[tid], s.hit_depth[tid], s.hit_gradient[tid], s.hit_point[tid], s.parent[tid],
                s.label[tid], s.patch[tid], s.deepest[tid], s.fit[tid], s.contact_delta[tid], s.contact_normal[tid],
                s.contact_point[tid], s.contact_force[tid], s.contact_torque[tid])


@inline_kernel
def _found(scratch, tid):
    """Thread tid's contacts of the last search: (delta, normal, point, force, torque), as
    forces.respond takes them."""
    s = scratch
    return (s.contact_delta[tid], s.contact_normal[tid], s.contact_point[tid], s.contact_force[tid],
            s.contact_torque[tid])


@inline_kernel
def _respond_pair(k, tid, n, g, count, r_star, world, bodies, particles, contacts, scratch):
    """The law on pair k's ``count`` new contacts (node holder n, grid holder g) in scratch
    block tid: slots, history and the pair's force and torques. Returns the deepest overlap."""
    x, v, q, omega = bodies.x, bodies.v, bodies.q, bodies.omega
    mass, inertia, radius = particles.mass, particles.inertia, particles.radius
    s = scratch
    acc = s.accumulate[tid]
    for r in range(3):
        for e in range(3):
            acc[r, e] = 0.0
    m_star = forces.harmonic(mass[n], mass[g])
    spin = forces.harmonic(forces.least_moment(inertia, n), forces.least_moment(inertia, g))
    match = 0.5 * min(radius[n], radius[g])
    deepest = forces.respond(count, _found(s, tid), (x[n], v[n], omega[n], radius[n]),
                             (x[g], v[g], omega[g], radius[g]), False, q[g],
                             (contacts.count[k], contacts.geometry[k], contacts.spring[k]),
                             (s.old_anchor[tid], s.old_spring[tid], s.used[tid]), (match, r_star, m_star, spin),
                             world.material, world.dt, acc)
    contacts.count[k] = count
    first_holds = n == contacts.pairs[k, 0]
    holder = 0.0 if first_holds else 1.0
    for c in range(count):
        contacts.geometry[k, c, HOLDER] = holder
    sign = 1.0 if first_holds else -1.0
    for e in range(3):
        contacts.force[k, e] = sign * acc[0, e]
        contacts.torque[k, 0, e] = acc[1, e] if first_holds else acc[2, e]
        contacts.torque[k, 1, e] = acc[2, e] if first_holds else acc[1, e]
    return deepest


@inline_kernel
def _pairs_apart(k, pairs, x, bound):
    """Pair k's bounding spheres are apart: no contact, and no call (a call of _pair_contact,
    with its ~60 arrays, costs ~250 ns before any work)."""
    i = pairs[k, 0]
    j = pairs[k, 1]
    d0 = x[i, 0] - x[j, 0]
    d1 = x[i, 1] - x[j, 1]
    d2 = x[i, 2] - x[j, 2]
    reach = bound[i] + bound[j]
    return d0 * d0 + d1 * d1 + d2 * d2 >= reach * reach


@inline_kernel
def _clear_pair(k, p_count, pair_force, pair_torque):
    """No contact and no history for pair k. A pair with no slots has zero force and torques
    already (a rebuilt list starts them at zero), so nothing is written: the stores would dirty
    cache lines that the other thread is writing (false sharing)."""
    if p_count[k] == 0:
        return
    p_count[k] = 0
    for e in range(3):
        pair_force[k, e] = 0.0
        pair_torque[k, 0, e] = 0.0
        pair_torque[k, 1, e] = 0.0


@inline_kernel
def _clear_of_wall(walls, w, is_sphere, x, p, radius, bound, link):
    """Particle p's bounding sphere (and, for nodes, the fit band) is clear of wall w: the
    test that wallkernels.wall_contacts starts with, made before the call."""
    centre, _, _, _ = wallkernels.wall_row_phi(walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3], walls[w, 4],
                                               walls[w, 5], walls[w, 6], walls[w, 7], x[p, 0], x[p, 1], x[p, 2])
    if is_sphere:
        return centre >= bound[p]
    return centre >= bound[p] + narrowphase.fit_band(link, radius[p], np.inf)


@inline_kernel
def _wall_force(p, w, tid, world, bodies, particles, shapes, contacts, scratch):
    """Contacts of particle p (a level-set body) with wall w (slots in ``contacts``,
    bundles.WallContacts), their force and torque on p in scratch.accumulate[tid][0:2]
    (zeroed first). Returns the overflow count."""
    tp = particles.template[p]
    radius = particles.radius
    cache = NodeCache(contacts.cache_pose[p, w], contacts.cache_nodes[p, w], contacts.cache_count[p, w:w + 1])
    count, overflow = wallkernels.wall_contacts_cached(
        world.walls[w], shapes.is_sphere[tp], radius[p], particles.bound[p], bodies.x[p], bodies.q[p],
        _node_set(shapes, tp), world.material[forces.E_STAR], CACHE_MARGIN * radius[p], cache,
        _thread_work(scratch, tid))
    _respond_wall(p, w, tid, count, world, bodies, particles, contacts, scratch)
    return overflow


@inline_kernel
def _respond_wall(p, w, tid, count, world, bodies, particles, contacts, scratch):
    """The law on particle p's ``count`` new contacts with wall w: force and torque on p in
    scratch.accumulate[tid][0:2] (zeroed first), slots and history."""
    x, v, q, omega = bodies.x, bodies.v, bodies.q, bodies.omega
    radius = particles.radius
    s = scratch
    acc = s.accumulate[tid]
    for r in range(3):
        for e in range(3):
            acc[r, e] = 0.0
    if count == 0 and contacts.count[p, w] == 0:
        return
    w_axis = s.wall_axis[tid]
    w_axis[0] = 0.0
    w_axis[1] = 0.0
    w_axis[2] = world.omega_drum if wallkernels.wall_turns(world.walls[w]) else 0.0
    forces.respond(count, _found(s, tid), (x[p], v[p], omega[p], radius[p]), (x[p], v[p], w_axis, np.inf), True,
                   q[p], (contacts.count[p, w], contacts.geometry[p, w], contacts.spring[p, w]),
                   (s.old_anchor[tid], s.old_spring[tid], s.used[tid]),
                   (0.5 * radius[p], radius[p], particles.mass[p], forces.least_moment(particles.inertia, p)),
                   world.material, world.dt, acc)
    contacts.count[p, w] = count


@kernel
def pair_costs(pairs, x, bound, template, t_sphere, p_count, cost):
    """Fill cost (pairs,) with each pair's estimated stage 5 work at the current positions, in
    units of a pair found apart: what lane_split balances."""
    for k in range(pairs.shape[0]):
        if _pairs_apart(k, pairs, x, bound):
            cost[k] = 1.0
        elif t_sphere[template[pairs[k, 0]]] and t_sphere[template[pairs[k, 1]]]:
            cost[k] = SPLIT_COST_REACH
        else:
            cost[k] = SPLIT_COST_LEVELSET * (1.0 + p_count[k])


@kernel
def particle_costs(x, template, t_sphere, radius, bound, t_link, walls, inc_offset, w_count, cost):
    """Fill cost (N,) with each particle's estimated stage 5 work: its sums over pairs, its walls."""
    for p in range(x.shape[0]):
        tp = template[p]
        total = 1.0 + 0.25 * (inc_offset[p + 1] - inc_offset[p])
        for w in range(walls.shape[0]):
            if not _clear_of_wall(walls, w, t_sphere[tp], x, p, radius, bound, t_link[tp]):
                total += SPLIT_COST_SPHERE_WALL if t_sphere[tp] else SPLIT_COST_LEVELSET * (1.0 + w_count[p, w])
        cost[p] = total


@kernel
def lane_split(cost, bounds):
    """Fill bounds (lanes + 1,) with contiguous blocks of rows, one per lane, of about equal total
    cost (rows,): lane l does rows bounds[l] to bounds[l + 1].

    Contiguous, not dealt round the lanes in short runs: each thread then writes its own part of
    the per-pair (per-particle) results, where dealt runs put neighbouring rows on the other core
    all the time. Blocks of equal length would give one of 2 threads most of an SH bed's contacts,
    so they are cut by cost. Which rows a lane does never changes a result."""
    lanes = bounds.shape[0] - 1
    total = 0.0
    for r in range(cost.shape[0]):
        total += cost[r]
    bounds[0] = 0
    lane = 1
    running = 0.0
    for r in range(cost.shape[0]):
        while lane < lanes and running >= total * lane / lanes:
            bounds[lane] = r
            lane += 1
        running += cost[r]
    while lane <= lanes:
        bounds[lane] = cost.shape[0]
        lane += 1


@allocating_kernel
def lane_splits(lanes, world, bodies, particles, shapes, pair_contacts, wall_contacts):
    """bundles.Lanes of the force pass's blocks (lane_split), each (lanes + 1,), cut at the start
    of a call and at every rebuild of the pair list. The estimate is serial (~10 us for 1000
    spheres), hence not every step; a stale one only balances worse."""
    x, template, bound = bodies.x, particles.template, particles.bound
    cost = np.empty(pair_contacts.pairs.shape[0])
    pair_costs(pair_contacts.pairs, x, bound, template, shapes.is_sphere, pair_contacts.count, cost)
    pair_bounds = np.empty(lanes + 1, dtype=np.int64)
    lane_split(cost, pair_bounds)
    cost = np.empty(x.shape[0])
    particle_costs(x, template, shapes.is_sphere, particles.radius, bound, shapes.link, world.walls,
                   pair_contacts.incidence_offset, wall_contacts.count, cost)
    particle_bounds = np.empty(lanes + 1, dtype=np.int64)
    lane_split(cost, particle_bounds)
    return Lanes(pair_bounds, particle_bounds)


@kernel
def _pair_lane(lane, world, bodies, particles, shapes, contacts, scratch, lanes):
    """Stage 5's pairs of one lane (lanes.pairs[lane] to lanes.pairs[lane + 1]): each pair's
    slots and results (bundles.PairContacts). Compiled without NRT, so its reads of the bundles
    count no references. Returns the nodes that did not fit the scratch."""
    pairs, x, bound = contacts.pairs, bodies.x, particles.bound
    t_sphere, template = shapes.is_sphere, particles.template
    overflow = 0
    for k in range(lanes.pairs[lane], lanes.pairs[lane + 1]):
        if _pairs_apart(k, pairs, x, bound):
            _clear_pair(k, contacts.count, contacts.force, contacts.torque)
            continue
        if t_sphere[template[pairs[k, 0]]] and t_sphere[template[pairs[k, 1]]]:
            spheres.sphere_pair(k, world, bodies, particles, contacts)
            continue
        tid = numba.get_thread_id()
        deepest, extra = _pair_contact(k, tid, world, bodies, particles, shapes, contacts, scratch)
        overflow += extra
    return overflow


@kernel
def _particle_lane(lane, world, bodies, particles, shapes, pair_contacts, wall_contacts, scratch, lanes, moved, kick,
                   chain):
    """Stage 5's particles of one lane (lanes.particles[lane] to lanes.particles[lane + 1]):
    gravity, the sum of each particle's pair results in pair order, its walls; with ``kick``
    stage 6 and with ``chain`` stages 1-2 of the next step (_evaluate_forces), and in moved[lane]
    the lane's largest squared displacement from the pair list's reference. Returns the nodes
    that did not fit the scratch."""
    x, v, q, L, F, T = bodies.x, bodies.v, bodies.q, bodies.L, bodies.F, bodies.T
    mass, inertia, radius, bound = particles.mass, particles.inertia, particles.radius, particles.bound
    template, t_sphere, t_link = particles.template, shapes.is_sphere, shapes.link
    gravity, walls, dt = world.gravity, world.walls, world.dt
    inc_offset, inc_index, inc_side = (pair_contacts.incidence_offset, pair_contacts.incidence_index,
                                       pair_contacts.incidence_side)
    pair_force, pair_torque, reference = pair_contacts.force, pair_contacts.torque, pair_contacts.reference
    w_count = wall_contacts.count
    accumulate = scratch.accumulate
    overflow = 0
    farthest = 0.0
    for p in range(lanes.particles[lane], lanes.particles[lane + 1]):
        f0 = mass[p] * gravity[0]
        f1 = mass[p] * gravity[1]
        f2 = mass[p] * gravity[2]
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        for e in range(inc_offset[p], inc_offset[p + 1]):
            k = inc_index[e]
            if inc_side[e] == 0:
                f0 += pair_force[k, 0]
                f1 += pair_force[k, 1]
                f2 += pair_force[k, 2]
                t0 += pair_torque[k, 0, 0]
                t1 += pair_torque[k, 0, 1]
                t2 += pair_torque[k, 0, 2]
            else:
                f0 -= pair_force[k, 0]
                f1 -= pair_force[k, 1]
                f2 -= pair_force[k, 2]
                t0 += pair_torque[k, 1, 0]
                t1 += pair_torque[k, 1, 1]
                t2 += pair_torque[k, 1, 2]
        tp = template[p]
        for w in range(walls.shape[0]):
            if _clear_of_wall(walls, w, t_sphere[tp], x, p, radius, bound, t_link[tp]):
                if w_count[p, w] != 0:  # unconditional, it dirtied lines the other thread writes
                    w_count[p, w] = 0  # what a call would leave: no contact, no history
                continue
            if t_sphere[tp]:
                (w0, w1, w2), (m0, m1, m2) = spheres.sphere_wall(p, w, world, bodies, particles, wall_contacts)
                f0 += w0
                f1 += w1
                f2 += w2
                t0 += m0
                t1 += m1
                t2 += m2
                continue
            tid = numba.get_thread_id()
            overflow += _wall_force(p, w, tid, world, bodies, particles, shapes, wall_contacts, scratch)
            f0 += accumulate[tid, 0, 0]
            f1 += accumulate[tid, 0, 1]
            f2 += accumulate[tid, 0, 2]
            t0 += accumulate[tid, 1, 0]
            t1 += accumulate[tid, 1, 1]
            t2 += accumulate[tid, 1, 2]
        F[p, 0] = f0
        F[p, 1] = f1
        F[p, 2] = f2
        T[p, 0] = t0
        T[p, 1] = t1
        T[p, 2] = t2
        if kick != 0.0:
            _half_kick(p, kick, v, q, L, F, T, mass)
            if chain:
                _half_kick(p, kick, v, q, L, F, T, mass)
                _drift_one(p, dt, x, v, q, L, inertia)
                _world_spin(p, q, L, inertia, bodies.omega)
                d0 = x[p, 0] - reference[p, 0]
                d1 = x[p, 1] - reference[p, 1]
                d2 = x[p, 2] - reference[p, 2]
                farthest = max(farthest, d0 * d0 + d1 * d1 + d2 * d2)
    moved[lane] = farthest
    return overflow


@parallel_kernel
def _evaluate_forces(world, bodies, particles, shapes, pair_contacts, wall_contacts, scratch, lanes, moved, kick,
                     chain):
    """Stage 5 of the loop: all contact forces and torques for the current positions; with
    ``kick``, also stage 6, and with ``chain`` stages 1-2 of the next step.

    Each particle's stage 6 (and 1-2) needs only its own new force and torque, so it is done
    right after them, in the same pass over the particles: two parallel regions a step instead of
    four (a region costs ~5 us to start on 2 threads here, 1000 spheres ~0.24 ms a step), and the
    same arithmetic. kick: 0.0, forces alone; else the half step (s). chain: after the half kick,
    the next step's half kick, drift and angular velocity, and in moved (lanes,) each lane's
    largest squared displacement from the pair list's reference (what
    cells.max_displacement_squared finds). Each lane's work is one call of a kernel without NRT
    (_pair_lane, _particle_lane): reads of the bundles in the parallel region itself would
    count references.

    Returns the number of penetrating nodes that did not fit the scratch space
    (should stay 0; a warning sign of huge overlaps).
    """
    overflow = 0
    # one lane per scratch block (a block per thread), each doing a contiguous block of pairs and
    # then of particles, cut by estimated cost (lane_splits)
    count = scratch.hit_index.shape[0]
    for lane in prange(count):
        overflow += _pair_lane(lane, world, bodies, particles, shapes, pair_contacts, scratch, lanes)
    for lane in prange(count):
        overflow += _particle_lane(lane, world, bodies, particles, shapes, pair_contacts, wall_contacts, scratch,
                                   lanes, moved, kick, chain)
    return overflow


@inline_kernel
def _world_spin(p, q, L, inertia, omega):
    """Particle p's world angular velocity from its body angular momentum and orientation."""
    a, b, c = quaternion.rotate(q[p], L[p, 0] / inertia[p, 0], L[p, 1] / inertia[p, 1], L[p, 2] / inertia[p, 2])
    omega[p, 0] = a
    omega[p, 1] = b
    omega[p, 2] = c


@inline_kernel
def _half_kick(p, half, v, q, L, F, T, mass):
    """Particle p's half kick by ``half`` (s): v += half F / m, L_body += half R^T T."""
    for e in range(3):
        v[p, e] += half * F[p, e] / mass[p]
    b0, b1, b2 = quaternion.rotate_inverse(q[p], T[p, 0], T[p, 1], T[p, 2])
    L[p, 0] += half * b0
    L[p, 1] += half * b1
    L[p, 2] += half * b2


@inline_kernel
def _drift_one(p, dt, x, v, q, L, inertia):
    """Particle p's drift: x += dt v, and the free-rotor rotation of q and L_body."""
    for e in range(3):
        x[p, e] += dt * v[p, e]
    quaternion.free_rotation(q[p], L[p], inertia[p], dt)


@parallel_kernel
def update_angular_velocity(q, L, inertia, omega):
    """World angular velocity (N, 3) from body angular momentum and orientation."""
    for p in prange(q.shape[0]):
        _world_spin(p, q, L, inertia, omega)


@parallel_kernel
def update_angular_velocity(q, L, inertia, omega):
    """World angular velocity (N, 3) from body angular momentum and orientation."""
    for p in prange(q.shape[0]):
        _world_spin(p, q, L, inertia, omega)


@parallel_kernel
def kick(dt, x, v, q, L, F, T, mass):
    """Every particle's half kick by dt / 2 (stage 1 or 6 alone): bench/solver.py's timing of the
    integration's share of a step."""
    for p in prange(x.shape[0]):
        _half_kick(p, 0.5 * dt, v, q, L, F, T, mass)


@parallel_kernel
def drift(dt, x, v, q, L, inertia):
    """Every particle's drift by dt (stage 2 alone): bench/solver.py's timing, as ``kick``."""
    for p in prange(x.shape[0]):
        _drift_one(p, dt, x, v, q, L, inertia)


@parallel_kernel
def _kick_drift(dt, bodies, particles):
    """Stages 1-2 of the loop in one parallel region: kick, drift and update_angular_velocity
    one after the other, particle by particle (the same arithmetic), with two fewer regions to
    start each step (~3 us each on 2 threads here, 1-2 % of a 300-sphere step). The arrays are
    taken from the bundles before the loop (reads inside it would count references)."""
    x, v, q, L, F, T, omega = bodies.x, bodies.v, bodies.q, bodies.L, bodies.F, bodies.T, bodies.omega
    mass, inertia = particles.mass, particles.inertia
    for p in prange(x.shape[0]):
        _half_kick(p, 0.5 * dt, v, q, L, F, T, mass)
        _drift_one(p, dt, x, v, q, L, inertia)
        _world_spin(p, q, L, inertia, omega)


@allocating_kernel
def _rebuilt(pair_contacts, x, bound, skin, lanes, any_levelset):
    """A new pair list (bundles.PairContacts) for positions x: the pairs within bound + skin/2
    of each other, their contact slots and (with a level-set body) node caches carried over from
    ``pair_contacts``, zero results and the positions as the new reference."""
    new_pairs = cells.build_pairs(x, bound + 0.5 * skin, lanes)
    old_row = matching_rows(pair_contacts.pairs, new_pairs, x.shape[0])
    count, geometry, spring = remap_slots(old_row, pair_contacts.count, pair_contacts.geometry,
                                          pair_contacts.spring)
    cache_pose, cache_nodes, cache_count = (pair_contacts.cache_pose, pair_contacts.cache_nodes,
                                            pair_contacts.cache_count)
    if any_levelset:
        cache_pose, cache_nodes, cache_count = remap_bin_cache(old_row, cache_pose, cache_nodes, cache_count)
    inc_offset, inc_index, inc_side = cells.pair_incidence(new_pairs, x.shape[0])
    reference = pair_contacts.reference
    reference[:, :] = x
    return PairContacts(new_pairs, count, geometry, spring, cache_pose, cache_nodes, cache_count, inc_offset,
                        inc_index, inc_side, np.zeros((new_pairs.shape[0], 3)), np.zeros((new_pairs.shape[0], 2, 3)),
                        reference)


@allocating_kernel
def _advance(n_steps, skin, drum_angle, world, bodies, particles, shapes, pair_contacts, wall_contacts, scratch):
    """Advance the state by ``n_steps`` steps of world.dt (loop order in the module docstring);
    the entry point is ``lsdem.simulation.Simulation.advance``, which checks the arrays.

    Arrays are updated in place where their size cannot change; the pair list and everything
    sized by it may be rebuilt, so they are returned: (drum angle, pair contacts
    (bundles.PairContacts), rebuilds, overflow). A rebuilt pair list carries its pairs' contact
    slots and node caches over; the caches only speed up the narrow phase and never change its
    result.
    """
    rebuilds = 0
    overflow = 0
    dt = world.dt
    limit = (0.5 * skin) ** 2
    any_levelset = False  # pairs of exact spheres never touch the node caches
    for t in range(shapes.is_sphere.shape[0]):
        if not shapes.is_sphere[t]:
            any_levelset = True
    count = scratch.hit_index.shape[0]
    lanes = lane_splits(count, world, bodies, particles, shapes, pair_contacts, wall_contacts)
    moved = np.zeros(count)
    for step in range(n_steps):
        if step == 0:  # later steps' stages 1-2 end the step before (_evaluate_forces' chain)
            _kick_drift(dt, bodies, particles)
            farthest = cells.max_displacement_squared(bodies.x, pair_contacts.reference)
        else:
            farthest = moved.max()
        drum_angle += world.omega_drum * dt
        if farthest > limit:
            pair_contacts = _rebuilt(pair_contacts, bodies.x, particles.bound, skin, count, any_levelset)
            rebuilds += 1
            lanes = lane_splits(count, world, bodies, particles, shapes, pair_contacts, wall_contacts)
        overflow += _evaluate_forces(world, bodies, particles, shapes, pair_contacts, wall_contacts, scratch, lanes,
                                     moved, 0.5 * dt, step + 1 < n_steps)
    return drum_angle, pair_contacts, rebuilds, overflow
