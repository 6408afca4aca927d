"""The sphere fast path: contacts of exact spheres with each other and with walls, in scalars.

The analytic contact (the point midway in the overlap, the Hertz force of Table 1 on the line of
centres or along the wall normal) and forces.respond's law with at most one old and one new slot,
with the same arithmetic (tests/lsdem/test_spheres.py: the same bits), but read straight from the
state arrays: no scratch rows, so these functions are inlined in the force pass's lanes
(step._pair_lane, step._particle_lane, compiled without NRT: a view there counts no reference)
instead of being called: a call would pass ~25 arrays field by field and the law would read its
contact back from scratch, costing about as much again as the contact's own arithmetic
(bench/RESULTS.md).

A sphere pair or sphere-wall contact has at most one slot; its history is matched by anchor
like every contact (forces' module docstring), so both paths keep the same physics.
"""

import numpy as np

from . import contact_law, laws, quaternion, walls as wallkernels
from ._jit import inline_kernel
from .contacts import ANCHOR, HOLDER, NORMAL, NORMAL_FORCE, OVERLAP, anchor_gap2
from .forces import E_STAR, ROLLING, cross, harmonic, least_moment


@inline_kernel
def _matches(old_count, a0, a1, a2, geometry, match):
    """The old slot (if any) of ``geometry`` (GEOMETRY,) is anchored within ``match`` (m) of the new
    anchor (a0, a1, a2): forces.respond's matching (contacts.anchor_gap2) for one slot."""
    return old_count > 0 and anchor_gap2(a0, a1, a2, geometry[ANCHOR], geometry[ANCHOR + 1],
                                         geometry[ANCHOR + 2]) < match * match


@inline_kernel
def _elastic_at(delta, e_star, r_star, n0, n1, n2, p0, p1, p2, x0, x1, x2):
    """Table 1's elastic force along (n0, n1, n2) at the point p, and its lever arm and torque about
    the centre x: (force (3), arm (3), torque (3)), as narrowphase.hertz_point_contact computes them."""
    hertz = laws.hertz_elastic(delta, e_star, r_star)
    c0 = hertz * n0
    c1 = hertz * n1
    c2 = hertz * n2
    r0 = p0 - x0
    r1 = p1 - x1
    r2 = p2 - x2
    return (c0, c1, c2), (r0, r1, r2), (r1 * c2 - r2 * c1, r2 * c0 - r0 * c2, r0 * c1 - r1 * c0)


@inline_kernel
def _law(delta, normal, velocity, spring, radii, r_star, m_star, material, dt):
    """The case's law (contact_law) at one point (unit normal, relative velocity and old spring:
    3-tuples; radii (r_n, r_g), a wall's inf): (F_n, scale of the elastic force, tangential
    force, spring), the last two 3-tuples."""
    n0, n1, n2 = normal
    vr0, vr1, vr2 = velocity
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    elastic, fn, scale = contact_law.normal_force(delta, vn, radii, r_star, m_star, material)
    tangential, spring, sliding = contact_law.tangential_force(elastic, delta, spring, velocity, normal, dt, radii,
                                                              m_star, material)
    return fn, scale, tangential, spring


@inline_kernel
def _write_slot(slot, delta, fn, n0, n1, n2, a0, a1, a2):
    """A slot's (GEOMETRY,) overlap, normal force, normal and anchor."""
    slot[OVERLAP] = delta
    slot[NORMAL_FORCE] = fn
    slot[NORMAL] = n0
    slot[NORMAL + 1] = n1
    slot[NORMAL + 2] = n2
    slot[ANCHOR] = a0
    slot[ANCHOR + 1] = a1
    slot[ANCHOR + 2] = a2


