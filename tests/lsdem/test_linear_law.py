"""The linear spring-dashpot law (lsdem.kernels.linear_law) and its impact ODE (lsdem.laws).

Hand values use k = 1e4 N/m and m* = 1e-4 kg, so that sqrt(k m*) = 1 kg/s and a
damping ratio zeta gives a dashpot of exactly 2 zeta kg/s.
"""

import math
import re

import numpy as np
import pytest

from lsdem import laws
from lsdem.kernels import linear_law

K = 1e4
M_STAR = 1e-4
MU = 0.3
DT = 1e-6


def plain(kernel):
    """The kernel as plain Python (numba's py_func), for loops that would not pay for compiling."""
    return getattr(kernel, "py_func", kernel)


def tangential(fe, spring, v, n, dt=DT, k_s=K, m_star=M_STAR, mu=MU, zeta_t=0.0):
    out = linear_law.tangential_force(fe, tuple(spring), tuple(v), tuple(n), dt, k_s, m_star, mu, zeta_t)
    return np.array(out[0]), np.array(out[1]), out[2]


# ---------------------------------------------------------------------------------------------
# normal force
# ---------------------------------------------------------------------------------------------

def test_elastic_normal_force_is_k_delta():
    elastic, total = linear_law.normal_force(1e-5, 0.0, K, M_STAR, 0.3)
    assert elastic == pytest.approx(0.1, rel=1e-15)
    assert total == pytest.approx(0.1, rel=1e-15)  # no dashpot force at v_n = 0


def test_no_force_without_overlap():
    assert linear_law.normal_force(0.0, -1.0, K, M_STAR, 0.3) == (0.0, 0.0)
    assert linear_law.normal_force(-1e-6, -1.0, K, M_STAR, 0.3) == (0.0, 0.0)


def test_dashpot_pushes_when_approaching_and_pulls_back_when_separating():
    # c = 2 zeta sqrt(k m*) = 2 * 0.25 * 1 = 0.5 kg/s
    _, approaching = linear_law.normal_force(1e-5, -0.02, K, M_STAR, 0.25)
    _, separating = linear_law.normal_force(1e-5, +0.02, K, M_STAR, 0.25)
    assert approaching == pytest.approx(0.1 + 0.5 * 0.02, rel=1e-14)
    assert separating == pytest.approx(0.1 - 0.5 * 0.02, rel=1e-14)


def test_damped_force_is_clipped_at_zero_and_elastic_is_not():
    # separating at 1 m/s: 0.1 N - 0.5 N would pull
    elastic, total = linear_law.normal_force(1e-5, 1.0, K, M_STAR, 0.25)
    assert total == 0.0
    assert elastic == pytest.approx(0.1, rel=1e-15)


# ---------------------------------------------------------------------------------------------
# tangential force
# ---------------------------------------------------------------------------------------------

Z = (0.0, 0.0, 1.0)


def test_sticking_spring_grows_by_v_t_dt_and_pushes_back():
    # normal velocity is left out of the spring; c_t = 2 * 0.5 * 1 = 1 kg/s
    f, s, sliding = tangential(1.0, (1e-6, 0.0, 0.0), (0.01, 0.0, -5.0), Z, dt=1e-4, zeta_t=0.5)
    assert s == pytest.approx([2e-6, 0.0, 0.0], rel=1e-13, abs=1e-20)
    assert f == pytest.approx([-K * 2e-6 - 1.0 * 0.01, 0.0, 0.0], rel=1e-13)
    assert not sliding
    assert np.linalg.norm(f) < MU * 1.0


def test_coulomb_cap_holds_the_spring_at_mu_fn_over_ks():
    # |k_s s| = 1e4 * 1e-3 = 10 N > mu F_n = 0.3 N: slides, spring held at 0.3 / 1e4 m
    direction = np.array([0.6, 0.8, 0.0])
    f, s, sliding = tangential(1.0, tuple(1e-3 * direction), (0.0, 0.0, 0.0), Z, zeta_t=0.5)
    assert sliding
    assert f == pytest.approx(-0.3 * direction, rel=1e-13, abs=1e-18)
    assert s == pytest.approx(0.3 / K * direction, rel=1e-13, abs=1e-20)


