"""The linear spring-dashpot law with Coulomb friction as scalar functions, testable with plain floats.

This is the Cundall-Strack law of Kawamoto's LS-DEM and of YADE's
``Ip2_FrictMat_FrictMat_FrictPhys`` + ``Law2_ScGeom_FrictPhys_CundallStrack``, with a
viscous dashpot in each direction as in YADE's ``ViscElPhys`` (``Law2_ScGeom_ViscElPhys_Basic``):

* normal: F_n = k_n delta + c_n (-v_n), c_n = 2 zeta sqrt(k_n m*), clipped at zero;
* tangential: an incremental spring s (m) with F_t = -k_s s - c_t v_t, c_t = 2 zeta_t sqrt(k_s m*),
  capped by Coulomb at |F_t| <= mu F_n^e, F_n^e = k_n delta the elastic normal force.

Conventions are those of laws.py (the Table 1 law): the normal n points from the
grid-holding body (or wall) towards the node-holding body; delta > 0 is the overlap (m);
v_n = (v_rel . n) is the normal relative velocity of the node-holder (m/s), positive when
separating; forces are on the node-holder (N). zeta = 1 is critical damping of the
contact's oscillator of mass m* (kg).

Stiffness from the material (``stiffness``) follows YADE's ``Ip2_FrictMat_FrictMat_FrictPhys``
(pkg/dem/FrictPhys.cpp): each body contributes a contact-point stiffness 2 E_i R_i in series,
k_n = 2 E_a R_a E_b R_b / (E_a R_a + E_b R_b) (N/m), and the shear stiffness likewise from
E_i R_i V_i, where YADE's ``FrictMat.poisson`` V is not a Poisson ratio but the ratio
k_s / k_n. For one material that is k_n = 2 E R_a R_b / (R_a + R_b) and k_s = V k_n;
for equal spheres k_n = E R.

The radii are YADE's ``GenericSpheresContact.refR1/refR2`` (``ScGeom.radius1/radius2``),
which its geometry functors fill per contact type:

* ``Ig2_Sphere_Sphere_ScGeom``: the two sphere radii;
* ``Ig2_LevelSet_LevelSet_ScGeom`` (pkg/levelSet/LevelSetIg2.cpp, through
  ``ScGeom::doIg2Work``): the distance from each body's centre to the contact node
  (the deepest node of the smaller body), so a level-set sphere gets about its radius;
* ``Ig2_Wall_LevelSet_ScGeom`` and ``Ig2_Box_LevelSet_ScGeom``: the same length twice, the
  distance from the level-set body's centre to its deepest node;
* ``Ig2_Wall_Sphere_ScGeom`` and ``Ig2_Box_Sphere_ScGeom``: the sphere's radius twice
  (``Ig2_Facet_Sphere_ScGeom`` puts 2 R and R);

and YADE computes k_n once, when the interaction is created (``if (interaction->phys) return``).
So a wall's "radius" in YADE is the particle's own: k_n = E R at a wall of the same material.
lsdem does the same with its radii, which are the bodies' volume-equivalent radii (the
radii of R* and of the rolling torque): a pair gets k_n from (R_a, R_b), and a particle-wall
contact passes the wall's infinite radius, which ``stiffness`` replaces by the particle's,
giving k_n = E R_a. The stiffness is then constant per pair, where YADE's level-set contact
keeps the node distance of the step the interaction was made.
"""

import numpy as np

from ._jit import inline_kernel
from .laws import capped_at_coulomb, carried_spring