@inline_kernel
def sphere_pair(k, world, bodies, particles, contacts):
    """Pair k of two exact spheres: contact, law and history; writes pair k's slot, force on its
    first member i and torques on i and j (step's pair results) into ``contacts``
    (bundles.PairContacts). Node holder i, grid holder j."""
    x, v, q, omega = bodies.x, bodies.v, bodies.q, bodies.omega
    mass, inertia, radius = particles.mass, particles.inertia, particles.radius
    material, dt = world.material, world.dt
    pairs, p_count, p_geometry, p_spring = contacts.pairs, contacts.count, contacts.geometry, contacts.spring
    pair_force, pair_torque = contacts.force, contacts.torque
    i = pairs[k, 0]
    j = pairs[k, 1]
    r_n = radius[i]
    r_g = radius[j]
    d0 = x[i, 0] - x[j, 0]
    d1 = x[i, 1] - x[j, 1]
    d2 = x[i, 2] - x[j, 2]
    dist = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    delta = r_n + r_g - dist
    touching = delta > 0.0 and dist != 0.0
    old_count = p_count[k]
    if not touching:
        if old_count != 0:
            p_count[k] = 0
            for e in range(3):
                pair_force[k, e] = 0.0
                pair_torque[k, 0, e] = 0.0
                pair_torque[k, 1, e] = 0.0
        return
    r_star = harmonic(r_n, r_g)
    m_star = harmonic(mass[i], mass[j])
    spin_inertia = harmonic(least_moment(inertia, i), least_moment(inertia, j))
    n0 = d0 / dist
    n1 = d1 / dist
    n2 = d2 / dist
    reach = r_g - 0.5 * delta
    p0 = x[j, 0] + reach * n0
    p1 = x[j, 1] + reach * n1
    p2 = x[j, 2] + reach * n2
    (c0, c1, c2), (rn0, rn1, rn2), (ct0, ct1, ct2) = _elastic_at(delta, material[E_STAR], r_star, n0, n1, n2,
                                                                 p0, p1, p2, x[i, 0], x[i, 1], x[i, 2])
    rg0 = p0 - x[j, 0]
    rg1 = p1 - x[j, 1]
    rg2 = p2 - x[j, 2]
    a0, a1, a2 = quaternion.rotate_components(q[j, 0], -q[j, 1], -q[j, 2], -q[j, 3], rg0, rg1, rg2)
    s0 = s1 = s2 = 0.0
    if _matches(old_count, a0, a1, a2, p_geometry[k, 0], 0.5 * min(r_n, r_g)):
        s0, s1, s2 = p_spring[k, 0, 0], p_spring[k, 0, 1], p_spring[k, 0, 2]
    u0, u1, u2 = cross(omega[i, 0], omega[i, 1], omega[i, 2], rn0, rn1, rn2)
    g0, g1, g2 = cross(omega[j, 0], omega[j, 1], omega[j, 2], rg0, rg1, rg2)
    g0 += v[j, 0]
    g1 += v[j, 1]
    g2 += v[j, 2]
    vr0 = v[i, 0] + u0 - g0
    vr1 = v[i, 1] + u1 - g1
    vr2 = v[i, 2] + u2 - g2
    fn, scale, (f0, f1, f2), (s0, s1, s2) = _law(delta, (n0, n1, n2), (vr0, vr1, vr2), (s0, s1, s2), (r_n, r_g),
                                                 r_star, m_star, material, dt)
    e0, e1, e2 = scale * c0, scale * c1, scale * c2
    q0, q1, q2 = scale * ct0, scale * ct1, scale * ct2
    # the sums start at zero as forces.respond's accumulator does (0.0 + -0.0 is +0.0)
    force0 = 0.0 + (e0 + f0)
    force1 = 0.0 + (e1 + f1)
    force2 = 0.0 + (e2 + f2)
    t0, t1, t2 = cross(rn0, rn1, rn2, f0, f1, f2)
    on_i0 = 0.0 + (q0 + t0)
    on_i1 = 0.0 + (q1 + t1)
    on_i2 = 0.0 + (q2 + t2)
    u0, u1, u2 = cross(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], e0, e1, e2)
    t0, t1, t2 = cross(rg0, rg1, rg2, -f0, -f1, -f2)
    on_j0 = 0.0 + (t0 - q0 - u0)
    on_j1 = 0.0 + (t1 - q1 - u1)
    on_j2 = 0.0 + (t2 - q2 - u2)
    o0 = omega[i, 0] - omega[j, 0]
    o1 = omega[i, 1] - omega[j, 1]
    o2 = omega[i, 2] - omega[j, 2]
    spin = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if spin > 0.0 and material[ROLLING] > 0.0:
        mn = laws.rolling_torque_magnitude(material[ROLLING], r_n, fn, spin, spin_inertia, dt) / spin
        on_i0 -= mn * o0
        on_i1 -= mn * o1
        on_i2 -= mn * o2
        mg = laws.rolling_torque_magnitude(material[ROLLING], r_g, fn, spin, spin_inertia, dt) / spin
        on_j0 += mg * o0
        on_j1 += mg * o1
        on_j2 += mg * o2
    _write_slot(p_geometry[k, 0], delta, fn, n0, n1, n2, a0, a1, a2)
    p_geometry[k, 0, HOLDER] = 0.0  # i holds the nodes
    p_spring[k, 0, 0] = s0
    p_spring[k, 0, 1] = s1
    p_spring[k, 0, 2] = s2
    p_count[k] = 1
    pair_force[k, 0] = force0
    pair_force[k, 1] = force1
    pair_force[k, 2] = force2
    pair_torque[k, 0, 0] = on_i0
    pair_torque[k, 0, 1] = on_i1
    pair_torque[k, 0, 2] = on_i2
    pair_torque[k, 1, 0] = on_j0
    pair_torque[k, 1, 1] = on_j1
    pair_torque[k, 1, 2] = on_j2