def test_coulomb_limit_uses_the_elastic_normal_force():
    # the caller passes F_n^e: doubling it doubles the sliding force
    f1, _, _ = tangential(1.0, (1e-3, 0.0, 0.0), (0.0, 0.0, 0.0), Z)
    f2, _, _ = tangential(2.0, (1e-3, 0.0, 0.0), (0.0, 0.0, 0.0), Z)
    assert np.linalg.norm(f2) == pytest.approx(2.0 * np.linalg.norm(f1), rel=1e-14)


def test_dashpot_beyond_the_cap_is_scaled_back_and_the_spring_kept():
    # spring force 0.2 N < 0.3 N, but the dashpot adds 1 kg/s * 1 m/s: |F| is cut to 0.3 N
    spring = (0.2 / K, 0.0, 0.0)
    f, s, sliding = tangential(1.0, spring, (0.0, 1.0, 0.0), Z, dt=0.0, zeta_t=0.5)
    assert sliding
    assert np.linalg.norm(f) == pytest.approx(0.3, rel=1e-13)
    assert f / np.linalg.norm(f) == pytest.approx(np.array([-0.2, -1.0, 0.0]) / math.hypot(0.2, 1.0), rel=1e-13)
    assert s == pytest.approx(spring, rel=1e-15)


def test_spring_is_turned_onto_the_tangent_plane_keeping_its_length():
    old = np.array([2e-6, 0.0, 0.0])  # tangent to the old normal z
    tilt = 0.3
    n = (math.sin(tilt), 0.0, math.cos(tilt))
    f, s, _ = tangential(10.0, tuple(old), (0.0, 0.0, 0.0), n, dt=0.0)
    assert np.dot(s, n) == pytest.approx(0.0, abs=1e-21)
    assert np.linalg.norm(s) == pytest.approx(np.linalg.norm(old), rel=1e-14)
    assert s == pytest.approx(2e-6 * np.array([math.cos(tilt), 0.0, -math.sin(tilt)]), rel=1e-13)
    assert f == pytest.approx(-K * s, rel=1e-13)


def test_no_tangential_force_or_spring_without_normal_force_or_friction():
    for fe, mu in ((0.0, MU), (1.0, 0.0)):
        f, s, sliding = tangential(fe, (1e-6, 0.0, 0.0), (0.1, 0.0, 0.0), Z, mu=mu)
        assert not f.any() and not s.any() and not sliding


def test_compiled_kernels_match_their_python():
    args = (0.7, (1e-4, 2e-5, 3e-6), (0.02, -0.01, 0.003), (0.0, 0.6, 0.8), 1e-4, 3e3, 2e-4, 0.4, 0.2)
    assert linear_law.tangential_force(*args) == plain(linear_law.tangential_force)(*args)
    args = (2e-5, -0.03, K, M_STAR, 0.4)
    assert linear_law.normal_force(*args) == plain(linear_law.normal_force)(*args)


# ---------------------------------------------------------------------------------------------
# stiffness from E as YADE derives it
# ---------------------------------------------------------------------------------------------

def test_stiffness_of_equal_spheres_is_e_r():
    k_n, k_s = linear_law.stiffness(1e7, 0.25, 2e-3, 2e-3)
    assert k_n == pytest.approx(1e7 * 2e-3, rel=1e-15)
    assert k_s == pytest.approx(0.25 * 1e7 * 2e-3, rel=1e-15)


def test_stiffness_is_yades_series_formula():
    e, v, ra, rb = 5e6, 0.4, 1e-3, 3e-3
    k_n, k_s = linear_law.stiffness(e, v, ra, rb)
    # Ip2_FrictMat_FrictMat_FrictPhys with E_a = E_b, V_a = V_b
    assert k_n == pytest.approx(2 * e * ra * e * rb / (e * ra + e * rb), rel=1e-14)
    assert k_s == pytest.approx(2 * e * ra * v * e * rb * v / (e * ra * v + e * rb * v), rel=1e-14)
    assert linear_law.stiffness(e, v, rb, ra) == (k_n, k_s)


