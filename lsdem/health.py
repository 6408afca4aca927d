"""Health checks of a run: stop it, with the likely cause, before a bad state is written.

After every ``advance`` call, before any frame, thermo row or checkpoint of
that state is written, ``Health.check`` raises RunError (naming the step, the
particles and the likely cause; the loop keeps the last good checkpoint) on:

  * a non-finite value in the state;
  * a particle outside the drum or behind a flat wall;
  * an overlap deeper than the run's overlap limit (see overlap_limit) of the
    smaller radius of the pair;
  * a rise of the mechanical energy (kinetic + gravitational + Hertz elastic)
    since the previous check beyond what the turning drum can supply (ten times
    the bed's weight carried at the wall speed) plus ENERGY_TOLERANCE of the
    energy scale. Contacts, friction and damping only take energy out, so a
    rise beyond that is the integrator gaining energy: a time step too large
    for the stiffness.

The same checks run on the state at t = 0 (and on the state a run resumes
from), where the causes named are the initial positions and velocities.
"""

import numpy as np

from . import drum as drums
from .physics import effective_modulus, sphere_mass
from .setup import RunError, case_source

OVERLAP_LIMIT = 0.10
"""Deepest overlap accepted at the start and where no impact speed is known, as a fraction of
the smaller volume-equivalent radius of the pair."""
OVERLAP_MARGIN = 2.0
"""Overlaps up to this many times the Hertz overlap of a wall impact at the run's speed bound are
accepted (a pile landing on one particle compresses it beyond a single impact)."""
OVERLAP_CEILING = 0.5
"""No overlap beyond half the smaller radius is accepted, whatever the speeds."""
ENERGY_TOLERANCE = 0.05
"""Rise of the mechanical energy between two health checks accepted beyond the drum's supply,
as a fraction of the energy scale (kinetic + elastic energy + every particle falling one diameter)."""


def overlap_limit(case):
    """(limit, speed): the deepest overlap a healthy run can reach, over the smaller radius, and
    the speed bound (m/s) it comes from (0 where none is known).

    A fixed 10 % stops sound runs of soft particles: at the paper's E = 1e7 Pa a sphere falling
    1.4 m/s onto the wall overlaps 10.4 % of its radius (a 2000-sphere fill of the paper's drum
    reached 10.5 % at dt = 1/22 of the Hertz time, and the same at a quarter of the time step).
    So the limit is OVERLAP_MARGIN times the Hertz wall-impact overlap at the fastest speed a
    particle can reach, a fall across the drum plus the wall speed plus the fastest initial
    velocity, and never below OVERLAP_LIMIT nor above OVERLAP_CEILING. Without a drum no
    fall is bounded, and only the initial velocities count.
    """
    m = case.material
    speed = fastest_initial_speed(case)
    if case.drum is not None:
        g = float(np.linalg.norm(case.time.gravity))
        speed += drums.fall_speed_bound(case.drum.radius, case.drum.omega, g)
    if speed == 0.0:
        return OVERLAP_LIMIT, 0.0
    if m.law == "linear":
        # the undamped linear wall impact: delta = v sqrt(m / k_n), over R. With k_n = E R that is
        # v sqrt(4 pi rho / (3 E)) for every radius; a given k_n presses the smallest body deepest
        # relative to its radius (a group without a diameter keeps its file's size: 1 mm stands in)
        diameters = [g.equivalent_diameter for g in case.particles if g.equivalent_diameter]
        radius = 0.5 * min(diameters) if diameters else 1e-3
        k_n = float(linear_normal_stiffness(case, radius, np.inf))
        ratio = OVERLAP_MARGIN * speed * np.sqrt(sphere_mass(radius, m.density) / k_n) / radius
    else:
        ratio = OVERLAP_MARGIN * drums.hertz_wall_overlap_ratio(m.density, m.youngs_modulus, m.poisson_ratio, speed)
    return min(max(OVERLAP_LIMIT, ratio), OVERLAP_CEILING), speed


