"""The contact and drum figures of the paper in one place (SI units throughout).

Table 1 of the paper, read as DESIGN.md §4 does, for two bodies of one material:

* E* = E / (2 (1 - nu^2))  effective modulus (Pa) of two bodies of Young's modulus E (Pa)
  and Poisson ratio nu; a wall of the particles' material gets the same E*;
* G = E / (2 (1 + nu))  shear modulus (Pa);
* R* = R_i R_j / (R_i + R_j), m* = m_i m_j / (m_i + m_j)  (m, kg), the harmonic combinations of
  two radii or masses; a wall counts as infinite, so R* = R_i and m* = m_i there.

The time scales the time step is chosen from (lsdem.drum.auto_time_step):

* Rayleigh time T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (s): the time a Rayleigh wave
  takes across a sphere of radius R;
* Hertz contact time t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) (s): the duration of an undamped
  Hertz impact at approach speed v (m/s) under F = 4/3 E* sqrt(R*) d^1.5.

And the drum's Froude number Fr = omega^2 R / g: centrifugal over gravitational acceleration
at the wall of a drum of radius R (m) turning at omega (rad/s) under gravity g (m/s^2).

The expressions keep the operand order the solver has always used, so a value computed here
has the same bits as the one it replaces (runs are compared bit for bit with a baseline).
They take floats or numpy arrays alike.
"""

import numpy as np

STANDARD_GRAVITY = 9.81  # m/s^2, the default g of the Froude number
HERTZ_TIME_FACTOR = 2.868  # (4/5) B(2/5, 1/2) (15/16)^(2/5): t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5)


def effective_modulus(youngs_modulus, poisson_ratio):
    """E* = E / (2 (1 - nu^2)) (Pa) of two bodies of one material (E in Pa, nu dimensionless)."""
    return youngs_modulus / (2.0 * (1.0 - poisson_ratio ** 2))


def shear_modulus(youngs_modulus, poisson_ratio):
    """G = E / (2 (1 + nu)) (Pa) of a material of Young's modulus E (Pa) and Poisson ratio nu."""
    return youngs_modulus / (2.0 * (1.0 + poisson_ratio))


def effective_radius(radius_i, radius_j):
    """R* = R_i R_j / (R_i + R_j) (m) of two finite radii (m); at a wall (infinite R_j) R* is R_i."""
    return radius_i * radius_j / (radius_i + radius_j)


def effective_mass(mass_i, mass_j):
    """m* = m_i m_j / (m_i + m_j) (kg) of two finite masses (kg); at a wall (infinite m_j) m* is m_i."""
    return mass_i * mass_j / (mass_i + mass_j)


def sphere_mass(radius, density):
    """m = rho 4/3 pi R^3 (kg) of a sphere of radius R (m) and density rho (kg/m^3)."""
    return density * 4.0 / 3.0 * np.pi * radius ** 3


def rayleigh_time(radius, density, youngs_modulus, poisson_ratio):
    """Rayleigh-wave time (s) of a sphere of radius R (m): pi R sqrt(rho / G) / (0.1631 nu + 0.8766),
    with rho (kg/m^3), G = E / (2 (1 + nu)) from E (Pa) and nu."""
    shear = shear_modulus(youngs_modulus, poisson_ratio)
    return np.pi * radius * np.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def hertz_contact_time(effective_mass, effective_radius, effective_modulus, speed):
    """Duration (s) of an undamped Hertz impact at approach ``speed`` v > 0 (m/s):
    t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5), m* (kg), R* (m), E* (Pa)."""
    return HERTZ_TIME_FACTOR * (effective_mass ** 2 / (effective_radius * effective_modulus ** 2 * speed)) ** 0.2


def froude_number(omega, radius, gravity=STANDARD_GRAVITY):
    """Fr = omega^2 R / g (dimensionless) of a drum of radius R (m) turning at omega (rad/s)
    under gravity g (m/s^2)."""
    return omega ** 2 * radius / gravity