@inline_kernel
def sphere_wall(p, w, world, bodies, particles, contacts):
    """Exact sphere p against wall w: contact, law and history (slot (p, w) of ``contacts``,
    bundles.WallContacts). Returns the force and torque on p, two 3-tuples."""
    x, v, q, omega = bodies.x, bodies.v, bodies.q, bodies.omega
    mass, inertia, radius = particles.mass, particles.inertia, particles.radius
    walls, omega_drum, material, dt = world.walls, world.omega_drum, world.material, world.dt
    w_count, w_geometry, w_spring = contacts.count, contacts.geometry, contacts.spring
    centre, c0, c1, c2 = wallkernels.wall_row_phi(walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3], walls[w, 4],
                                                  walls[w, 5], walls[w, 6], walls[w, 7], x[p, 0], x[p, 1], x[p, 2])
    r = radius[p]
    delta = r - centre
    old_count = w_count[p, w]
    if delta <= 0.0:
        if old_count != 0:
            w_count[p, w] = 0
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    turning = int(walls[w, 0]) != wallkernels.STATIC_PLANE
    wz = omega_drum if turning else 0.0
    reach = r - 0.5 * delta
    p0 = x[p, 0] - reach * c0
    p1 = x[p, 1] - reach * c1
    p2 = x[p, 2] - reach * c2
    (e0, e1, e2), (rn0, rn1, rn2), (ct0, ct1, ct2) = _elastic_at(delta, material[E_STAR], r, c0, c1, c2,
                                                                 p0, p1, p2, x[p, 0], x[p, 1], x[p, 2])
    # the anchor in the particle's frame, about its own centre
    a0, a1, a2 = quaternion.rotate_components(q[p, 0], -q[p, 1], -q[p, 2], -q[p, 3], rn0, rn1, rn2)
    s0 = s1 = s2 = 0.0
    if _matches(old_count, a0, a1, a2, w_geometry[p, w, 0], 0.5 * r):
        s0, s1, s2 = w_spring[p, w, 0, 0], w_spring[p, w, 0, 1], w_spring[p, w, 0, 2]
    u0, u1, u2 = cross(omega[p, 0], omega[p, 1], omega[p, 2], rn0, rn1, rn2)
    g0, g1, g2 = cross(0.0, 0.0, wz, p0, p1, p2)
    vr0 = v[p, 0] + u0 - g0
    vr1 = v[p, 1] + u1 - g1
    vr2 = v[p, 2] + u2 - g2
    fn, scale, (f0, f1, f2), (s0, s1, s2) = _law(delta, (c0, c1, c2), (vr0, vr1, vr2), (s0, s1, s2), (r, np.inf),
                                                 r, mass[p], material, dt)
    force0 = 0.0 + (scale * e0 + f0)
    force1 = 0.0 + (scale * e1 + f1)
    force2 = 0.0 + (scale * e2 + f2)
    t0, t1, t2 = cross(rn0, rn1, rn2, f0, f1, f2)
    torque0 = 0.0 + (scale * ct0 + t0)
    torque1 = 0.0 + (scale * ct1 + t1)
    torque2 = 0.0 + (scale * ct2 + t2)
    o0 = omega[p, 0] - 0.0
    o1 = omega[p, 1] - 0.0
    o2 = omega[p, 2] - wz
    spin = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if spin > 0.0 and material[ROLLING] > 0.0:
        mn = laws.rolling_torque_magnitude(material[ROLLING], r, fn, spin, least_moment(inertia, p), dt) / spin
        torque0 -= mn * o0
        torque1 -= mn * o1
        torque2 -= mn * o2
    _write_slot(w_geometry[p, w, 0], delta, fn, c0, c1, c2, a0, a1, a2)
    w_spring[p, w, 0, 0] = s0
    w_spring[p, w, 0, 1] = s1
    w_spring[p, w, 0, 2] = s2
    w_count[p, w] = 1
    return (force0, force1, force2), (torque0, torque1, torque2)
