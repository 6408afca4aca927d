"""A run: case -> templates and initial packing -> settle -> turning drum -> run folder.

The run is a list of scheduled operations around the numba time loop
(HOOMD-style): frames and thermo rows every ``frame_interval``, checkpoints
every ``checkpoint_interval``, progress about once a second. Each
``Simulation.advance`` call runs as many steps as fit before the next
scheduled operation, so there is no per-step Python work.

Settling: ``settle_mode = "time"`` turns the drum after ``settle`` seconds;
``"energy"`` turns it at the first frame where the kinetic energy per
particle is below ``settle_energy`` (J), and after ``settle`` seconds at the
latest. Species are assigned when the drum starts: 0 (blue) for centres at
x < 0, 1 (red) otherwise, as in the paper.

A checkpoint holds the state, the contact slots and the pair list exactly,
so a resumed run continues bit for bit; frames and thermo rows written after
the checkpoint are cut away on resume, never duplicated.
"""

import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from . import drum as drums, fill, provenance
from .case import Case, case_to_toml, load_case
from .simulation import MaterialLaw, Simulation, Walls
from .state import Clock, ContactHistory, Particles, State
from .write import checkpoint as checkpoints
from .write.paraview import ParaviewWriter
from .write.table import ThermoWriter
from .write.trajectory import TrajectoryWriter, template_record


class RunError(ValueError):
    """A run that cannot start or continue; the message is one line for the user."""


