"""lsdem.physics against independent statements of each formula, and the bits of the copies it replaced."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import beta

from lsdem import drum, physics
from lsdem.case import Drum, Material

# Table 2 of the paper
DENSITY, YOUNG, POISSON = 2500.0, 1e7, 0.3
RADIUS = 2e-3  # the 4 mm particles of the README's drums


def test_table_2_moduli():
    """E = 1e7 Pa, nu = 0.3: E* = 1e7 / (2 x 0.91) = 5.4945 MPa, G = 1e7 / 2.6 = 3.8462 MPa."""
    assert physics.effective_modulus(YOUNG, POISSON) == pytest.approx(5.494505494505e6, rel=1e-12)
    assert physics.shear_modulus(YOUNG, POISSON) == pytest.approx(3.846153846154e6, rel=1e-12)


def test_effective_modulus_is_johnsons_for_two_equal_bodies():
    """1/E* = (1 - nu_1^2)/E_1 + (1 - nu_2^2)/E_2 (Johnson) with both bodies of one material."""
    for young, nu in ((YOUNG, POISSON), (7e10, 0.22), (1e8, 0.0), (2e5, 0.49)):
        johnson = 1.0 / ((1.0 - nu * nu) / young + (1.0 - nu * nu) / young)
        assert physics.effective_modulus(young, nu) == pytest.approx(johnson, rel=1e-14)


def test_harmonic_radius_and_mass():
    assert physics.effective_radius(2e-3, 2e-3) == pytest.approx(1e-3, rel=1e-15)
    assert physics.effective_radius(1.0, 3.0) == pytest.approx(1.0 / (1.0 / 1.0 + 1.0 / 3.0), rel=1e-15)
    assert physics.effective_mass(2.0, 6.0) == pytest.approx(1.5, rel=1e-15)
    radii = np.array([1e-3, 2e-3, 4e-3])
    np.testing.assert_allclose(physics.effective_radius(radii, radii[::-1]),
                               1.0 / (1.0 / radii + 1.0 / radii[::-1]), rtol=1e-15)


def test_sphere_mass():
    assert physics.sphere_mass(RADIUS, DENSITY) == pytest.approx(DENSITY * 4.0 / 3.0 * math.pi * RADIUS ** 3,
                                                                 rel=1e-15)


def rayleigh_wave_speed_ratio(nu):
    """v_R / v_S: the root xi in (0, 1) of Rayleigh's equation (2 - xi^2)^2 = 4 sqrt(1 - xi^2)
    sqrt(1 - k xi^2), k = v_S^2 / v_P^2 = (1 - 2 nu) / (2 (1 - nu))."""
    k = (1.0 - 2.0 * nu) / (2.0 * (1.0 - nu))
    return brentq(lambda xi: (2.0 - xi * xi) ** 2 - 4.0 * math.sqrt(1.0 - xi * xi) * math.sqrt(1.0 - k * xi * xi),
                  0.5, 0.99)


@pytest.mark.parametrize("nu", [0.0, 0.2, 0.3, 0.45])
def test_rayleigh_time_is_the_rayleigh_wave_across_the_radius(nu):
    """T_R = pi R / v_R (the half circumference over the Rayleigh wave speed), v_R from Rayleigh's
    equation and v_S = sqrt(G / rho); 0.1631 nu + 0.8766 fits v_R / v_S to ~0.2 %."""
    v_s = math.sqrt(physics.shear_modulus(YOUNG, nu) / DENSITY)
    exact = math.pi * RADIUS / (rayleigh_wave_speed_ratio(nu) * v_s)
    assert physics.rayleigh_time(RADIUS, DENSITY, YOUNG, nu) == pytest.approx(exact, rel=3e-3)


def test_rayleigh_time_of_table_2():
    """pi 2 mm sqrt(2500 / 3.846e6) / (0.1631 x 0.3 + 0.8766) = 1.7308e-4 s."""
    assert physics.rayleigh_time(RADIUS, DENSITY, YOUNG, POISSON) == pytest.approx(1.73080e-4, rel=1e-5)


@pytest.mark.parametrize("r_star, m_star, speed", [(1e-3, 2e-5, 1.0), (2e-3, 4e-5, 0.1), (1e-2, 3e-3, 2.5)])
def test_hertz_contact_time_is_the_closed_form(r_star, m_star, speed):
    """t_c = 2 (d_max / v) int_0^1 (1 - x^2.5)^(-1/2) dx = (4/5) B(2/5, 1/2) d_max / v with
    d_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5) (energy balance of F = 4/3 E* sqrt(R*) d^1.5);
    written out, t_c = 2.87 (m*^2 / (R* E*^2 v))^(1/5)."""
    e_star = physics.effective_modulus(YOUNG, POISSON)
    deepest = (15.0 * m_star * speed ** 2 / (16.0 * e_star * math.sqrt(r_star))) ** 0.4
    closed = 0.8 * beta(0.4, 0.5) * deepest / speed
    got = physics.hertz_contact_time(m_star, r_star, e_star, speed)
    assert got == pytest.approx(closed, rel=1e-4)
    assert got == pytest.approx(2.87 * (m_star ** 2 / (r_star * e_star ** 2 * speed)) ** 0.2, rel=1e-3)


def test_hertz_contact_time_is_the_impact_ode():
    """The undamped Table 1 ODE (reference.mapping.impact_ode, C_n = 0) lasts t_c."""
    mapping = pytest.importorskip("reference.mapping")
    e_star = physics.effective_modulus(YOUNG, POISSON)
    mass = physics.sphere_mass(RADIUS, DENSITY)
    _, duration, _ = mapping.impact_ode(e_star, 0.5 * RADIUS, 0.5 * mass, 0.0, 1.0)
    assert physics.hertz_contact_time(0.5 * mass, 0.5 * RADIUS, e_star, 1.0) == pytest.approx(duration, rel=1e-4)


def test_froude_number():
    """A 0.1 m drum at 30 rpm (pi rad/s) under 9.81 m/s^2: Fr = pi^2 x 0.1 / 9.81 = 0.1006."""
    assert physics.froude_number(math.pi, 0.1) == pytest.approx(math.pi ** 2 * 0.1 / 9.81, rel=1e-15)
    assert physics.froude_number(math.pi, 0.1, 9.81) == pytest.approx(0.100607, rel=1e-5)
    assert physics.froude_number(1.0, 1.0, 2.0) == 0.5


@pytest.mark.parametrize("nu", [0.0, 0.1, 0.2, 0.25, 0.3, 0.33, 0.4, 0.45, 0.499])
def test_the_callers_keep_the_bits_of_the_formulas_they_had(nu):
    """Runs are compared bit for bit: the copies the module replaced, written out as they were."""
    young, rho, radius, speed = 1.3e7, 1150.0, 2.5e-3, 0.7
    assert Material(youngs_modulus=young, poisson_ratio=nu).effective_modulus == young / (2.0 * (1.0 - nu ** 2))
    assert Material(youngs_modulus=young, poisson_ratio=nu).shear_modulus == young / (2.0 * (1.0 + nu))
    shear = young / (2.0 * (1.0 + nu))
    assert drum.rayleigh_time(radius, rho, young, nu) == (np.pi * radius * np.sqrt(rho / shear)
                                                          / (0.1631 * nu + 0.8766))
    mass = rho * 4.0 / 3.0 * np.pi * radius ** 3
    e_star = young / (2.0 * (1.0 - nu ** 2))
    assert drum.hertz_collision_time(radius, rho, young, nu, speed) == (
        2.868 * ((0.5 * mass) ** 2 / (0.5 * radius * e_star ** 2 * max(speed, 1e-6))) ** 0.2)
    assert drum.hertz_wall_overlap_ratio(rho, young, nu, speed) == float(
        (5.0 * np.pi * rho * speed ** 2 / (4.0 * e_star)) ** 0.4)
    turning = Drum(radius=0.045, length=0.018, rpm=37.0)
    assert turning.froude(9.7) == turning.omega ** 2 * turning.radius / 9.7
    assert drum.froude_number(turning.omega, 0.045, 9.7) == turning.omega ** 2 * 0.045 / 9.7
