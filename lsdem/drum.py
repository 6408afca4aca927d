"""Drum and time-step figures printed at the start of a run (SI units; rpm at the edge)."""

import numpy as np

RAYLEIGH_FRACTION = 0.1
HERTZ_FRACTION = 1.0 / 20.0


def omega_from_rpm(rpm):
    """Angular speed (rad/s) of a drum turning at ``rpm``."""
    return 2.0 * np.pi * rpm / 60.0


def froude_number(omega, radius, gravity=9.81):
    """Fr = omega^2 R / g: the ratio of centrifugal to gravitational acceleration at the wall."""
    return omega ** 2 * radius / gravity


def rayleigh_time(radius, density, youngs_modulus, poisson_ratio):
    """Rayleigh-wave time (s) of a sphere of ``radius``: pi R sqrt(rho/G) / (0.1631 nu + 0.8766)."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return np.pi * radius * np.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def hertz_collision_time(radius, density, youngs_modulus, poisson_ratio, speed):
    """Duration (s) of an undamped Hertz impact of two equal spheres at relative ``speed``.

    t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) with m* = m/2, R* = R/2,
    E* = E / (2 (1 - nu^2)) (Table 1's effective modulus).
    """
    mass = density * 4.0 / 3.0 * np.pi * radius ** 3
    e_star = youngs_modulus / (2.0 * (1.0 - poisson_ratio ** 2))
    return 2.868 * ((0.5 * mass) ** 2 / (0.5 * radius * e_star ** 2 * max(speed, 1e-6))) ** 0.2


def expected_impact_speed(drum_radius, omega, gravity=9.81):
    """A bound on impact speeds in a drum: a fall across the radius or the wall speed."""
    return max(np.sqrt(2.0 * gravity * drum_radius), omega * drum_radius, 0.1)


def fall_speed_bound(drum_radius, omega, gravity=9.81):
    """The fastest a particle starting at rest inside the drum can hit anything (m/s): a fall
    across the diameter, plus the wall speed."""
    return float(np.sqrt(4.0 * gravity * drum_radius) + abs(omega) * drum_radius)


def hertz_wall_overlap_ratio(density, youngs_modulus, poisson_ratio, speed):
    """Deepest overlap over the radius of an undamped Hertz impact of a sphere on a flat wall.

    Energy balance 1/2 m v^2 = 8/15 E* sqrt(R) d^(5/2) with m = 4/3 pi rho R^3 gives
    d / R = (5 pi rho v^2 / (4 E*))^(2/5), the same for every radius; E* = E / (2 (1 - nu^2))
    as the walls use (Table 1's effective modulus with the wall of the particles' material).
    A wall impact overlaps deeper than a pair's at the same speed (m* = m, R* = R).
    """
    e_star = youngs_modulus / (2.0 * (1.0 - poisson_ratio ** 2))
    return float((5.0 * np.pi * density * speed ** 2 / (4.0 * e_star)) ** 0.4)


def auto_time_step(radius, density, youngs_modulus, poisson_ratio, speed):
    """dt = min(0.1 Rayleigh time, 1/20 Hertz collision time at ``speed``); returns (dt, t_R, t_c)."""
    t_r = rayleigh_time(radius, density, youngs_modulus, poisson_ratio)
    t_c = hertz_collision_time(radius, density, youngs_modulus, poisson_ratio, speed)
    return min(RAYLEIGH_FRACTION * t_r, HERTZ_FRACTION * t_c), t_r, t_c