def test_wall_stiffness_uses_the_particle_radius_on_both_sides():
    assert linear_law.stiffness(1e7, 0.3, 2e-3, math.inf) == pytest.approx((2e4, 0.3 * 2e4), rel=1e-15)
    assert linear_law.stiffness(1e7, 0.3, math.inf, 2e-3) == pytest.approx((2e4, 0.3 * 2e4), rel=1e-15)


# ---------------------------------------------------------------------------------------------
# the impact ODE and its closed forms
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("clip", [True, False])
def test_undamped_impact_is_elastic_and_lasts_half_a_period(clip):
    e, t = laws.linear_impact(K, M_STAR, 0.0, 0.3, clip=clip)
    assert e == pytest.approx(1.0, rel=1e-9)
    assert t == pytest.approx(math.pi / math.sqrt(K / M_STAR), rel=1e-9)
    assert laws.linear_restitution(0.0) == 1.0
    assert laws.linear_contact_time(K, M_STAR, 0.0) == pytest.approx(math.pi * 1e-4, rel=1e-15)


@pytest.mark.parametrize("zeta", [0.05, 0.3, 0.7, 0.95])
def test_unclipped_impact_matches_the_damped_oscillator(zeta):
    e, t = laws.linear_impact(K, M_STAR, zeta, 0.3, clip=False)
    assert e == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), rel=1e-8)
    assert e == pytest.approx(laws.linear_restitution(zeta), rel=1e-8)
    assert t == pytest.approx(laws.linear_contact_time(K, M_STAR, zeta), rel=1e-9)


@pytest.mark.parametrize("zeta", [0.05, 0.3, 0.7, 0.95])
def test_clipping_makes_the_restitution_larger(zeta):
    # unclipped, the dashpot pulls the bodies together at the end of the contact (k x + c x' < 0
    # while x > 0), taking energy; clipped, that force is zero and they leave faster
    clipped, _ = laws.linear_impact(K, M_STAR, zeta, 0.3)
    unclipped, _ = laws.linear_impact(K, M_STAR, zeta, 0.3, clip=False)
    assert clipped > unclipped * (1 + 1e-3)


@pytest.mark.parametrize("zeta", [0.1, 0.5, 1.0, 2.0])
def test_clipped_impact_matches_its_closed_form(zeta):
    e, t = laws.linear_impact(K, M_STAR, zeta, 0.3)
    assert e == pytest.approx(laws.linear_restitution_clipped(zeta), rel=1e-8)
    assert t == pytest.approx(laws.linear_contact_time_clipped(K, M_STAR, zeta), rel=1e-9)


def test_linear_impact_does_not_depend_on_speed():
    slow = laws.linear_impact(K, M_STAR, 0.3, 0.01)
    fast = laws.linear_impact(K, M_STAR, 0.3, 3.0)
    assert fast == pytest.approx(slow, rel=1e-8)


def test_damping_ratio_for_restitution_inverts_the_closed_form():
    for e in (0.1, 0.5, 0.9, 1.0):
        assert laws.linear_restitution(laws.damping_ratio_for_restitution(e)) == pytest.approx(e, rel=1e-13)


def test_unclipped_overdamped_impact_is_refused():
    with pytest.raises(ValueError, match="damping_ratio"):
        laws.linear_impact(K, M_STAR, 1.0, 0.3, clip=False)


# ---------------------------------------------------------------------------------------------
# two spheres stepped with the kernels
# ---------------------------------------------------------------------------------------------

def _verlet_head_on(k_n, mass, zeta, speed, dt):
    """Two equal spheres approaching at +-speed, stepped by velocity Verlet with the kernel
    (the dashpot sees the half-step velocity); returns the restitution and the contact duration."""
    normal = plain(linear_law.normal_force)
    m_star = mass / 2.0
    gap = 0.0  # the overlap delta is -gap; the contact starts at the first step
    v1, v2 = speed, -speed  # sphere 1 on the left (the grid holder), sphere 2 on the right; n = +x
    a1 = a2 = 0.0
    steps = 0
    touched = 0
    while True:
        v1h, v2h = v1 + 0.5 * dt * a1, v2 + 0.5 * dt * a2
        gap += dt * (v2h - v1h)
        _, fn = normal(-gap, v2h - v1h, k_n, m_star, zeta)  # on sphere 2, along +x
        a1, a2 = -fn / mass, fn / mass
        v1, v2 = v1h + 0.5 * dt * a1, v2h + 0.5 * dt * a2
        steps += 1
        touched += gap < 0.0
        if gap >= 0.0 and steps > 1:
            return (v2 - v1) / (2.0 * speed), touched * dt
        assert steps < 100000


