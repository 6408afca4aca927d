"""From detected contacts to forces: history matching and the case's contact law.

The slot layout (GEOMETRY columns: OVERLAP, NORMAL_FORCE, NORMAL, ANCHOR, HOLDER) and the
matching of a new contact to an old slot by its anchor are the contact store's
(``kernels.contacts``); ``respond`` applies them and the law (``kernels.contact_law``: Table 1's
Hertz-Mindlin or the linear law) to one pair's (or particle and wall's) new contacts.
"""

import numpy as np

from . import contact_law, laws, quaternion
from ._jit import inline_kernel, kernel
from .contact_law import DAMP_N, DAMP_T, E_STAR, FRICTION, POISSON, ROLLING  # noqa: F401  (the material vector's columns)
from .contacts import ANCHOR, GEOMETRY, NORMAL, NORMAL_FORCE, OVERLAP, SPRING, anchor_gap2  # noqa: F401


@inline_kernel
def harmonic(a, b):
    """a b / (a + b) of two finite values: R* and m* of a particle pair (laws.effective also
    takes a wall's inf)."""
    return a * b / (a + b)


@inline_kernel
def least_moment(inertia, p):
    """Particle p's smallest principal moment (kg m^2) of inertia (N, 3): the spin inertia of
    rolling friction. Written out: ndarray.min() allocates, which a ``kernel`` may not."""
    return min(inertia[p, 0], inertia[p, 1], inertia[p, 2])