def fastest_initial_speed(case):
    """The largest explicit initial speed of the case's particles (m/s; 0 where none is given)."""
    fastest = 0.0
    for group in case.particles:
        if group.velocities is not None:
            fastest = max(fastest, float(np.max(np.linalg.norm(np.asarray(group.velocities, float), axis=1))))
    return fastest


class Health:
    """The health checks of one run, and the energy they saw last.

    Built once the run's time step is known; ``check`` takes the run's live
    objects (they are replaced when a run starts again from step 0).
    """

    def __init__(self, case, templates, dt, t_rayleigh, t_hertz, overlap_limit, omega_target):
        self.case, self.templates = case, templates
        self.dt, self.t_rayleigh, self.t_hertz = dt, t_rayleigh, t_hertz
        self.overlap_limit = overlap_limit
        self.omega_target = omega_target
        self.previous = None  # (step, mechanical energy, energy scale) at the last check

    def check(self, sim, state, particles, clock, last_checkpoint, initial=False):
        """Raise RunError when the run diverged, before its state is written (see the module notes).

        Checks, in this order: non-finite values; particles outside the drum or
        behind a flat wall; an overlap deeper than the run's overlap limit of the
        smaller radius (OVERLAP_LIMIT at step 0); a rise of the mechanical energy
        (kinetic + gravitational + elastic) since the last check beyond what the turning drum can supply.
        """
        s, p = state, particles

        def diverged(initial, text, cause):
            return _divergence(self.case, clock, last_checkpoint, initial, text, cause)

        ids = lambda mask: _first(np.flatnonzero(mask))  # noqa: E731
        names = [k for k in ("position", "velocity", "quaternion", "angular_momentum", "force", "torque")
                 if not np.all(np.isfinite(getattr(s, k)))]
        if names:
            bad = np.zeros(p.count, dtype=bool)
            for k in names:
                bad |= ~np.all(np.isfinite(getattr(s, k)), axis=1)
            raise diverged(initial, f"non-finite {', '.join(names)} of particle(s) {ids(bad)}",
                           self.time_step_cause(more=self.template_cause()))
        speed = self.initial_speed_cause()
        if self.case.drum is not None:
            drum = self.case.drum
            r = np.hypot(s.position[:, 0], s.position[:, 1])
            out = (r > drum.radius + p.bounding_radius) | (np.abs(s.position[:, 2]) > 0.5 * drum.length + p.bounding_radius)
            if out.any():
                k = int(np.flatnonzero(out)[0])
                raise diverged(initial, f"particle(s) {ids(out)} left the drum (particle {k} at {r[k]:.4g} m "
                               f"from the axis, z = {s.position[k, 2]:.4g} m; the drum has R = {drum.radius} m, "
                               f"L = {drum.length} m)",
                               ("the initial positions lie outside the drum" if initial else
                                self.time_step_cause("the speeds", speed)))
        for w, wall in enumerate(self.case.walls):
            depth = (s.position - np.asarray(wall.point)) @ np.asarray(wall.normal)
            behind = depth < -p.bounding_radius
            if behind.any():
                raise diverged(initial, f"particle(s) {ids(behind)} passed through the flat wall walls[{w}]",
                               ("the initial positions lie behind it" if initial else
                                self.time_step_cause("the speeds", speed)))
        contacts = sim.contacts()
        if len(contacts["i"]):
            i, j = contacts["i"], contacts["j"]
            smaller = np.where(j >= 0, np.minimum(p.radius[i], p.radius[np.maximum(j, 0)]), p.radius[i])
            ratio = contacts["overlap"] / smaller
            worst = int(np.argmax(ratio))
            # at step 0 nothing has hit anything yet: only the fixed limit applies (a resumed
            # run's state may hold the overlaps of impacts)
            limit = OVERLAP_LIMIT if clock.step == 0 else self.overlap_limit
            if ratio[worst] > limit:
                deep = ratio > limit
                partner = f"particle {int(j[worst])}" if j[worst] >= 0 else _wall_name(int(j[worst]))
                text = (f"particle {int(i[worst])} overlaps {partner} by {100 * ratio[worst]:.3g}% of the smaller "
                        f"radius (limit {100 * limit:.3g}%; {int(np.count_nonzero(deep))} contact(s) beyond it, "
                        f"particles {_first(np.unique(np.concatenate([i[deep], j[deep][j[deep] >= 0]])))})")
                cause = ("the initial positions overlap" + self.template_cause() if initial else
                         self.time_step_cause(more=", or the stiffness too low for the impact speeds"
                                              + speed + self.template_cause()))
                raise diverged(initial, text, cause)
        energy = mechanical_energy(self.case, sim, state, particles, contacts)
        if not np.isfinite(energy):
            raise diverged(initial, "non-finite energy", self.time_step_cause(more=self.template_cause()))
        if self.previous is not None and not initial:
            step0, energy0, scale0 = self.previous
            seconds = (clock.step - step0) * self.dt
            supply = drum_power(self.case, sim, particles) * seconds
            allowance = supply + ENERGY_TOLERANCE * scale0
            if energy - energy0 > allowance:
                speed_now = np.linalg.norm(s.velocity, axis=1)
                fast = speed_now > 0.5 * speed_now.max()
                raise diverged(
                    initial,
                    f"the energy (kinetic + gravitational + elastic) rose from {energy0:.4g} J at step {step0} to "
                    f"{energy:.4g} J, {energy - energy0:.3g} J more than the drum can supply ({supply:.3g} J) plus "
                    f"{100 * ENERGY_TOLERANCE:g}% of the energy scale; fastest particle(s) {ids(fast)}",
                    self.time_step_cause(more=self.template_cause()))
        self.previous = (clock.step, energy, energy_scale(self.case, sim, particles, contacts, self.omega_target))

    def time_step_cause(self, what="the stiffness", more=""):
        """The likely cause: "the time step ... is probably too large for <what>" + more + a hint."""
        m = self.case.material
        chosen = "the time step" if self.case.time.auto_dt else "the time step (time.dt)"
        ratio = self.t_hertz / self.dt
        law = "Hertz" if m.law == "hertz-mindlin" else "linear-law"
        share = (f"1/{ratio:.3g} of the {law} collision time" if ratio >= 1 else
                 f"{1 / ratio:.3g} times the {law} collision time")
        text = (f"{chosen} {self.dt:.3g} s ({share} {self.t_hertz:.3g} s, {self.dt / self.t_rayleigh:.3g} of the "
                f"Rayleigh time) is probably too large for {what} (E = {m.youngs_modulus:.3g} Pa){more}")
        if not self.case.time.auto_dt:
            text += '; try time.dt = "auto"'
        return text

    def template_cause(self):
        shaped = [t.name for t in self.templates if not t.is_sphere]
        return f", or a bad template ({', '.join(shaped)}: check its level set and nodes)" if shaped else ""

    def initial_speed_cause(self):
        fastest = fastest_initial_speed(self.case)
        return f", or the initial velocities are too high (up to {fastest:.4g} m/s)" if fastest else ""