RADIUS, DENSITY = 1e-3, 2500.0
MASS = DENSITY * 4.0 / 3.0 * math.pi * RADIUS ** 3


@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.2])
def test_head_on_impact_stepped_with_the_kernels_reproduces_the_ode(zeta):
    k_n, _ = plain(linear_law.stiffness)(1e7, 0.3, RADIUS, RADIUS)
    assert k_n == pytest.approx(1e7 * RADIUS, rel=1e-15)
    e_ode, t_ode = laws.linear_impact(k_n, MASS / 2.0, zeta, 0.2)
    e, t = _verlet_head_on(k_n, MASS, zeta, 0.1, t_ode / 100.0)
    assert e == pytest.approx(e_ode, rel=5e-3)
    assert t == pytest.approx(t_ode, rel=0.02)  # counted in whole steps


def test_stepped_restitution_converges_at_first_order_with_a_strong_dashpot():
    # the dashpot sees the half-step velocity (as in kernels/step.py's loop), half a step
    # behind the overlap: the restitution's error is O(zeta dt), 1 % at zeta = 0.6 and
    # dt = t_c / 100, and halves with the step
    k_n = 1e7 * RADIUS
    e_ode, t_ode = laws.linear_impact(k_n, MASS / 2.0, 0.6, 0.2)
    coarse = _verlet_head_on(k_n, MASS, 0.6, 0.1, t_ode / 100.0)[0] / e_ode - 1.0
    fine = _verlet_head_on(k_n, MASS, 0.6, 0.1, t_ode / 200.0)[0] / e_ode - 1.0
    assert 0.0 < coarse < 0.011
    assert coarse / fine == pytest.approx(2.0, rel=0.05)


# ---------------------------------------------------------------------------------------------
# the parameter classes and the registry
# ---------------------------------------------------------------------------------------------

def test_registry_names_both_laws_and_hertz_mindlin_is_the_default():
    assert laws.LAWS["hertz-mindlin"] is laws.HertzMindlinLaw
    assert laws.LAWS["linear"] is laws.LinearLaw
    assert laws.DEFAULT_LAW == "hertz-mindlin"


def test_given_stiffness_is_the_same_for_every_contact():
    law = laws.LinearLaw(normal_stiffness=3e4, shear_stiffness=2.7e4)
    assert law.stiffness(1e-3, 2e-3) == (3e4, 2.7e4)
    assert law.stiffness(1e-3) == (3e4, 2.7e4)
    assert laws.LinearLaw(normal_stiffness=3e4, stiffness_ratio=0.9).stiffness(1e-3) == pytest.approx((3e4, 2.7e4))


def test_derived_stiffness_follows_yade():
    law = laws.LinearLaw(youngs_modulus=1e7, stiffness_ratio=0.25)
    assert law.stiffness(2e-3, 2e-3) == pytest.approx((2e4, 5e3), rel=1e-15)
    assert law.stiffness(2e-3) == pytest.approx((2e4, 5e3), rel=1e-15)  # a wall


def test_law_restitution_and_contact_time_are_the_clipped_ode():
    law = laws.LinearLaw(normal_stiffness=K, stiffness_ratio=0.5, damping_ratio=0.4)
    e, t = laws.linear_impact(K, M_STAR, 0.4, 1.0)
    assert law.restitution == pytest.approx(e, rel=1e-8)
    assert law.contact_time(M_STAR, 1e-3, 1e-3) == pytest.approx(t, rel=1e-8)


