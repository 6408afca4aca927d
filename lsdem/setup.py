"""Set-up of a run: a case's templates, initial conditions, walls, time step, particle table and law.

Everything here is built from the case alone, before a run folder exists:
``lsdem.run`` (the loop) calls it, and so do the engine decks of ``reference``
(the same packing and time step as ``lsdem run``), ``lsdem.estimate`` (step
counts of ``lsdem run --dry-run``), ``lsdem.study`` and ``bench/``.

    build_templates(case)         one ParticleTemplate per group (groups with the same inputs share one)
    initial_conditions(...)       Particles and State at t = 0 (explicit arrays or the seeded fill)
    particle_table(...)           Particles without positions (what a resumed run rebuilds)
    walls_of(case)                the drum and the flat walls
    time_step(case, templates)    dt ("auto" resolved), the Rayleigh and Hertz times, the impact speed
    material_law(case)            the contact law's parameters
    body_moments(template)        principal moments per unit density

A case that cannot be set up raises RunError, one line naming the case file and key.
"""

import math
import sys
from contextlib import nullcontext
from pathlib import Path

import numpy as np

from . import drum as drums, fill
from .laws import DEFAULT_LAW
from .physics import sphere_mass
from .progress import LiveLine
from .simulation import MaterialLaw, Walls
from .state import Particles, State


class RunError(ValueError):
    """A run that cannot start or continue; the message is one line for the user."""


def case_source(case):
    """"case.toml: " for errors about a case read from a file (nothing for a case built in code)."""
    source = getattr(case, "source", None)
    return f"{source}: " if source and source not in ("<dict>", "<string>") else ""


def build_templates(case):
    """One ParticleTemplate per particle group (groups with the same inputs share one)."""
    from shtools import template as templates
    from shtools.io import load_shape
    from shtools.shape import sphere

    built, index, keys = [], [], {}
    for number, group in enumerate(case.particles):
        key = (group.shape, group.equivalent_diameter)
        if key not in keys:
            try:
                if group.shape_kind == "sphere":
                    template = templates.build_template(sphere(0.5 * group.equivalent_diameter),
                                                        name="sphere", node_count=case.levelset.nodes,
                                                        cells_per_diameter=case.levelset.cells_per_diameter)
                elif group.shape_kind == "template":
                    template = templates.load(group.shape)
                    if group.equivalent_diameter and not math.isclose(
                            template.equivalent_diameter, group.equivalent_diameter, rel_tol=1e-9):
                        raise RunError(f"{case_source(case)}particles[{number}].shape: template {group.shape} has equivalent diameter "
                                       f"{template.equivalent_diameter:.6g} m, not {group.equivalent_diameter}")
                else:
                    shape = load_shape(group.shape)
                    template = templates.build_template(
                        shape, name=Path(group.shape).stem, source=str(group.shape),
                        diameter=group.equivalent_diameter, node_count=case.levelset.nodes,
                        cells_per_diameter=case.levelset.cells_per_diameter)
            except RunError:
                raise
            except ValueError as error:
                raise RunError(f"{case_source(case)}particles[{number}].shape: {error}") from None
            keys[key] = len(built)
            built.append(template)
        index.append(keys[key])
    return built, index


