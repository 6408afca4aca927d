"""The scalar Table 1 law (lsdem.kernels.laws) with plain floats.

Hand calculations use numbers chosen so that the powers come out round
(E* = 1e6 Pa, R* = 1e-3 m, delta = 1e-5 m gives F_n^e = 4/3 mN exactly);
random inputs are checked against the pure-Python law in tests/naive.py.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import naive
from lsdem.kernels import laws

E_STAR = 1e6
R_STAR = 1e-3
M_STAR = 1e-4
DELTA = 1e-5
NU = 0.3
MU = 0.3


def tangential(fe, delta, spring, v, n, dt=0.0, nu=NU, m_star=M_STAR, mu=MU, c_t=0.0):
    out = laws.tangential_force(fe, delta, tuple(map(float, spring)), tuple(map(float, v)), tuple(map(float, n)), dt,
                                nu, m_star, mu, c_t)
    return np.array(out[0]), np.array(out[1]), out[2]


# ---------------------------------------------------------------------------------------------
# normal force
# ---------------------------------------------------------------------------------------------

def test_hertz_elastic_force_by_hand():
    # 4/3 * 1e6 * sqrt(1e-3) * (1e-5)^1.5 = 4/3 * 1e6 * 1e-9 = 4/3 mN
    elastic, total = laws.normal_force(DELTA, 0.0, E_STAR, R_STAR, M_STAR, 0.3)
    assert elastic == pytest.approx(4.0 / 3.0 * 1e-3, rel=1e-13)
    assert total == pytest.approx(elastic, rel=1e-13)  # no damping at v_n = 0


def test_hertz_force_scales_as_delta_to_three_halves():
    f1 = laws.normal_force(DELTA, 0.0, E_STAR, R_STAR, M_STAR, 0.0)[0]
    f4 = laws.normal_force(4 * DELTA, 0.0, E_STAR, R_STAR, M_STAR, 0.0)[0]
    assert f4 / f1 == pytest.approx(8.0, rel=1e-13)


def test_normal_damping_by_hand():
    # C_n sqrt(8 m* E* sqrt(R* delta)) = 0.5 sqrt(8e-4 * 1e6 * 1e-4) = 0.5 sqrt(0.08)
    c_n, v_n = 0.5, -0.01  # approaching
    elastic, total = laws.normal_force(DELTA, v_n, E_STAR, R_STAR, M_STAR, c_n)
    damping = 0.5 * math.sqrt(0.08) * 0.01
    assert total == pytest.approx(4.0 / 3.0 * 1e-3 + damping, rel=1e-13)
    assert elastic == pytest.approx(4.0 / 3.0 * 1e-3, rel=1e-13)


def test_damping_is_the_critical_damping_fraction():
    # ENGINES.md: C_n sqrt(8 m* E* sqrt(R* d)) = 2 C_n sqrt(m* k_n), k_n = dF/dd = 2 E* sqrt(R* d)
    c_n, v_n = 0.3, -0.2
    elastic, total = laws.normal_force(DELTA, v_n, E_STAR, R_STAR, M_STAR, c_n)
    k_n = 2.0 * E_STAR * math.sqrt(R_STAR * DELTA)
    assert total - elastic == pytest.approx(2.0 * c_n * math.sqrt(M_STAR * k_n) * 0.2, rel=1e-12)


def test_normal_force_clipped_at_zero_when_separating_fast():
    # elastic 1.333e-3 N, damping 0.5 sqrt(0.08) 0.01 = 1.414e-3 N against it
    elastic, total = laws.normal_force(DELTA, +0.01, E_STAR, R_STAR, M_STAR, 0.5)
    assert elastic == pytest.approx(4.0 / 3.0 * 1e-3, rel=1e-13)
    assert total == 0.0
    # slower separation: reduced but positive
    _, slower = laws.normal_force(DELTA, +0.005, E_STAR, R_STAR, M_STAR, 0.5)
    assert slower == pytest.approx(4.0 / 3.0 * 1e-3 - 0.5 * math.sqrt(0.08) * 0.005, rel=1e-12)


@pytest.mark.parametrize("delta", [0.0, -1e-6])
def test_no_force_without_overlap(delta):
    assert laws.normal_force(delta, -1.0, E_STAR, R_STAR, M_STAR, 0.3) == (0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(delta=st.floats(1e-9, 1e-4), v_n=st.floats(-2.0, 2.0), e_star=st.floats(1e5, 1e10),
       r_star=st.floats(1e-4, 1e-2), m_star=st.floats(1e-6, 1e-2), c_n=st.floats(0.0, 1.0))
def test_normal_force_matches_naive(delta, v_n, e_star, r_star, m_star, c_n):
    got = laws.normal_force(delta, v_n, e_star, r_star, m_star, c_n)
    want = naive.table1_normal(delta, v_n, e_star, r_star, m_star, c_n)
    assert got[0] == pytest.approx(want[0], rel=1e-12)
    assert got[1] == pytest.approx(want[1], rel=1e-10, abs=1e-14 * want[0])


# ---------------------------------------------------------------------------------------------
# tangential force
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("nu, ratio", [(0.3, 1.7 / 1.4), (0.0, 1.0), (0.25, 1.75 / 1.5), (0.5, 1.5)])
def test_delta_t_max_by_hand(nu, ratio):
    """Sliding holds the spring at delta_t,max = mu (2 - nu) / (2 (1 - nu)) delta, here
    (2 - nu) / (2 (1 - nu)) worked out by hand: 1.7 / 1.4 at nu = 0.3, 1 at nu = 0, 1.5 at 0.5."""
    fe = 4.0 / 3.0 * 1e-3
    _, spring, sliding = tangential(fe, DELTA, (1.0, 0.0, 0.0), (0, 0, 0), (0, 0, 1), nu=nu)
    assert sliding
    assert spring == pytest.approx([MU * ratio * DELTA, 0.0, 0.0], rel=1e-13, abs=1e-25)
    # a spring just short of delta_t,max still sticks, one just beyond it slides
    below = tangential(fe, DELTA, ((1 - 1e-9) * MU * ratio * DELTA, 0.0, 0.0), (0, 0, 0), (0, 0, 1), nu=nu)
    above = tangential(fe, DELTA, ((1 + 1e-9) * MU * ratio * DELTA, 0.0, 0.0), (0, 0, 0), (0, 0, 1), nu=nu)
    assert not below[2] and above[2]


def test_mindlin_elastic_tangential_force_by_hand():
    fe = 4.0 / 3.0 * 1e-3
    limit = MU * (2 - NU) / (2 * (1 - NU)) * DELTA
    force, spring, sliding = tangential(fe, DELTA, (0.5 * limit, 0.0, 0.0), (0, 0, 0), (0, 0, 1))
    assert not sliding
    # mu F_n^e (1 - (1 - 1/2)^1.5) against the spring
    assert force == pytest.approx([-MU * fe * (1 - 0.5 ** 1.5), 0.0, 0.0], rel=1e-13, abs=1e-20)
    assert spring == pytest.approx([0.5 * limit, 0, 0], rel=1e-14)


def test_tangential_damping_by_hand():
    fe = 4.0 / 3.0 * 1e-3
    limit = MU * (2 - NU) / (2 * (1 - NU)) * DELTA
    c_t = 0.4
    v = (0.0, 1e-3, 0.0)  # tangential sliding velocity, normal z
    force, _, sliding = tangential(fe, DELTA, (0.75 * limit, 0.0, 0.0), v, (0, 0, 1), c_t=c_t)
    xi = 0.25
    elastic = MU * fe * (1 - xi ** 1.5)
    damping = c_t * math.sqrt(6 * MU * M_STAR * fe * math.sqrt(xi) / limit)
    assert not sliding
    assert force == pytest.approx([-elastic, -damping * 1e-3, 0.0], rel=1e-12, abs=1e-20)
    assert np.hypot(elastic, damping * 1e-3) < MU * fe  # below the Coulomb limit


def test_coulomb_limit_beyond_delta_t_max():
    fe = 4.0 / 3.0 * 1e-3
    force, spring, sliding = tangential(fe, DELTA, (3e-5, 4e-5, 0.0), (0, 0, 0), (0, 0, 1), c_t=0.3)
    assert sliding
    assert np.linalg.norm(force) == pytest.approx(MU * fe, rel=1e-13)
    assert force / np.linalg.norm(force) == pytest.approx([-0.6, -0.8, 0.0], rel=1e-13, abs=1e-15)


def test_coulomb_limit_caps_elastic_plus_damping():
    fe = 4.0 / 3.0 * 1e-3
    limit = MU * (2 - NU) / (2 * (1 - NU)) * DELTA
    force, _, sliding = tangential(fe, DELTA, (0.5 * limit, 0, 0), (0, 10.0, 0), (0, 0, 1), c_t=1.0)
    assert sliding
    assert np.linalg.norm(force) == pytest.approx(MU * fe, rel=1e-12)


def test_spring_is_turned_onto_the_tangent_plane_keeping_its_length():
    fe = 4.0 / 3.0 * 1e-3
    limit = MU * (2 - NU) / (2 * (1 - NU)) * DELTA
    n = np.array([0.0, 0.6, 0.8])
    old = 0.4 * limit * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)  # not in n's tangent plane
    _, spring, sliding = tangential(fe, DELTA, old, (0, 0, 0), n)
    assert not sliding
    assert spring @ n == pytest.approx(0.0, abs=1e-12 * np.linalg.norm(old))
    assert np.linalg.norm(spring) == pytest.approx(np.linalg.norm(old), rel=1e-13)
    projected = old - (old @ n) * n
    assert spring == pytest.approx(projected * np.linalg.norm(old) / np.linalg.norm(projected), rel=1e-12)


def test_spring_grows_by_tangential_velocity_only():
    fe = 4.0 / 3.0 * 1e-3
    n = (0.0, 0.0, 1.0)
    _, spring, _ = tangential(fe, DELTA, (0.0, 0.0, 0.0), (1e-3, 0.0, 5.0), n, dt=1e-4)
    assert spring == pytest.approx([1e-7, 0.0, 0.0], rel=1e-13, abs=1e-25)


def test_no_tangential_force_without_friction_or_contact():
    for fe, delta, mu in ((0.0, DELTA, MU), (1e-3, 0.0, MU), (1e-3, DELTA, 0.0)):
        force, _, sliding = tangential(fe, delta, (1e-6, 0, 0), (0, 1, 0), (0, 0, 1), mu=mu, c_t=0.3)
        assert np.all(force == 0.0) and not sliding


@settings(max_examples=300, deadline=None)
@given(delta=st.floats(1e-8, 1e-4), scale=st.floats(0.0, 2.0), angle=st.floats(0, 2 * math.pi),
       tilt=st.floats(-0.3, 0.3), vt=st.floats(-0.5, 0.5), vn=st.floats(-1, 1), dt=st.floats(1e-7, 1e-5),
       mu=st.floats(0.05, 0.8), nu=st.floats(0.1, 0.45), c_t=st.floats(0.0, 1.0))
def test_tangential_force_matches_naive(delta, scale, angle, tilt, vt, vn, dt, mu, nu, c_t):
    e_star, r_star, m_star = 5e6, 1e-3, 4e-5
    fe = 4.0 / 3.0 * e_star * math.sqrt(r_star) * delta ** 1.5
    n = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    limit = mu * (2 - nu) / (2 * (1 - nu)) * delta
    spring = scale * limit * np.array([math.cos(angle), math.sin(angle), 0.2])
    v = np.array([vt, 0.5 * vt, vn])
    force, new_spring, sliding = tangential(fe, delta, spring, v, n, dt=dt, nu=nu, m_star=m_star, mu=mu, c_t=c_t)
    f_want, s_want, sliding_want = naive.table1_tangential(fe, delta, spring, v, n, dt, nu, m_star, mu, c_t)
    tol = 1e-9 * mu * fe
    assert force == pytest.approx(f_want, abs=tol)
    assert new_spring == pytest.approx(s_want, abs=1e-9 * max(limit, np.linalg.norm(s_want)))
    if abs(np.linalg.norm(new_spring) / limit - 1.0) > 1e-9:  # not on the knife edge
        assert sliding == sliding_want
    assert np.linalg.norm(force) <= mu * fe * (1 + 1e-12)


# ---------------------------------------------------------------------------------------------
# rolling friction and the effective quantities
# ---------------------------------------------------------------------------------------------

def test_rolling_torque_magnitude_mu_r_r_fn():
    # |M_r| = mu_r R_i |F_n| = 0.002 * 2e-3 * 0.5 = 2e-6 N m (cap far away)
    assert laws.rolling_torque_magnitude(0.002, 2e-3, 0.5, 10.0, 1e-9, 1e-6) == pytest.approx(2e-6, rel=1e-14)
    assert laws.rolling_torque_magnitude(0.002, 2e-3, -0.5, 10.0, 1e-9, 1e-6) == pytest.approx(2e-6, rel=1e-14)


def test_rolling_torque_cap_by_hand():
    # cap I |omega| / dt = 1e-12 * 1e-3 / 1e-6 = 1e-9 N m < 2e-6 N m
    assert laws.rolling_torque_magnitude(0.002, 2e-3, 0.5, 1e-3, 1e-12, 1e-6) == pytest.approx(1e-9, rel=1e-14)


@settings(max_examples=300, deadline=None)
@given(mu_r=st.floats(1e-4, 0.1), radius=st.floats(1e-4, 1e-2), normal=st.floats(-10.0, 10.0),
       spin=st.floats(1e-6, 1e3), inertia=st.floats(1e-14, 1e-8), dt=st.floats(1e-7, 1e-4))
def test_rolling_torque_never_reverses_the_spin_in_one_step(mu_r, radius, normal, spin, inertia, dt):
    """One explicit step under the returned torque leaves the spin at zero or on its side, and
    the torque is Table 1's mu_r R |F_n| whenever that does not reverse the spin."""
    torque = laws.rolling_torque_magnitude(mu_r, radius, normal, spin, inertia, dt)
    after = spin - torque * dt / inertia
    assert torque >= 0.0
    assert after >= -1e-12 * spin
    if mu_r * radius * abs(normal) * dt / inertia < spin * (1 - 1e-12):
        assert torque == pytest.approx(mu_r * radius * abs(normal), rel=1e-14)
    else:  # the cap: the step stops the relative spin
        assert after == pytest.approx(0.0, abs=1e-12 * spin)


def test_effective_radius_and_mass():
    assert laws.effective(2e-3, 2e-3) == pytest.approx(1e-3, rel=1e-15)
    assert laws.effective(1.0, 3.0) == pytest.approx(0.75, rel=1e-15)
    assert laws.effective(2e-3, np.inf) == 2e-3  # a wall
    assert laws.effective(np.inf, 5.0) == 5.0