@pytest.mark.parametrize("kwargs, key", [
    (dict(normal_stiffness=-1.0, stiffness_ratio=0.5), "[material] normal_stiffness"),
    (dict(stiffness_ratio=-0.1), "[material] stiffness_ratio"),
    (dict(normal_stiffness=1e4, shear_stiffness=-1.0), "[material] shear_stiffness"),
    (dict(stiffness_ratio=0.5, damping_ratio=-0.1), "[material] damping_ratio"),
    (dict(stiffness_ratio=0.5, damping_ratio_tangential=float("nan")), "[material] damping_ratio_tangential"),
    (dict(stiffness_ratio=0.5, friction=-0.3), "[material] friction"),
    (dict(stiffness_ratio=0.5, rolling_friction=True), "[material] rolling_friction"),
    (dict(stiffness_ratio=0.5, youngs_modulus=0.0), "[material] youngs_modulus"),
    (dict(), "[material] shear_stiffness"),
    (dict(normal_stiffness=1e4, shear_stiffness=9e3, stiffness_ratio=0.9), "[material] shear_stiffness"),
    (dict(shear_stiffness=9e3), "[material] normal_stiffness"),
])
def test_linear_law_errors_name_the_case_key(kwargs, key):
    with pytest.raises(laws.LawError) as err:
        laws.LinearLaw(**kwargs)
    assert err.value.key == key
    assert key in str(err.value)


def test_make_law_reads_its_keys_and_refuses_another_laws():
    law = laws.make_law("linear", {"normal_stiffness": 1e4, "stiffness_ratio": 0.9, "density": 2500.0})
    assert law == laws.LinearLaw(normal_stiffness=1e4, stiffness_ratio=0.9)
    assert laws.make_law("hertz-mindlin", {"friction": 0.5}) == laws.HertzMindlinLaw(friction=0.5)
    with pytest.raises(laws.LawError, match=r"\[material\] normal_stiffness is a parameter of law = \"linear\""):
        laws.make_law("hertz-mindlin", {"normal_stiffness": 1e4})
    with pytest.raises(laws.LawError, match=r"\[material\] law = 'hooke' must be one of") as err:
        laws.make_law("hooke", {})
    assert err.value.key == "[material] law"


# --------------------------------------------------------------------------- the case key

def _case_text(material):
    return f"""
seed = 1
[material]
{material}
[[particles]]
shape = "sphere"
count = 1
equivalent_diameter = 0.004
[time]
dt = 1e-6
duration = 0.001
"""


def _read(tmp_path, material):
    from lsdem.case import load_case

    path = tmp_path / "case.toml"
    path.write_text(_case_text(material))
    return load_case(path)


def test_the_case_key_chooses_the_linear_law_with_its_parameters(tmp_path):
    case = _read(tmp_path, 'law = "linear"\nnormal_stiffness = 2e4\nstiffness_ratio = 0.25\ndamping_ratio = 0.1')
    law = case.material.contact_law()
    assert isinstance(law, laws.LinearLaw)
    assert law.stiffness(0.002) == (2e4, 0.25 * 2e4)
    assert case.material.damping_normal is None  # Table 1's C_n is not the linear law's
    assert case.material.poisson_ratio == 0.3  # a property of the material: the Rayleigh time
    assert case.to_dict()["material"]["law"] == "linear"


def test_the_default_law_reads_and_writes_as_before(tmp_path):
    case = _read(tmp_path, "friction = 0.3")
    assert case.material.law == "hertz-mindlin"
    assert isinstance(case.material.contact_law(), laws.HertzMindlinLaw)
    assert "law" not in case.to_dict()["material"]


@pytest.mark.parametrize("material, key", [
    ('law = "cubic"', "[material] law"),
    ('law = "linear"\ndamping_normal = 0.3\nstiffness_ratio = 0.3', "[material] damping_normal"),
    ("normal_stiffness = 1e4", "[material] normal_stiffness"),
    ('law = "linear"\nnormal_stiffness = 1e4', "[material] shear_stiffness"),
    ('law = "linear"\nstiffness_ratio = -1', "[material] stiffness_ratio"),
])
def test_a_bad_law_key_names_itself(tmp_path, material, key):
    from lsdem.case import CaseError

    with pytest.raises(CaseError, match=re.escape(key)):
        _read(tmp_path, material)