def initial_conditions(case, templates, group_template, rng, progress=False):
    """Particles and State at t = 0 from the case (explicit arrays or the seeded fill).

    progress : show the shape-checked fill's progress on stderr (it can take minutes for a large bed).
    """
    positions, velocities, spins, orientations = [], [], [], []
    fill_groups = []
    for number, group in enumerate(case.particles):
        t = group_template[number]
        if group.explicit:
            arrays = group.arrays()
            positions.append(arrays["positions"])
            velocities.append(arrays["velocities"])
            spins.append(arrays["angular_velocities"])
            orientations.append(arrays["orientations"])
        else:
            fill_groups.append((number, group, t))
            positions.append(None)
            velocities.append(np.zeros((group.count, 3)))
            spins.append(np.zeros((group.count, 3)))
            orientations.append(None)
    if fill_groups:
        if case.drum is None:
            raise RunError(f"{case_source(case)}particles: a group given by count needs a [drum] to be filled into "
                           "(give explicit positions for free-space cases)")
        total = sum(g.count for _, g, _ in fill_groups)
        bound = max(templates[t].bounding_radius for _, _, t in fill_groups)
        # groups are interleaved at random over the sites
        owner = rng.permutation(np.repeat(np.arange(len(fill_groups)), [g.count for _, g, _ in fill_groups]))
        try:
            if all(templates[t].is_sphere for _, _, t in fill_groups):
                sites = fill.lattice_fill(total, bound, case.drum.radius, case.drum.length, rng)
                turns = None
            else:  # bounding spheres would waste most of the drum: check shape against shape
                template_of = np.array([fill_groups[k][2] for k in owner])
                with LiveLine(sys.stderr) if progress else nullcontext() as line:
                    sites, turns = fill.shape_fill(templates, template_of, case.drum.radius, case.drum.length, rng,
                                                   progress=line)
        except fill.FillError as error:
            raise RunError(f"{case_source(case)}particles: {error}") from None
        for k, (number, group, t) in enumerate(fill_groups):
            positions[number] = sites[owner == k]
            orientations[number] = (fill.random_orientations(group.count, rng) if turns is None
                                    else turns[owner == k])
    position = np.ascontiguousarray(np.concatenate(positions), dtype=float)
    quaternion = np.ascontiguousarray(np.concatenate(orientations), dtype=float)
    particles = particle_table(case, templates, group_template, species=(position[:, 0] >= 0).astype(np.int64))
    # angular momentum in the body frame from the world angular velocity
    from .state import rotate_inverse

    omega_body = rotate_inverse(quaternion, np.concatenate(spins))
    state = State(position, np.ascontiguousarray(np.concatenate(velocities), dtype=float), quaternion,
                  np.ascontiguousarray(omega_body * particles.inertia), np.zeros_like(position),
                  np.zeros_like(position))
    return particles, state


def particle_table(case, templates, group_template, species):
    """Particles (template, species, mass, inertia, radii) of the case's groups, in their order; no
    positions, so a resumed run builds it without filling the bed again. species (n,) int."""
    density = case.material.density
    template = np.concatenate([np.full(group.count, group_template[number], dtype=np.int64)
                               for number, group in enumerate(case.particles)])
    mass = np.array([density * templates[t].volume for t in template])
    inertia = np.array([density * body_moments(templates[t]) for t in template])
    radius = np.array([templates[t].equivalent_radius for t in template])
    bound = np.array([templates[t].bounding_radius for t in template])
    species = np.asarray(species, dtype=np.int64)
    if species.shape != template.shape:
        raise RunError(f"{case_source(case)}particles: {len(species)} species for {len(template)} particles")
    return Particles(template, species, mass, inertia, radius, bound)


def walls_of(case):
    """Walls: the drum (cylinder and end plates) where the case has one, and its flat walls."""
    walls = Walls.drum(case.drum.radius, case.drum.length) if case.drum is not None else Walls()
    for k, wall in enumerate(case.walls):
        walls = walls.with_plane(wall.point, wall.normal, -10 - k)
    return walls


def time_step(case, templates):
    """(dt, Rayleigh time, Hertz time, impact speed) for the case (``dt = "auto"`` resolved)."""
    m = case.material
    radius = min(t.equivalent_radius for t in templates)
    omega = case.drum.omega if case.drum else 0.0
    speed = drums.expected_impact_speed(case.drum.radius, omega) if case.drum else 1.0
    dt, t_r, t_c = drums.auto_time_step(radius, m.density, m.youngs_modulus, m.poisson_ratio, speed)
    if m.law != DEFAULT_LAW:
        # the linear law's contact time (two of the smallest bodies, speed-independent) in place
        # of Hertz's, with the same fraction
        t_c = m.contact_law().contact_time(0.5 * sphere_mass(radius, m.density), radius, radius)
        dt = min(drums.RAYLEIGH_FRACTION * t_r, drums.HERTZ_FRACTION * t_c)
    if not case.time.auto_dt:
        dt = float(case.time.dt)
    return dt, t_r, t_c, speed


def body_moments(template):
    """Principal moments (3,) m^5 per unit density. An exact sphere's are one value (the
    quadrature's three differ in their last bits), so the integrator turns it exactly about
    its angular momentum (quaternion.free_rotation)."""
    moments = np.asarray(template.principal_moments, dtype=float)
    return np.full(3, moments.mean()) if template.is_sphere else moments


def material_law(case):
    """The contact law of the case's [material]: MaterialLaw (Table 1's Hertz-Mindlin) or
    lsdem.laws.LinearLaw; each gives the kernels' material vector (``vector()``)."""
    m = case.material
    if m.law != DEFAULT_LAW:
        return m.contact_law()
    return MaterialLaw(m.youngs_modulus, m.poisson_ratio, m.friction, m.rolling_friction,
                       m.damping_normal, m.damping_tangential)
