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
before, right after that particle's stage 6 (evaluate_forces' ``chain``): the same arithmetic
in two parallel regions a step instead of four. A call ends after a stage 6, so between calls
(frames, checkpoints) positions and velocities belong to the same time, and how the steps are
split into calls never changes a result (tests/lsdem/test_energy.py).
A call between kernels passes each array as its fields (a 2-D array is 7 words): a call with
~60 arrays costs ~250 ns before any work, more than the whole contact of two exact spheres. So
stage 5 tests reach inline (bounding spheres apart, a wall out of reach) and calls a kernel only
for level-set pairs and walls in reach; exact spheres (pairs and walls) are inlined whole
(kernels/spheres.py).
Nothing in the loop depends on the thread count, so the same input gives the
same bits on any number of threads.
"""

import numba
import numpy as np
from numba import prange

from . import cells, forces, narrowphase, quaternion, spheres, walls as wallkernels
from ._jit import allocating_kernel, inline_kernel, kernel, parallel_kernel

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


def empty_wall_cache(particle_count, wall_count):
    """Per particle and wall node caches (pose, nodes, count), all to be chosen at first use."""
    return (np.full((particle_count, wall_count, 12), np.nan),
            np.zeros((particle_count, wall_count, narrowphase.CACHE_NODES), dtype=np.int16),
            np.zeros((particle_count, wall_count), dtype=np.int64))


@allocating_kernel
def empty_bin_cache(pair_count):
    """A pair list's node caches (pose, nodes, count), all to be chosen at first use. Only
    pairs with a level-set body use them: with exact spheres alone, pass 0 (for 35,000 pairs
    of 10,000 spheres the caches are 12.6 MB, 0.46 ms to fill at every rebuild)."""
    return (np.full((pair_count, 12), np.nan), np.zeros((pair_count, narrowphase.CACHE_NODES), dtype=np.int16),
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
    """Contact slots of a rebuilt pair list, carried over from the old one (old_row:
    ``matching_rows``); rows past a slot count are zero."""
    count = np.empty(old_row.shape[0], dtype=np.int64)
    geometry = np.empty((old_row.shape[0], MAX_PATCHES, forces.GEOMETRY))
    spring = np.empty((old_row.shape[0], MAX_PATCHES, 3))
    for b in prange(old_row.shape[0]):
        a = old_row[b]
        kept = old_count[a] if a >= 0 else 0
        for c in range(kept):
            for e in range(forces.GEOMETRY):
                geometry[b, c, e] = old_geometry[a, c, e]
            for e in range(3):
                spring[b, c, e] = old_spring[a, c, e]
        count[b] = kept
        for c in range(kept, MAX_PATCHES):
            for e in range(forces.GEOMETRY):
                geometry[b, c, e] = 0.0
            for e in range(3):
                spring[b, c, e] = 0.0
    return count, geometry, spring


@parallel_kernel
def remap_bin_cache(old_row, old_pose, old_nodes, old_count):
    """The node caches of a rebuilt pair list: a pair of the old list keeps its own (a cache
    holds for its pair's relative pose, whichever list the pair is in), a new pair starts empty.
    Emptied caches would be chosen again for every pair in reach at every rebuild (13 in the
    bench bed's 1000 steps): most choices would then be forced by rebuilds. Called only with a
    level-set body: exact spheres keep the empty caches of ``empty_bin_cache(0)``."""
    rows = old_row.shape[0]
    pose = np.empty((rows, 12))
    nodes = np.empty((rows, narrowphase.CACHE_NODES), dtype=np.int16)
    count = np.zeros(rows, dtype=np.int64)
    for b in prange(rows):
        a = old_row[b]
        if a < 0:
            for e in range(12):
                pose[b, e] = np.nan
            continue
        for e in range(12):
            pose[b, e] = old_pose[a, e]
        count[b] = old_count[a]
        for c in range(max(old_count[a], 0)):
            nodes[b, c] = old_nodes[a, c]
    return pose, nodes, count


@kernel
def _pair_contact(k, tid, pairs, x, v, q, omega, template, mass, inertia, radius, bound,
                  t_sphere, t_radius, t_grid_offset, t_dims, t_origin, t_spacing, grid_values,
                  t_node_offset, nodes, node_normals, t_link, t_bins, bin_axis, bin_angle, bin_nodes,
                  bin_centre, bin_radius, t_lipschitz, material, dt,
                  p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes, p_cache_count,
                  s_index, s_depth, s_normal, s_point, s_parent, s_label, s_patch, s_deepest, s_fit,
                  c_delta, c_normal, c_point, c_force, c_torque, old_anchor, old_spring, used, accumulate,
                  pair_force, pair_torque):
    """Pair k with at least one level-set body: narrow phase and response. Returns
    (deepest overlap, overflow)."""
    i = pairs[k, 0]
    j = pairs[k, 1]
    # node holder n, grid holder g (see narrowphase's docstring)
    if t_sphere[template[j]] or (not t_sphere[template[i]] and bound[i] <= bound[j]):
        n, g = i, j
    else:
        n, g = j, i
    tn = template[n]
    tg = template[g]
    r_star = forces.harmonic(radius[n], radius[g])
    count, overflow = narrowphase.levelset_pair_cached(
        nodes, node_normals, t_bins[tn], t_bins[tn + 1], bin_axis, bin_angle, bin_nodes, bin_centre, bin_radius,
        t_link[tn], x[n], q[n], bound[n], CACHE_MARGIN * radius[n], material[forces.E_STAR], r_star,
        t_sphere[tg], t_radius[tg], t_lipschitz[tg], grid_values, t_grid_offset[tg],
        t_dims[tg, 0], t_dims[tg, 1], t_dims[tg, 2], t_origin[tg], t_spacing[tg],
        bound[g], x[g], q[g], p_cache_pose[k], p_cache_nodes[k], p_cache_count[k:k + 1],
        s_index[tid], s_depth[tid], s_normal[tid], s_point[tid], s_parent[tid],
        s_label[tid], s_patch[tid], s_deepest[tid], s_fit[tid], c_delta[tid], c_normal[tid], c_point[tid],
        c_force[tid], c_torque[tid])
    if count == 0 and p_count[k] == 0:  # nothing now or before: force and torques are zero already
        return 0.0, overflow
    deepest = _respond_pair(k, tid, n, g, i, count, r_star, x, v, q, omega, mass, inertia, radius, material, dt,
                            p_count, p_geometry, p_spring, c_delta, c_normal, c_point, c_force, c_torque,
                            old_anchor, old_spring, used, accumulate, pair_force, pair_torque)
    return deepest, overflow


@inline_kernel
def _respond_pair(k, tid, n, g, i, count, r_star, x, v, q, omega, mass, inertia, radius, material, dt,
                  p_count, p_geometry, p_spring, c_delta, c_normal, c_point, c_force, c_torque,
                  old_anchor, old_spring, used, accumulate, pair_force, pair_torque):
    """The law on pair k's ``count`` new contacts (node holder n, grid holder g, first member i):
    slots, history and the pair's force and torques. Returns the deepest overlap."""
    acc = accumulate[tid]
    for r in range(3):
        for e in range(3):
            acc[r, e] = 0.0
    m_star = forces.harmonic(mass[n], mass[g])
    spin = forces.harmonic(forces.least_moment(inertia, n), forces.least_moment(inertia, g))
    match = 0.5 * min(radius[n], radius[g])
    deepest = forces.respond(count, c_delta[tid], c_normal[tid], c_point[tid], c_force[tid], c_torque[tid],
                             x[n], v[n], omega[n], radius[n], x[g], v[g], omega[g], radius[g], False,
                             q[g], p_count[k], p_geometry[k], p_spring[k],
                             old_anchor[tid], old_spring[tid], used[tid], match,
                             r_star, m_star, spin, material, dt, acc)
    p_count[k] = count
    holder = 0.0 if n == i else 1.0
    for c in range(count):
        p_geometry[k, c, 8] = holder
    sign = 1.0 if n == i else -1.0
    for e in range(3):
        pair_force[k, e] = sign * acc[0, e]
        pair_torque[k, 0, e] = acc[1, e] if n == i else acc[2, e]
        pair_torque[k, 1, e] = acc[2, e] if n == i else acc[1, e]
    return deepest


@inline_kernel
def _pairs_apart(k, pairs, x, bound):
    """Pair k's bounding spheres are apart: no contact, and no call (a call of _pair_contact,
    with its ~60 array arguments, costs ~250 ns before any work)."""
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
    test that wallkernels.wall_contacts starts with, made before the call (no views: each
    would count a reference in the parallel region)."""
    centre, _, _, _ = wallkernels.wall_row_phi(walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3], walls[w, 4],
                                               walls[w, 5], walls[w, 6], walls[w, 7], x[p, 0], x[p, 1], x[p, 2])
    if is_sphere:
        return centre >= bound[p]
    return centre >= bound[p] + narrowphase.fit_band(link, radius[p], np.inf)


@kernel
def _wall_force(p, w, tid, omega_drum, x, v, q, omega, template, mass, inertia, radius, bound,
                t_sphere, nodes, node_normals, t_link, t_bins, bin_nodes, bin_centre, bin_radius, material, walls, dt,
                w_count, w_geometry, w_spring, w_cache_pose, w_cache_nodes, w_cache_count,
                s_index, s_depth, s_normal, s_point, s_parent, s_label, s_patch, s_deepest, s_fit,
                c_delta, c_normal, c_point, c_force, c_torque, old_anchor, old_spring, used, accumulate,
                wall_omega):
    """Contacts of particle p (a level-set body) with wall w, their force and torque on p in
    accumulate[tid][0:2] (zeroed first). Returns the overflow count."""
    tp = template[p]
    count, overflow = wallkernels.wall_contacts_cached(
        walls[w], t_sphere[tp], radius[p], bound[p], x[p], q[p], nodes, node_normals, t_bins[tp], t_bins[tp + 1],
        bin_nodes, bin_centre, bin_radius, t_link[tp], material[forces.E_STAR], CACHE_MARGIN * radius[p],
        w_cache_pose[p, w], w_cache_nodes[p, w], w_cache_count[p, w:w + 1], s_index[tid], s_depth[tid],
        s_normal[tid], s_point[tid], s_parent[tid], s_label[tid], s_patch[tid], s_deepest[tid], s_fit[tid],
        c_delta[tid], c_normal[tid], c_point[tid], c_force[tid], c_torque[tid])
    _respond_wall(p, w, tid, count, omega_drum, x, v, q, omega, mass, inertia, radius, material, walls, dt,
                  w_count, w_geometry, w_spring, c_delta, c_normal, c_point, c_force, c_torque, old_anchor,
                  old_spring, used, accumulate, wall_omega)
    return overflow


@inline_kernel
def _respond_wall(p, w, tid, count, omega_drum, x, v, q, omega, mass, inertia, radius, material, walls, dt,
                  w_count, w_geometry, w_spring, c_delta, c_normal, c_point, c_force, c_torque, old_anchor,
                  old_spring, used, accumulate, wall_omega):
    """The law on particle p's ``count`` new contacts with wall w: force and torque on p in
    accumulate[tid][0:2] (zeroed first), slots and history."""
    acc = accumulate[tid]
    for r in range(3):
        for e in range(3):
            acc[r, e] = 0.0
    if count == 0 and w_count[p, w] == 0:
        return
    w_axis = wall_omega[tid]
    w_axis[0] = 0.0
    w_axis[1] = 0.0
    w_axis[2] = omega_drum if wallkernels.wall_turns(walls[w]) else 0.0
    forces.respond(count, c_delta[tid], c_normal[tid], c_point[tid], c_force[tid], c_torque[tid],
                   x[p], v[p], omega[p], radius[p], x[p], v[p], w_axis, np.inf, True,
                   q[p], w_count[p, w], w_geometry[p, w], w_spring[p, w],
                   old_anchor[tid], old_spring[tid], used[tid], 0.5 * radius[p],
                   radius[p], mass[p], forces.least_moment(inertia, p), material, dt, acc)
    w_count[p, w] = count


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
def lane_splits(lanes, x, template, t_sphere, radius, bound, t_link, walls, pairs, p_count, inc_offset, w_count):
    """(pair bounds, particle bounds), each (lanes + 1,): stage 5's blocks (lane_split), cut at
    the start of a call and at every rebuild of the pair list. The estimate is serial (~10 us for
    1000 spheres), hence not every step; a stale one only balances worse."""
    cost = np.empty(pairs.shape[0])
    pair_costs(pairs, x, bound, template, t_sphere, p_count, cost)
    pair_bounds = np.empty(lanes + 1, dtype=np.int64)
    lane_split(cost, pair_bounds)
    cost = np.empty(x.shape[0])
    particle_costs(x, template, t_sphere, radius, bound, t_link, walls, inc_offset, w_count, cost)
    particle_bounds = np.empty(lanes + 1, dtype=np.int64)
    lane_split(cost, particle_bounds)
    return pair_bounds, particle_bounds


@parallel_kernel
def evaluate_forces(dt, gravity, omega_drum, x, v, q, omega, F, T, template, mass, inertia, radius, bound,
                    t_sphere, t_radius, t_grid_offset, t_dims, t_origin, t_spacing, grid_values,
                    t_node_offset, nodes, node_normals, t_link, t_bins, bin_axis, bin_angle, bin_nodes,
                    bin_centre, bin_radius, t_lipschitz, material, walls,
                    pairs, p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes, p_cache_count,
                    inc_offset, inc_index, inc_side, w_count, w_geometry, w_spring, w_cache_pose, w_cache_nodes,
                    w_cache_count, scratch, pair_force, pair_torque, pair_bounds, particle_bounds,
                    L, reference, moved, kick, chain):
    """Stage 5 of the loop: all contact forces and torques for the current positions; with
    ``kick``, also stage 6, and with ``chain`` stages 1-2 of the next step.

    Each particle's stage 6 (and 1-2) needs only its own new force and torque, so it is done
    right after them, in the same pass over the particles: two parallel regions a step instead of
    four (a region costs ~5 us to start on 2 threads here, 1000 spheres ~0.24 ms a step), and the
    same arithmetic. kick: 0.0, forces alone; else the half step (s). chain: after the half kick,
    the next step's half kick, drift and angular velocity, and in moved (lanes,) each lane's
    largest squared displacement from reference (what cells.max_displacement_squared finds).

    Returns the number of penetrating nodes that did not fit the scratch space
    (should stay 0; a warning sign of huge overlaps).
    """
    (s_index, s_depth, s_normal, s_point, s_parent, s_label, s_patch, s_deepest, s_fit, c_delta, c_normal, c_point,
     c_force, c_torque, old_anchor, old_spring, used, accumulate, wall_omega) = scratch
    overflow = 0
    # one lane per scratch block (a block per thread), each doing a contiguous block of pairs and
    # then of particles, cut by estimated cost (lane_splits)
    lanes = s_index.shape[0]
    for lane in prange(lanes):
        for k in range(pair_bounds[lane], pair_bounds[lane + 1]):
            if _pairs_apart(k, pairs, x, bound):
                _clear_pair(k, p_count, pair_force, pair_torque)
                continue
            if t_sphere[template[pairs[k, 0]]] and t_sphere[template[pairs[k, 1]]]:
                spheres.sphere_pair(k, pairs, x, v, q, omega, mass, inertia, radius, material, dt, p_count,
                                    p_geometry, p_spring, pair_force, pair_torque)
                continue
            tid = numba.get_thread_id()
            deepest, extra = _pair_contact(
                k, tid, pairs, x, v, q, omega, template, mass, inertia, radius, bound,
                t_sphere, t_radius, t_grid_offset, t_dims, t_origin, t_spacing, grid_values,
                t_node_offset, nodes, node_normals, t_link, t_bins, bin_axis, bin_angle, bin_nodes, bin_centre,
                bin_radius, t_lipschitz, material, dt, p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes,
                p_cache_count, s_index, s_depth, s_normal, s_point, s_parent, s_label, s_patch, s_deepest, s_fit,
                c_delta, c_normal, c_point, c_force, c_torque, old_anchor, old_spring, used, accumulate, pair_force,
                pair_torque)
            overflow += extra
    for lane in prange(lanes):
        farthest = 0.0
        for p in range(particle_bounds[lane], particle_bounds[lane + 1]):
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
                    w0, w1, w2, m0, m1, m2 = spheres.sphere_wall(p, w, walls, omega_drum, x, v, q, omega, mass,
                                                                 inertia, radius, material, dt, w_count,
                                                                 w_geometry, w_spring)
                    f0 += w0
                    f1 += w1
                    f2 += w2
                    t0 += m0
                    t1 += m1
                    t2 += m2
                    continue
                tid = numba.get_thread_id()
                overflow += _wall_force(
                    p, w, tid, omega_drum, x, v, q, omega, template, mass, inertia, radius, bound,
                    t_sphere, nodes, node_normals, t_link, t_bins, bin_nodes, bin_centre, bin_radius, material,
                    walls, dt, w_count, w_geometry, w_spring, w_cache_pose, w_cache_nodes, w_cache_count,
                    s_index, s_depth, s_normal, s_point, s_parent, s_label, s_patch, s_deepest, s_fit,
                    c_delta, c_normal, c_point, c_force, c_torque, old_anchor, old_spring, used, accumulate,
                    wall_omega)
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
                    _world_spin(p, q, L, inertia, omega)
                    d0 = x[p, 0] - reference[p, 0]
                    d1 = x[p, 1] - reference[p, 1]
                    d2 = x[p, 2] - reference[p, 2]
                    farthest = max(farthest, d0 * d0 + d1 * d1 + d2 * d2)
        moved[lane] = farthest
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
def _kick(dt, x, v, q, L, F, T, mass):
    for p in prange(x.shape[0]):
        _half_kick(p, 0.5 * dt, v, q, L, F, T, mass)


@parallel_kernel
def _drift(dt, x, v, q, L, inertia):
    for p in prange(x.shape[0]):
        _drift_one(p, dt, x, v, q, L, inertia)


@parallel_kernel
def _kick_drift(dt, x, v, q, L, F, T, mass, inertia, omega):
    """Stages 1-2 of the loop in one parallel region: _kick, _drift and update_angular_velocity
    one after the other, particle by particle (the same arithmetic), with two fewer regions to
    start each step (~3 us each on 2 threads here, 1-2 % of a 300-sphere step)."""
    for p in prange(x.shape[0]):
        _half_kick(p, 0.5 * dt, v, q, L, F, T, mass)
        _drift_one(p, dt, x, v, q, L, inertia)
        _world_spin(p, q, L, inertia, omega)


@allocating_kernel
def advance(n_steps, dt, skin, gravity, omega_drum, drum_angle,
            x, v, q, L, F, T, omega, template, mass, inertia, radius, bound,
            t_sphere, t_radius, t_grid_offset, t_dims, t_origin, t_spacing, grid_values,
            t_node_offset, nodes, node_normals, t_link, t_bins, bin_axis, bin_angle, bin_nodes,
            bin_centre, bin_radius, t_lipschitz, material, walls,
            pairs, p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes, p_cache_count,
            inc_offset, inc_index, inc_side, reference, w_count, w_geometry, w_spring, w_cache_pose, w_cache_nodes,
            w_cache_count, scratch, pair_force,
            pair_torque):
    """Advance the state by ``n_steps`` steps of ``dt`` (loop order in the module docstring).

    Arrays are updated in place where their size cannot change; the pair list
    and everything sized by it may be rebuilt, so they are returned:
    (drum_angle, pairs, p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes,
    p_cache_count, inc_offset, inc_index, inc_side, pair_force, pair_torque, rebuilds, overflow).
    A rebuilt pair list carries its pairs' contact slots and node caches over; the caches only
    speed up the narrow phase and never change its result.
    """
    rebuilds = 0
    overflow = 0
    limit = (0.5 * skin) ** 2
    any_levelset = False  # pairs of exact spheres never touch the node caches
    for t in range(t_sphere.shape[0]):
        if not t_sphere[t]:
            any_levelset = True
    lanes = scratch[0].shape[0]
    pair_bounds, particle_bounds = lane_splits(lanes, x, template, t_sphere, radius, bound, t_link, walls, pairs,
                                               p_count, inc_offset, w_count)
    moved = np.zeros(lanes)
    for step in range(n_steps):
        if step == 0:  # later steps' stages 1-2 end the step before (evaluate_forces' chain)
            _kick_drift(dt, x, v, q, L, F, T, mass, inertia, omega)
            farthest = cells.max_displacement_squared(x, reference)
        else:
            farthest = moved.max()
        drum_angle += omega_drum * dt
        if farthest > limit:
            new_pairs = cells.build_pairs(x, bound + 0.5 * skin, scratch[0].shape[0])
            old_row = matching_rows(pairs, new_pairs, x.shape[0])
            p_count, p_geometry, p_spring = remap_slots(old_row, p_count, p_geometry, p_spring)
            if any_levelset:
                p_cache_pose, p_cache_nodes, p_cache_count = remap_bin_cache(old_row, p_cache_pose, p_cache_nodes,
                                                                             p_cache_count)
            pairs = new_pairs
            inc_offset, inc_index, inc_side = cells.pair_incidence(pairs, x.shape[0])
            pair_force = np.zeros((pairs.shape[0], 3))
            pair_torque = np.zeros((pairs.shape[0], 2, 3))
            reference[:, :] = x
            rebuilds += 1
            pair_bounds, particle_bounds = lane_splits(lanes, x, template, t_sphere, radius, bound, t_link, walls,
                                                       pairs, p_count, inc_offset, w_count)
        overflow += evaluate_forces(
            dt, gravity, omega_drum, x, v, q, omega, F, T, template, mass, inertia, radius, bound,
            t_sphere, t_radius, t_grid_offset, t_dims, t_origin, t_spacing, grid_values,
            t_node_offset, nodes, node_normals, t_link, t_bins, bin_axis, bin_angle, bin_nodes,
            bin_centre, bin_radius, t_lipschitz, material, walls,
            pairs, p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes, p_cache_count,
            inc_offset, inc_index, inc_side, w_count, w_geometry, w_spring, w_cache_pose, w_cache_nodes,
            w_cache_count, scratch, pair_force, pair_torque, pair_bounds, particle_bounds,
            L, reference, moved, 0.5 * dt, step + 1 < n_steps)
    return (drum_angle, pairs, p_count, p_geometry, p_spring, p_cache_pose, p_cache_nodes, p_cache_count,
            inc_offset, inc_index, inc_side, pair_force, pair_torque, rebuilds, overflow)