@inline_kernel
def stiffness(youngs_modulus, stiffness_ratio, r_a, r_b):
    """(k_n, k_s) (N/m) of a contact between two bodies of one material, as YADE derives them.

    youngs_modulus : E (Pa); stiffness_ratio : k_s / k_n (YADE's ``FrictMat.poisson``);
    r_a, r_b : the bodies' radii (m). k_n = 2 E R_a R_b / (R_a + R_b), which is YADE's
    2 E_a R_a E_b R_b / (E_a R_a + E_b R_b) for E_a = E_b, and k_s = stiffness_ratio k_n.
    A wall passes an infinite radius: YADE gives a wall contact the particle's radius on both
    sides, so the infinite radius becomes the other one and k_n = E R.
    """
    if np.isinf(r_b):
        r_b = r_a
    if np.isinf(r_a):
        r_a = r_b
    ka = youngs_modulus * r_a
    kb = youngs_modulus * r_b
    k_n = 2.0 * ka * kb / (ka + kb)
    # the shear stiffness is the same series sum of E_i R_i V_i, which for one V is V k_n
    sa = ka * stiffness_ratio
    sb = kb * stiffness_ratio
    k_s = 2.0 * sa * sb / (sa + sb) if sa + sb > 0.0 else 0.0
    return k_n, k_s


@inline_kernel
def normal_force(delta, v_n, k_n, m_star, damping_ratio):
    """Normal force (N) of the linear law at overlap delta (m) and normal velocity v_n (m/s).

    k_n : normal stiffness (N/m); m_star : m* (kg); damping_ratio : zeta (dimensionless,
    1 is critical). Returns (elastic, total): elastic = k_n delta;
    total = elastic - 2 zeta sqrt(k_n m*) v_n, clipped at 0 (a damped contact never pulls,
    as in laws.py and YADE's ViscElPhys). Both are 0 without overlap.
    """
    if delta <= 0.0:
        return 0.0, 0.0
    elastic = k_n * delta
    damping = 2.0 * damping_ratio * np.sqrt(k_n * m_star)
    total = elastic - damping * v_n
    if total < 0.0:
        total = 0.0
    return elastic, total


@inline_kernel
def tangential_force(elastic_normal, spring, velocity, normal, dt, k_s, m_star, friction, damping_ratio_t):
    """Tangential force of the linear law with its spring history.

    elastic_normal : F_n^e = k_n delta (N), the elastic part of the normal force: the
    Coulomb limit is mu F_n^e, as in laws.py and YADE's CundallStrack (whose normal force
    is elastic only);
    spring : tangential spring (displacement, m) from the last step, a 3-tuple;
    velocity : relative velocity of the node-holder at the contact (m/s), a 3-tuple;
    normal : unit normal, a 3-tuple; dt : time step (s); k_s : shear stiffness (N/m);
    m_star : m* (kg); friction : mu; damping_ratio_t : zeta_t (dimensionless).

    Returns (force, spring', sliding), force and spring' 3-tuples: the force on the node-holder (N) and
    the updated spring (m), carried over the step as every law does (laws.carried_spring:
    turned onto the tangent plane keeping its length, where YADE's small-angle rotation
    changes it slightly, then grown by v_t dt). With F_t = -k_s s - 2 zeta_t sqrt(k_s m*) v_t:

    * |k_s s| >= mu F_n^e: the contact slides; the spring is held at the cap,
      s = (mu F_n^e / k_s) s / |s|, and F_t = -mu F_n^e s / |s| (the dashpot is
      left out while sliding, as YADE's ViscElPhys does);
    * else, when the dashpot takes |F_t| beyond mu F_n^e, F_t is scaled back to the cap
      and the spring is kept (it is within the cap), reported as sliding;
    * else the contact sticks.

    Without a normal force (or without friction) the force and the spring are zero.
    """
    (t0, t1, t2), (s0, s1, s2) = carried_spring(spring, velocity, normal, dt)
    coulomb = friction * elastic_normal
    if coulomb <= 0.0 or k_s <= 0.0:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False
    magnitude = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if k_s * magnitude >= coulomb:
        u0 = s0 / magnitude
        u1 = s1 / magnitude
        u2 = s2 / magnitude
        held = coulomb / k_s
        return (-coulomb * u0, -coulomb * u1, -coulomb * u2), (held * u0, held * u1, held * u2), True
    damping = 2.0 * damping_ratio_t * np.sqrt(k_s * m_star)
    force = (-k_s * s0 - damping * t0, -k_s * s1 - damping * t1, -k_s * s2 - damping * t2)
    return capped_at_coulomb(force, (s0, s1, s2), coulomb)