# ----------------------------------------------------------------------------- building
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
                        raise RunError(f"particles[{number}].shape: template {group.shape} has equivalent diameter "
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
                raise RunError(f"particles[{number}].shape: {error}") from None
            keys[key] = len(built)
            built.append(template)
        index.append(keys[key])
    return built, index


def initial_conditions(case, templates, group_template, rng):
    """Particles and State at t = 0 from the case (explicit arrays or the seeded fill)."""
    density = case.material.density
    template_ids, positions, velocities, spins, orientations = [], [], [], [], []
    fill_groups = []
    for number, group in enumerate(case.particles):
        t = group_template[number]
        if group.explicit:
            arrays = group.arrays()
            positions.append(arrays["positions"])
            velocities.append(arrays["velocities"])
            spins.append(arrays["angular_velocities"])
            orientations.append(arrays["orientations"])
            template_ids.append(np.full(group.count, t))
        else:
            fill_groups.append((number, group, t))
            template_ids.append(np.full(group.count, t))
            positions.append(None)
            velocities.append(np.zeros((group.count, 3)))
            spins.append(np.zeros((group.count, 3)))
            orientations.append(None)
    if fill_groups:
        if case.drum is None:
            raise RunError("particles: a group given by count needs a [drum] to be filled into "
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
                sites, turns = fill.shape_fill(templates, template_of, case.drum.radius, case.drum.length, rng)
        except fill.FillError as error:
            raise RunError(f"particles: {error}") from None
        for k, (number, group, t) in enumerate(fill_groups):
            positions[number] = sites[owner == k]
            orientations[number] = (fill.random_orientations(group.count, rng) if turns is None
                                    else turns[owner == k])
    template = np.concatenate(template_ids).astype(np.int64)
    position = np.ascontiguousarray(np.concatenate(positions), dtype=float)
    quaternion = np.ascontiguousarray(np.concatenate(orientations), dtype=float)
    mass = np.array([density * templates[t].volume for t in template])
    inertia = np.array([density * templates[t].principal_moments for t in template])
    radius = np.array([templates[t].equivalent_radius for t in template])
    bound = np.array([templates[t].bounding_radius for t in template])
    species = (position[:, 0] >= 0).astype(np.int64)
    particles = Particles(template, species, mass, inertia, radius, bound)
    # angular momentum in the body frame from the world angular velocity
    from .state import rotate_inverse

    omega_body = rotate_inverse(quaternion, np.concatenate(spins))
    state = State(position, np.ascontiguousarray(np.concatenate(velocities), dtype=float), quaternion,
                  np.ascontiguousarray(omega_body * inertia), np.zeros_like(position), np.zeros_like(position))
    return particles, state


def walls_of(case):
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
    if not case.time.auto_dt:
        dt = float(case.time.dt)
    return dt, t_r, t_c, speed


def material_law(case):
    m = case.material
    return MaterialLaw(m.youngs_modulus, m.poisson_ratio, m.friction, m.rolling_friction,
                       m.damping_normal, m.damping_tangential)


# ----------------------------------------------------------------------------- schedule
class Schedule:
    """Step numbers of the scheduled operations."""

    def __init__(self, case, dt):
        self.dt = dt
        self.settle_steps = int(round(case.time.settle / dt))
        self.rotation_steps = int(round(case.time.duration / dt))
        self.frame_every = max(1, int(round(case.output.frame_interval / dt)))
        interval = case.output.checkpoint_interval
        self.checkpoint_every = max(1, int(round(interval / dt))) if interval > 0 else 0
        self.energy_mode = case.time.settle_mode == "energy"
        self.settle_energy = case.time.settle_energy

    def total_steps(self, rotation_start):
        return rotation_start + self.rotation_steps

    def next_multiple(self, step, every):
        return (step // every + 1) * every


class Interrupted(Exception):
    pass


class _Signals:
    """SIGINT/SIGTERM set a flag the loop checks between advance calls."""

    def __init__(self):
        self.received = None

    def __enter__(self):
        self.previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum, frame):
        if self.received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.received = signal.Signals(signum).name

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


class Run:
    """One run folder being written. Use ``Run.start`` or ``Run.resume``, then ``execute``."""

    def __init__(self, case, run_dir, threads=0, quiet=False, command_line=None):
        self.case = case
        self.dir = Path(run_dir)
        self.threads = threads
        self.quiet = quiet
        self.command_line = command_line if command_line is not None else sys.argv

    # -- setup ---------------------------------------------------------------------------------
    def _prepare(self):
        import numba

        if self.threads:
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
        self.templates, self.group_template = build_templates(self.case)
        self.dt, self.t_rayleigh, self.t_hertz, self.impact_speed = time_step(self.case, self.templates)
        self.schedule = Schedule(self.case, self.dt)
        self.walls = walls_of(self.case)
        self.omega_target = self.case.drum.omega if self.case.drum else 0.0

    def _announce(self):
        if self.quiet:
            return
        radius = min(t.equivalent_radius for t in self.templates)
        lines = [f"lsdem: {self.case.n_particles} particles, {len(self.templates)} template(s), "
                 f"nodes {[len(t.nodes) for t in self.templates]}, grids {[t.grid.shape for t in self.templates]}",
                 f"  time step {self.dt:.3e} s = {self.dt / self.t_rayleigh:.3f} of the Rayleigh time "
                 f"{self.t_rayleigh:.3e} s and 1/{self.t_hertz / self.dt:.1f} of the Hertz collision time "
                 f"{self.t_hertz:.3e} s (at {self.impact_speed:.2f} m/s, R = {radius:.3e} m)"]
        if self.case.drum:
            g = float(np.linalg.norm(self.case.time.gravity)) or 9.81
            lines.append(f"  drum R = {self.case.drum.radius} m, L = {self.case.drum.length} m, "
                         f"{self.case.drum.rpm} rpm, Froude number {drums.froude_number(self.omega_target, self.case.drum.radius, g):.4f}")
        s = self.schedule
        lines.append(f"  steps: {s.settle_steps} settling + {s.rotation_steps} turning, a frame every {s.frame_every}")
        print("\n".join(lines), file=sys.stderr, flush=True)

    @classmethod
    def start(cls, case, run_dir, threads=0, quiet=False, command_line=None):
        """A new run folder (which must not hold a run already)."""
        run = cls(case, run_dir, threads, quiet, command_line)
        run.dir.mkdir(parents=True, exist_ok=True)
        if (run.dir / "trajectory.h5").exists() or (run.dir / "checkpoints").exists():
            raise RunError(f"{run.dir} already holds a run; resume it with `lsdem run --resume {run.dir}` "
                           "or choose another --out")
        run._prepare()
        from shtools.io import atomic_write_text

        atomic_write_text(run.dir / "case.toml", case_to_toml(case))
        for k, template in enumerate(run.templates):
            from shtools.template import save

            save(template, run.dir / f"template_{k}.h5")
        seeds = case.seed_sequence()
        run.rng = np.random.default_rng(seeds)
        particles, state = initial_conditions(case, run.templates, run.group_template, run.rng)
        run.particles, run.state = particles, state
        run.clock = Clock(rng_state=run.rng.bit_generator.state)
        run.rotation_start = None if run.schedule.energy_mode else run.schedule.settle_steps
        run.sim = Simulation(run.templates, particles, state, material_law(case), run.walls,
                             gravity=case.time.gravity, dt=run.dt)
        run._open_writers(resume=False)
        run._write_frame()
        return run

    @classmethod
    def resume(cls, run_dir, threads=0, quiet=False, command_line=None):
        """Continue the run in ``run_dir`` from its latest good checkpoint."""
        run_dir = Path(run_dir)
        if not (run_dir / "case.toml").exists():
            raise RunError(f"{run_dir} is not a run folder (no case.toml)")
        case = load_case(run_dir / "case.toml")
        run = cls(case, run_dir, threads, quiet, command_line)
        run._prepare()
        found = checkpoints.load_latest(run_dir)
        if found is None:
            raise RunError(f"{run_dir} has no readable checkpoint to resume from")
        path, clock, state, history, extra = found
        hashes = [t.content_hash for t in run.templates]
        if list(extra.get("template_hashes", [])) != hashes:
            raise RunError(f"{path}: the templates rebuilt from case.toml differ from the run's (different "
                           "shape files or shtools version); cannot continue exactly")
        run.clock = clock
        run.rng = np.random.default_rng(case.seed_sequence())
        run.rng.bit_generator.state = clock.rng_state
        particles, _ = initial_conditions(case, run.templates, run.group_template, np.random.default_rng(0))
        particles.species = np.asarray(extra["species"], dtype=np.int64)
        run.particles, run.state = particles, state
        start = int(extra.get("rotation_start", -1))
        run.rotation_start = None if start < 0 else start
        run.sim = Simulation(run.templates, particles, state, material_law(case), run.walls,
                             gravity=case.time.gravity, dt=run.dt, initialize=False,
                             omega_drum=float(extra["omega_drum"]), drum_angle=clock.drum_angle)
        run.sim.restore_contacts(extra)
        run._open_writers(resume=True)
        if not quiet:
            print(f"lsdem: resuming {run_dir} at step {clock.step} (t = {clock.time:.4f} s) from {path.name}",
                  file=sys.stderr, flush=True)
        return run

    def _open_writers(self, resume):
        records = [template_record(t, file=f"template_{k}.h5") for k, t in enumerate(self.templates)]
        import numba

        self.provenance = provenance.collect(self.command_line, numba.get_num_threads(),
                                             extra={"dt": self.dt, "resumed": resume})
        if resume:
            self.trajectory = TrajectoryWriter.open_existing(self.dir / "trajectory.h5", self.clock.frames)
            self.paraview = ParaviewWriter.open_existing(self.dir, records, self.clock.frames)
            self.thermo = ThermoWriter(self.dir / "thermo.csv")
            self.thermo.truncate(self.clock.step)
        else:
            self.trajectory = TrajectoryWriter(self.dir / "trajectory.h5", self.particles, records)
            self.paraview = ParaviewWriter(self.dir, records)
            self.thermo = ThermoWriter(self.dir / "thermo.csv")
        self._steps_per_second = float("nan")

    # -- operations ----------------------------------------------------------------------------
    def _start_rotation(self):
        x = self.state.position
        self.particles.species = (x[:, 0] >= 0).astype(np.int64)
        self.trajectory.set_species(self.particles.species, rotation_start_time=self.clock.time)
        self.sim.omega_drum = self.omega_target
        self.rotation_start = self.clock.step
        self.clock.rotating = True

    def _write_frame(self):
        contacts = self.sim.contacts() if self.case.output.contacts else None
        self.trajectory.append(self.clock.time, self.state, self.particles.inertia, self.sim.drum_angle, contacts)
        self.paraview.append(self.clock.time, self.state, template=self.particles.template,
                             species=self.particles.species)
        self.clock.frames += 1
        self._write_thermo(contacts if contacts is not None else self.sim.contacts())

    def _write_thermo(self, contacts):
        translational, rotational = self.sim.kinetic_energy()
        wall = contacts["j"] < 0
        ratio = 0.0
        if len(contacts["i"]):
            ratio = float(np.max(contacts["overlap"] / self.particles.radius[contacts["i"]]))
        self.thermo.write(step=self.clock.step, time=self.clock.time, kinetic_translational=translational,
                          kinetic_rotational=rotational, contacts=int(np.count_nonzero(~wall)),
                          wall_contacts=int(np.count_nonzero(wall)), max_overlap_ratio=ratio,
                          steps_per_second=self._steps_per_second)
        self._last_overlap_ratio = ratio

    def _checkpoint(self):
        self.clock.drum_angle = self.sim.drum_angle
        self.clock.rng_state = self.rng.bit_generator.state
        extra = dict(self.sim.contact_arrays())
        extra.update(species=self.particles.species, omega_drum=self.sim.omega_drum,
                     rotation_start=-1 if self.rotation_start is None else self.rotation_start,
                     template_hashes=[t.content_hash for t in self.templates], dt=self.dt)
        checkpoints.save_checkpoint(self.dir, self.clock, self.state, ContactHistory.empty(), extra,
                                    keep=self.case.output.checkpoints_kept)

    def _check_health(self):
        s = self.state
        bad = ~np.all(np.isfinite(s.position), axis=1) | ~np.all(np.isfinite(s.velocity), axis=1)
        if bad.any():
            raise RunError(f"step {self.clock.step}: non-finite position or velocity of particles "
                           f"{np.flatnonzero(bad)[:5].tolist()}: the time step ({self.dt:.3g} s) is probably too "
                           "large for the stiffness; the last good checkpoint is kept")
        if self.case.drum is not None:
            r = np.hypot(s.position[:, 0], s.position[:, 1])
            out = (r > self.case.drum.radius + self.particles.bounding_radius) | (
                np.abs(s.position[:, 2]) > 0.5 * self.case.drum.length + self.particles.bounding_radius)
            if out.any():
                raise RunError(f"step {self.clock.step}: particles {np.flatnonzero(out)[:5].tolist()} left the drum "
                               "(time step too large, or overlapping initial positions)")

    def total_steps(self):
        if self.rotation_start is None:  # energy mode, not yet turning
            return self.schedule.total_steps(self.schedule.settle_steps)
        return self.schedule.total_steps(self.rotation_start)

    def _progress(self, wall_start, steps_done, final=False):
        if self.quiet:
            return
        total = self.total_steps()
        rate = self._steps_per_second
        eta = (total - self.clock.step) / rate if rate and rate == rate and rate > 0 else float("nan")
        phase = "turning" if self.clock.rotating else "settling"
        line = (f"t = {self.clock.time:8.4f} s  step {self.clock.step}/{total}  {phase}  "
                f"{rate:8.0f} steps/s  {rate * self.particles.count:10.3g} particle-steps/s  ETA {eta:6.0f} s")
        end = "\n" if final or not sys.stderr.isatty() else "\r"
        print(line, file=sys.stderr, end=end, flush=True)

    # -- the loop ------------------------------------------------------------------------------
    def execute(self):
        """Run to the end (or to a signal). Returns "completed" or "interrupted"."""
        s = self.schedule
        wall_start = time.perf_counter()
        last_report = wall_start
        recent_rate = None
        status = "completed"
        self._announce()
        with _Signals() as signals:
            while self.clock.step < self.total_steps():
                step = self.clock.step
                targets = [self.total_steps(), s.next_multiple(step, s.frame_every)]
                if s.checkpoint_every:
                    targets.append(s.next_multiple(step, s.checkpoint_every))
                if self.rotation_start is not None and not self.clock.rotating and self.rotation_start > step:
                    targets.append(self.rotation_start)
                # keep each call near a second of wall time so progress and signals stay responsive
                cap = max(1, int(recent_rate)) if recent_rate else 50
                target = min(min(targets), step + cap)
                began = time.perf_counter()
                with provenance.phase(self.provenance, "time loop"):
                    self.sim.advance(target - step)
                elapsed = time.perf_counter() - began
                rate = (target - step) / max(elapsed, 1e-9)
                recent_rate = rate if recent_rate is None else 0.7 * recent_rate + 0.3 * rate
                self._steps_per_second = recent_rate
                self.clock.step = target
                self.clock.time = target * self.dt
                self._check_health()
                if not self.clock.rotating and self.rotation_start is not None and target >= self.rotation_start:
                    self._start_rotation()
                if target % s.frame_every == 0 or target == self.total_steps():
                    if not self.clock.rotating and self.rotation_start is None:
                        ke = sum(self.sim.kinetic_energy()) / self.particles.count
                        if ke < s.settle_energy or target >= s.settle_steps:
                            self._start_rotation()
                    with provenance.phase(self.provenance, "output"):
                        self._write_frame()
                if s.checkpoint_every and target % s.checkpoint_every == 0:
                    with provenance.phase(self.provenance, "checkpoints"):
                        self._checkpoint()
                now = time.perf_counter()
                if now - last_report > 1.0:
                    self._progress(wall_start, target)
                    last_report = now
                if signals.received:
                    self._checkpoint()
                    status = "interrupted"
                    break
        if status == "completed":
            self._checkpoint()
        self._progress(wall_start, self.clock.step, final=True)
        self.close(status)
        if status == "interrupted" and not self.quiet:
            print(f"lsdem: {signals.received} at step {self.clock.step} (t = {self.clock.time:.4f} s); checkpoint "
                  f"written. Resume with: lsdem run --resume {self.dir}", file=sys.stderr, flush=True)
        return status

    def close(self, status="completed"):
        for writer in (self.trajectory, self.thermo):
            writer.close()
        provenance.finish(self.provenance, status)
        provenance.write(self.dir, self.provenance)
