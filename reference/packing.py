"""lsdem's own seeded initial packing, so every engine starts from the same particles.

:func:`initial_packing` builds the case's templates and initial conditions exactly
as ``lsdem run`` does (``lsdem.setup.build_templates`` and
``lsdem.setup.initial_conditions`` with the case's SeedSequence), and returns plain
arrays for the deck writers.
"""

from dataclasses import dataclass

import numpy as np

from .errors import ReferenceError


@dataclass
class Packing:
    """Particles at t = 0 (SI units, world frame).

    position (N, 3) m; quaternion (N, 4) (w, x, y, z) body -> world; velocity (N, 3) m/s;
    angular_velocity (N, 3) rad/s; radius (N,) volume-equivalent m; bounding_radius (N,) m;
    mass (N,) kg; inertia (N, 3) principal moments kg m^2; template (N,) index into
    ``templates`` (shtools ParticleTemplate, principal frame); dt, t_rayleigh, t_hertz (s):
    lsdem's time step for the case and the two times it is a fraction of.
    """

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    radius: np.ndarray
    bounding_radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    template: np.ndarray
    templates: list
    dt: float
    t_rayleigh: float
    t_hertz: float

    @property
    def count(self):
        return len(self.radius)


def initial_packing(case):
    """The t = 0 packing lsdem would start ``case`` from (identical arrays)."""
    from lsdem import setup
    from lsdem.state import rotate

    try:
        templates, group_template = setup.build_templates(case)
        rng = np.random.default_rng(case.seed_sequence())
        particles, state = setup.initial_conditions(case, templates, group_template, rng)
        dt, t_r, t_c, _ = setup.time_step(case, templates)
    except setup.RunError as error:
        raise ReferenceError(f"{case.source}: {error}") from None
    omega_body = state.angular_momentum / particles.inertia
    return Packing(position=state.position.copy(), quaternion=state.quaternion.copy(),
                   velocity=state.velocity.copy(), angular_velocity=rotate(state.quaternion, omega_body),
                   radius=particles.radius.copy(), bounding_radius=particles.bounding_radius.copy(),
                   mass=particles.mass.copy(), inertia=particles.inertia.copy(),
                   template=particles.template.copy(), templates=templates, dt=float(dt),
                   t_rayleigh=float(t_r), t_hertz=float(t_c))