def kept(last_checkpoint):
    """What a stopped run leaves to resume from, for its error message."""
    if last_checkpoint is None:
        return "no checkpoint was written yet"
    return f"the last good checkpoint (step {last_checkpoint}) is kept"


def _divergence(case, clock, last_checkpoint, initial, text, cause):
    if initial and clock.step:
        where = f"at step {clock.step}, the state the run resumed from"
        tail = kept(last_checkpoint)
    elif initial:
        where = f"{case_source(case)}at the start (t = 0)"
        tail = "nothing was written" if last_checkpoint is None else f"{kept(last_checkpoint)}"
    else:
        where = f"at step {clock.step} (t = {clock.time:.6g} s)"
        tail = f"{kept(last_checkpoint)} and this step's frame was not written"
    return RunError(f"{where}: {text}: {cause}; {tail}")


def mechanical_energy(case, sim, state, particles, contacts):
    """Kinetic + gravitational (relative to the origin) + Hertz elastic energy of the contacts, J."""
    translational, rotational = sim.kinetic_energy()
    p = particles
    potential = -float(np.sum(p.mass * (state.position @ np.asarray(case.time.gravity, float))))
    return translational + rotational + potential + elastic_energy(case, particles, contacts)


def elastic_energy(case, particles, contacts):
    """Elastic energy of the contacts' normal springs, J (a wall as a sphere of infinite radius):
    Table 1's Hertz potential 8/15 E* sqrt(R*) delta^2.5, or the linear law's 1/2 k_n delta^2."""
    if not len(contacts["i"]):
        return 0.0
    p = particles
    i, j = contacts["i"], contacts["j"]
    ri = p.radius[i]
    rj = p.radius[np.maximum(j, 0)]
    delta = np.maximum(contacts["overlap"], 0.0)
    if case.material.law == "linear":
        return float(np.sum(0.5 * linear_normal_stiffness(case, ri, np.where(j >= 0, rj, np.inf)) * delta ** 2))
    reduced = np.where(j >= 0, ri * rj / (ri + rj), ri)  # a wall: infinite radius
    e_star = effective_modulus(case.material.youngs_modulus, case.material.poisson_ratio)
    return float(np.sum(8.0 / 15.0 * e_star * np.sqrt(reduced) * delta ** 2.5))