@kernel
def cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@inline_kernel
def respond(count, found, body_n, body_g, g_is_wall, q_anchor, slots, old, pair, material, dt, out):
    """Forces of ``count`` new contacts on the node holder n (and the opposite on g).

    found = (c_delta, c_normal, c_point, c_force, c_torque): the equivalent overlap,
    normal, contact point, elastic force on n and its torque about x_n of each
    contact (narrowphase). The Table 1 damping and the clip at zero scale the
    elastic force and torque by one factor; friction and rolling act at the point.

    body_n = (x_n, v_n, w_n, radius_n), body_g = (x_g, v_g, w_g, radius_g): position, velocity,
    world angular velocity (3,) and radius of n and g; for a wall (g_is_wall) x_g is the
    particle's position again, v_g is unused and the wall velocity at a point p is w_g x p (a
    drum turning about the z axis through the origin). Anchors are kept in the frame of
    (x_g, q_anchor): the grid holder's for pairs, the particle's for walls.
    slots = (old_count, slot_geometry (MAX, GEOMETRY), slot_spring (MAX, 3)): the old slots on
    entry (old_count rows) and the new ones on exit (count rows); old = (old_anchor, old_spring
    (MAX, 3), used (MAX,)) scratch for the old slots; pair = (match_distance (m), r_star (m),
    m_star (kg), spin_inertia (kg m^2)).
    out (3, 3): the force on n, the torque on n and the torque on g are added to its rows.
    Returns the largest overlap of the new contacts.

    Inlined (a call of its ~20 arrays per contact would cost about as much as the law); numba
    inlines only calls of at most 30 arguments (CPython passes more as a tuple,
    CALL_FUNCTION_EX, "Calling a closure with *args").
    """
    c_delta, c_normal, c_point, c_force, c_torque = found
    x_n, v_n, w_n, radius_n = body_n
    x_g, v_g, w_g, radius_g = body_g
    old_count, slot_geometry, slot_spring = slots
    old_anchor, old_spring, used = old
    match_distance, r_star, m_star, spin_inertia = pair
    # copy the old slots aside: the new ones overwrite them
    for s in range(old_count):
        used[s] = False
        for e in range(3):
            old_anchor[s, e] = slot_geometry[s, ANCHOR + e]
        for e in range(SPRING):
            old_spring[s, e] = slot_spring[s, e]
    deepest = 0.0
    match2 = match_distance * match_distance
    for c in range(count):
        delta = c_delta[c]
        if delta > deepest:
            deepest = delta
        n0, n1, n2 = c_normal[c, 0], c_normal[c, 1], c_normal[c, 2]
        p0, p1, p2 = c_point[c, 0], c_point[c, 1], c_point[c, 2]
        a0, a1, a2 = quaternion.rotate_inverse(q_anchor, p0 - x_g[0], p1 - x_g[1], p2 - x_g[2])
        best = -1
        best_d = match2
        for s in range(old_count):
            if used[s]:
                continue
            d = anchor_gap2(a0, a1, a2, old_anchor[s, 0], old_anchor[s, 1], old_anchor[s, 2])
            if d < best_d:
                best_d = d
                best = s
        if best >= 0:
            used[best] = True
            s0, s1, s2 = old_spring[best, 0], old_spring[best, 1], old_spring[best, 2]
        else:
            s0 = s1 = s2 = 0.0
        # relative velocity of n with respect to g at the contact point
        rn0, rn1, rn2 = p0 - x_n[0], p1 - x_n[1], p2 - x_n[2]
        u0, u1, u2 = cross(w_n[0], w_n[1], w_n[2], rn0, rn1, rn2)
        if g_is_wall:
            rg0, rg1, rg2 = p0, p1, p2
            g0, g1, g2 = cross(w_g[0], w_g[1], w_g[2], p0, p1, p2)
        else:
            rg0, rg1, rg2 = p0 - x_g[0], p1 - x_g[1], p2 - x_g[2]
            g0, g1, g2 = cross(w_g[0], w_g[1], w_g[2], rg0, rg1, rg2)
            g0 += v_g[0]
            g1 += v_g[1]
            g2 += v_g[2]
        vr0 = v_n[0] + u0 - g0
        vr1 = v_n[1] + u1 - g1
        vr2 = v_n[2] + u2 - g2
        vn = vr0 * n0 + vr1 * n1 + vr2 * n2
        # c_force's magnitude is Hertz's elastic force at delta (the definition of the equivalent
        # overlap): scale turns it into the law's total normal force
        elastic, fn, scale = contact_law.normal_force(delta, vn, (radius_n, radius_g), r_star, m_star, material)
        e0, e1, e2 = scale * c_force[c, 0], scale * c_force[c, 1], scale * c_force[c, 2]
        q0, q1, q2 = scale * c_torque[c, 0], scale * c_torque[c, 1], scale * c_torque[c, 2]
        tangential, spring, sliding = contact_law.tangential_force(
            elastic, delta, (s0, s1, s2), (vr0, vr1, vr2), (n0, n1, n2), dt, (radius_n, radius_g), m_star, material)
        f0, f1, f2 = tangential
        s0, s1, s2 = spring
        out[0, 0] += e0 + f0
        out[0, 1] += e1 + f1
        out[0, 2] += e2 + f2
        t0, t1, t2 = cross(rn0, rn1, rn2, f0, f1, f2)
        out[1, 0] += q0 + t0
        out[1, 1] += q1 + t1
        out[1, 2] += q2 + t2
        if not g_is_wall:
            # the normal part's torque about x_g: -(T_n + (x_n - x_g) x F_e)
            u0, u1, u2 = cross(x_n[0] - x_g[0], x_n[1] - x_g[1], x_n[2] - x_g[2], e0, e1, e2)
            t0, t1, t2 = cross(rg0, rg1, rg2, -f0, -f1, -f2)
            out[2, 0] += t0 - q0 - u0
            out[2, 1] += t1 - q1 - u1
            out[2, 2] += t2 - q2 - u2
        # rolling friction against the relative spin
        o0 = w_n[0] - w_g[0]
        o1 = w_n[1] - w_g[1]
        o2 = w_n[2] - w_g[2]
        spin = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        if spin > 0.0 and material[ROLLING] > 0.0:
            mn = laws.rolling_torque_magnitude(material[ROLLING], radius_n, fn, spin, spin_inertia, dt) / spin
            out[1, 0] -= mn * o0
            out[1, 1] -= mn * o1
            out[1, 2] -= mn * o2
            if not g_is_wall:
                mg = laws.rolling_torque_magnitude(material[ROLLING], radius_g, fn, spin, spin_inertia, dt) / spin
                out[2, 0] += mg * o0
                out[2, 1] += mg * o1
                out[2, 2] += mg * o2
        slot_geometry[c, OVERLAP] = delta
        slot_geometry[c, NORMAL_FORCE] = fn
        slot_geometry[c, NORMAL] = n0
        slot_geometry[c, NORMAL + 1] = n1
        slot_geometry[c, NORMAL + 2] = n2
        slot_geometry[c, ANCHOR] = a0
        slot_geometry[c, ANCHOR + 1] = a1
        slot_geometry[c, ANCHOR + 2] = a2
        slot_spring[c, 0] = s0
        slot_spring[c, 1] = s1
        slot_spring[c, 2] = s2
    return deepest
