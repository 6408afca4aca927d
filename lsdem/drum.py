"""Drum and time-step figures printed at the start of a run (SI units; rpm at the edge).

The formulas themselves (E*, the Rayleigh and Hertz times, the Froude number) are
lsdem.physics'; ``froude_number`` and ``rayleigh_time`` are its, named here as well because
the run set-up reads them from this module.
"""

import numpy as np

from .physics import effective_modulus, froude_number, hertz_contact_time, rayleigh_time, sphere_mass

__all__ = ["RAYLEIGH_FRACTION", "HERTZ_FRACTION", "omega_from_rpm", "froude_number", "rayleigh_time",
           "hertz_collision_time", "expected_impact_speed", "fall_speed_bound", "hertz_wall_overlap_ratio",
           "auto_time_step"]

RAYLEIGH_FRACTION = 0.1
HERTZ_FRACTION = 1.0 / 20.0


def omega_from_rpm(rpm):
    """Angular speed (rad/s) of a drum turning at ``rpm``."""
    return 2.0 * np.pi * rpm / 60.0


def hertz_collision_time(radius, density, youngs_modulus, poisson_ratio, speed):
    """Duration (s) of an undamped Hertz impact of two equal spheres at relative ``speed``.

    t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) (physics.hertz_contact_time) with m* = m/2, R* = R/2,
    E* = E / (2 (1 - nu^2)) (Table 1's effective modulus); speeds below 1e-6 m/s count as 1e-6.
    """
    mass = sphere_mass(radius, density)
    e_star = effective_modulus(youngs_modulus, poisson_ratio)
    return hertz_contact_time(0.5 * mass, 0.5 * radius, e_star, max(speed, 1e-6))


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
    e_star = effective_modulus(youngs_modulus, poisson_ratio)
    return float((5.0 * np.pi * density * speed ** 2 / (4.0 * e_star)) ** 0.4)


def auto_time_step(radius, density, youngs_modulus, poisson_ratio, speed):
    """dt = min(0.1 Rayleigh time, 1/20 Hertz collision time at ``speed``); returns (dt, t_R, t_c)."""
    t_r = rayleigh_time(radius, density, youngs_modulus, poisson_ratio)
    t_c = hertz_collision_time(radius, density, youngs_modulus, poisson_ratio, speed)
    return min(RAYLEIGH_FRACTION * t_r, HERTZ_FRACTION * t_c), t_r, t_c
