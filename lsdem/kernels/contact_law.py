"""The contact laws a case can choose, behind one normal and one tangential call.

Every contact kernel (forces.respond for level-set contacts, spheres._law for exact spheres)
asks this module for the law's forces; the law is a column of the material vector, read per
contact (a branch the processor predicts, since one run has one law). A law is a module of
scalar kernels (laws: Table 1's Hertz-Mindlin, the default; linear_law: the linear
spring-dashpot with Coulomb friction) plus its branch here and its Python side in
lsdem.laws (parameters, case keys, the material vector). The narrow phase, the loop and the
checkpoints do not know which law runs: the narrow phase hands over the contact's geometry
(equivalent overlap, normal, point, and Hertz's elastic force vector at that overlap, whose
direction and torque arm every law keeps), and the spring slots hold a displacement in m
under every law.

Material vector (M,): Table 1's columns first (E_STAR .. DAMP_T; the friction and rolling
friction columns serve every law), then the law and the linear law's parameters.
"""

from . import laws, linear_law
from ._jit import inline_kernel

E_STAR, POISSON, FRICTION, ROLLING, DAMP_N, DAMP_T = 0, 1, 2, 3, 4, 5
"""Table 1's columns: E* (Pa; also the narrow phase's Hertz scale under any law), nu, mu_s, mu_r, C_n, C_t."""
HERTZ_MINDLIN = 0.0
LINEAR = 1.0
LAW = 6
"""Column of the law's code (HERTZ_MINDLIN or LINEAR)."""
NORMAL_STIFFNESS, SHEAR_STIFFNESS = 7, 8
"""k_n, k_s (N/m) given directly; NORMAL_STIFFNESS 0 means derived per contact from E and the radii."""
YOUNGS_MODULUS, STIFFNESS_RATIO = 9, 10
"""E (Pa) and k_s / k_n of the derived stiffness (linear_law.stiffness)."""
DAMPING_RATIO, DAMPING_RATIO_TANGENTIAL = 11, 12
"""zeta and zeta_t of the linear law (1 is critical)."""
MATERIAL_COLUMNS = 13


@inline_kernel
def _linear_stiffness(radii, material):
    """(k_n, k_s) (N/m) of a linear-law contact between bodies of radii (r_n, r_g) (m; a wall inf)."""
    if material[NORMAL_STIFFNESS] > 0.0:
        return material[NORMAL_STIFFNESS], material[SHEAR_STIFFNESS]
    return linear_law.stiffness(material[YOUNGS_MODULUS], material[STIFFNESS_RATIO], radii[0], radii[1])


@inline_kernel
def normal_force(delta, v_n, radii, r_star, m_star, material):
    """The law's normal force at overlap delta (m) and normal velocity v_n (m/s, > 0 separating).

    radii (r_n, r_g) (m; a wall inf), r_star R* (m), m_star m* (kg), material (M,).
    Returns (elastic, total, scale): the elastic and total normal force (N) and the factor that
    turns the narrow phase's elastic force vector (Hertz's magnitude at delta) into the law's
    total normal force.
    """
    if material[LAW] == LINEAR:
        k_n, _ = _linear_stiffness(radii, material)
        elastic, total = linear_law.normal_force(delta, v_n, k_n, m_star, material[DAMPING_RATIO])
        geometric = laws.hertz_elastic(delta, material[E_STAR], r_star) if delta > 0.0 else 0.0
        return elastic, total, total / geometric if geometric > 0.0 else 0.0
    elastic, total = laws.normal_force(delta, v_n, material[E_STAR], r_star, m_star, material[DAMP_N])
    return elastic, total, total / elastic if elastic > 0.0 else 0.0


@inline_kernel
def tangential_force(elastic_normal, delta, spring, velocity, normal, dt, radii, m_star, material):
    """The law's tangential force and spring: (force, spring', sliding), force and spring' 3-tuples.

    elastic_normal (N) from normal_force; delta (m); spring (m), velocity (m/s) and the unit
    normal as 3-tuples; dt (s); radii (r_n, r_g) (m); m_star (kg); material (M,).
    """
    if material[LAW] == LINEAR:
        _, k_s = _linear_stiffness(radii, material)
        return linear_law.tangential_force(elastic_normal, spring, velocity, normal, dt, k_s, m_star,
                                           material[FRICTION], material[DAMPING_RATIO_TANGENTIAL])
    return laws.tangential_force(elastic_normal, delta, spring, velocity, normal, dt, material[POISSON], m_star,
                                 material[FRICTION], material[DAMP_T])
