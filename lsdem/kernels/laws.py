"""The contact law of Table 1 (Hertz-Mindlin with damping, Coulomb limit, rolling
friction) as scalar functions, testable with plain floats.

Conventions: the normal n points from the grid-holding body (or wall) towards
the node-holding body; delta > 0 is the overlap; v_n = (v_rel . n) is the
normal relative velocity of the node-holder, positive when separating.
E* = E / (2 (1 - nu^2)), R* and m* as in DESIGN.md §4 (a wall has infinite
radius and mass, so R* = R_i and m* = m_i).

The normal force is clipped at zero: a damped contact never pulls (as YADE
does; LIGGGHTS' default ``limitForce off`` lets it turn slightly attractive,
see ENGINES.md). For the paper's C_n = 0.3 the clipped law gives a restitution
of 0.4231 (the Table 1 ODE, tests/lsdem/test_impact.py) instead of 0.3352 unclipped.
"""

import numpy as np

from ._jit import inline_kernel, kernel


@inline_kernel
def hertz_elastic(delta, e_star, r_star):
    """Table 1's elastic normal force 4/3 E* sqrt(R*) delta^1.5 (N) at overlap delta > 0 (m);
    also the analytic sphere contacts' (narrowphase.hertz_point_contact)."""
    return 4.0 / 3.0 * e_star * np.sqrt(r_star) * (delta * np.sqrt(delta))  # not ** 1.5: libm's pow


@inline_kernel
def normal_force(delta, v_n, e_star, r_star, m_star, damping_normal):
    """Table 1 normal force (N).

    Returns (elastic, total): elastic = 4/3 E* sqrt(R*) delta^1.5;
    total = elastic - C_n sqrt(8 m* E* sqrt(R* delta)) v_n, clipped at 0.
    """
    if delta <= 0.0:
        return 0.0, 0.0
    elastic = hertz_elastic(delta, e_star, r_star)
    damping = damping_normal * np.sqrt(8.0 * m_star * e_star * np.sqrt(r_star * delta))
    total = elastic - damping * v_n
    if total < 0.0:
        total = 0.0
    return elastic, total


@inline_kernel
def carried_spring(spring, velocity, normal, dt):
    """A contact's tangential spring carried over one step, and the tangential velocity.

    spring (m), velocity (m/s, the node-holder's relative velocity at the contact) and the
    unit normal are 3-tuples. The old spring is turned onto the current tangent plane keeping
    its length (the normal turns with the bodies; the stored elastic energy should not change
    with it), then grows by v_t dt. Returns (v_t, spring'), each a 3-tuple. Every law's
    tangential force starts from it.
    """
    s0, s1, s2 = spring
    v0, v1, v2 = velocity
    n0, n1, n2 = normal
    vn = v0 * n0 + v1 * n1 + v2 * n2
    t0 = v0 - vn * n0
    t1 = v1 - vn * n1
    t2 = v2 - vn * n2
    old = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    sn = s0 * n0 + s1 * n1 + s2 * n2
    s0 -= sn * n0
    s1 -= sn * n1
    s2 -= sn * n2
    projected = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if projected > 0.0:
        scale = old / projected
        s0 *= scale
        s1 *= scale
        s2 *= scale
    s0 += t0 * dt
    s1 += t1 * dt
    s2 += t2 * dt
    return (t0, t1, t2), (s0, s1, s2)


@inline_kernel
def tangential_force(elastic_normal, delta, spring, velocity, normal, dt, poisson_ratio, m_star, friction,
                     damping_tangential):
    """Table 1 tangential force with its spring history.

    elastic_normal : F_n^e (N); delta : overlap (m);
    spring = (s0, s1, s2) : tangential spring (displacement, m) from the last step;
    velocity = (v0, v1, v2) : relative velocity of the node-holder at the contact (m/s);
    normal = (n0, n1, n2) : unit normal.
    Returns (force, spring', sliding), force and spring' 3-tuples: the force on the
    node-holder and the updated spring. The old spring is first turned onto the current
    tangent plane keeping its length, then grows by v_t dt; beyond
    delta_t,max = mu_s (2 - nu) / (2 (1 - nu)) delta the contact slides with
    |F_t| = mu_s F_n^e and the spring is held at delta_t,max.
    """
    (t0, t1, t2), (s0, s1, s2) = carried_spring(spring, velocity, normal, dt)
    if elastic_normal <= 0.0 or friction <= 0.0 or delta <= 0.0:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False
    limit = friction * (2.0 - poisson_ratio) / (2.0 * (1.0 - poisson_ratio)) * delta
    magnitude = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    coulomb = friction * elastic_normal
    if magnitude <= 0.0:
        return (0.0, 0.0, 0.0), (s0, s1, s2), False
    u0 = s0 / magnitude
    u1 = s1 / magnitude
    u2 = s2 / magnitude
    if magnitude >= limit:
        return (-coulomb * u0, -coulomb * u1, -coulomb * u2), (limit * u0, limit * u1, limit * u2), True
    xi = 1.0 - magnitude / limit
    elastic = coulomb * (1.0 - xi * np.sqrt(xi))
    damping = damping_tangential * np.sqrt(6.0 * m_star * coulomb * np.sqrt(xi) / limit)
    force = (-elastic * u0 - damping * t0, -elastic * u1 - damping * t1, -elastic * u2 - damping * t2)
    return capped_at_coulomb(force, (s0, s1, s2), coulomb)


@inline_kernel
def capped_at_coulomb(force, spring, coulomb):
    """A sticking contact's tangential force (3-tuple, N) scaled back to the Coulomb limit
    ``coulomb`` (N) when the dashpot takes it beyond, the spring (3-tuple, m) kept: (force,
    spring, sliding), as every law's tangential force returns it."""
    f0, f1, f2 = force
    total = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if total > coulomb:
        f0 *= coulomb / total
        f1 *= coulomb / total
        f2 *= coulomb / total
        return (f0, f1, f2), spring, True
    return (f0, f1, f2), spring, False


@inline_kernel
def rolling_torque_magnitude(rolling_friction, radius, normal, relative_spin, spin_inertia, dt):
    """|M_r| = mu_r R_i |F_n| (Table 1 with DESIGN.md's mu_r), against the relative spin.

    Capped so that one step cannot reverse the relative spin
    (|M| <= I |omega_rel| / dt): a constant-magnitude torque would otherwise
    make a body at rest rock with a random sign every step.
    """
    magnitude = rolling_friction * radius * abs(normal)
    cap = spin_inertia * relative_spin / dt
    return magnitude if magnitude < cap else cap


@kernel
def effective(a, b):
    """Harmonic combination a b / (a + b) for R* and m*; a wall passes b = inf."""
    if np.isinf(b):
        return a
    if np.isinf(a):
        return b
    return a * b / (a + b)