def linear_normal_stiffness(case, radius_a, radius_b):
    """k_n (N/m) of the linear law's contacts between radii radius_a and radius_b (arrays, m; a
    wall inf), as kernels.linear_law.stiffness derives it (or the given normal_stiffness)."""
    law = case.material.contact_law()
    radius_a = np.asarray(radius_a, float)
    if law.normal_stiffness is not None:
        return np.full(radius_a.shape, law.normal_stiffness)
    radius_b = np.where(np.isinf(radius_b), radius_a, radius_b)  # YADE's wall: the particle's radius
    return 2.0 * law.youngs_modulus * radius_a * radius_b / (radius_a + radius_b)


def energy_scale(case, sim, particles, contacts, omega_target):
    """What a legitimate step-to-step energy change is measured against (J)."""
    p = particles
    g = float(np.linalg.norm(case.time.gravity))
    translational, rotational = sim.kinetic_energy()
    drop = float(np.sum(p.mass * g * 2.0 * p.radius))  # every particle falling one diameter
    wall = 0.0
    if case.drum is not None:
        wall = 0.5 * float(np.sum(p.mass)) * (abs(omega_target) * case.drum.radius) ** 2
    floor = 0.5 * float(np.sum(p.mass)) * 1e-6 ** 2  # (1 um/s)^2: at rest without gravity
    return translational + rotational + elastic_energy(case, particles, contacts) + drop + wall + floor


def drum_power(case, sim, particles):
    """An upper bound (W) of the power the turning drum can feed into the bed: ten times the
    whole weight (and centripetal load) carried at the wall speed."""
    if case.drum is None or not sim.omega_drum:
        return 0.0
    g = float(np.linalg.norm(case.time.gravity))
    omega, radius = abs(sim.omega_drum), case.drum.radius
    return 10.0 * float(np.sum(particles.mass)) * (g + omega ** 2 * radius) * omega * radius


def _first(indices, limit=5):
    indices = [int(k) for k in indices]
    return str(indices[:limit])[:-1] + (f", ... ({len(indices)} in all)]" if len(indices) > limit else "]")


def _wall_name(j):
    if j in (-1, -2, -3):
        return {-1: "the drum wall", -2: "the drum's end plate at z = -L/2", -3: "the drum's end plate at z = +L/2"}[j]
    return f"the flat wall walls[{-10 - j}]"
