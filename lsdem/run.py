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
the checkpoint are cut away on resume, never duplicated. A run killed before
its first checkpoint, or whose trajectory a crash damaged, is started again
from step 0 by ``Run.resume`` (its case.toml holds the seed, so a
deterministic run writes the same frames again). A newest checkpoint that
fails its sha256 is named on stderr and passed over for the one before it;
with none good the resume refuses, before anything in the folder is changed.
While a run writes its folder it holds RUN/run.lock (see lsdem.lock): a second
`lsdem run` on the folder refuses.

Before anything is written, ``Run.start`` checks that the output folder can
be written (a real probe file: root ignores permission bits), that its disk
can hold at least the start of the run, and that the initial state is
healthy; so a case that cannot run leaves no run folder behind.

HEALTH. After every ``advance`` call, before any frame, thermo row or
checkpoint of that state is written, the run stops (RunError, naming the
step, the particles and the likely cause; the last good checkpoint is kept)
on: a non-finite value in the state; a particle outside the drum or behind a
flat wall; an overlap deeper than the run's overlap limit (see overlap_limit) of
the smaller radius of the pair; or a rise of the mechanical energy (kinetic +
gravitational + Hertz elastic) since the previous check beyond what the turning drum can supply
(ten times the bed's weight carried at the wall speed) plus ENERGY_TOLERANCE
of the energy scale. Contacts, friction and damping only take energy out,
so a rise beyond that is the integrator gaining energy: a time step too large
for the stiffness. A failed write (a full disk) stops the run the same way,
with the previous checkpoint intact. No contact is dropped for want of scratch
space: ``Simulation.advance`` runs such steps again with more; each growth is
said on stderr and kept in provenance.json (``contact_scratch``).
"""

import math
import os
import re
import signal
import sys
import tempfile
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np

from . import drum as drums, fill, provenance
from .case import Case, case_to_toml, load_case
from .lock import RunLock
from .progress import LiveLine
from .simulation import MaterialLaw, Simulation, Walls
from .state import Clock, Particles, State
from .write import checkpoint as checkpoints, faults
from .write.paraview import ParaviewWriter
from .write.table import ThermoWriter
from .write.trajectory import TrajectoryError, TrajectoryWriter, template_record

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


class RunError(ValueError):
    """A run that cannot start or continue; the message is one line for the user."""


# ----------------------------------------------------------------------------- building
def _source(case):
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
                        raise RunError(f"{_source(case)}particles[{number}].shape: template {group.shape} has equivalent diameter "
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
                raise RunError(f"{_source(case)}particles[{number}].shape: {error}") from None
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
            raise RunError(f"{_source(case)}particles: a group given by count needs a [drum] to be filled into "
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
            raise RunError(f"{_source(case)}particles: {error}") from None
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
        raise RunError(f"{_source(case)}particles: {len(species)} species for {len(template)} particles")
    return Particles(template, species, mass, inertia, radius, bound)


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
    ratio = OVERLAP_MARGIN * drums.hertz_wall_overlap_ratio(m.density, m.youngs_modulus, m.poisson_ratio, speed)
    return min(max(OVERLAP_LIMIT, ratio), OVERLAP_CEILING), speed


def fastest_initial_speed(case):
    """The largest explicit initial speed of the case's particles (m/s; 0 where none is given)."""
    fastest = 0.0
    for group in case.particles:
        if group.velocities is not None:
            fastest = max(fastest, float(np.max(np.linalg.norm(np.asarray(group.velocities, float), axis=1))))
    return fastest


def body_moments(template):
    """Principal moments (3,) m^5 per unit density. An exact sphere's are one value (the
    quadrature's three differ in their last bits), so the integrator turns it exactly about
    its angular momentum (quaternion.free_rotation)."""
    moments = np.asarray(template.principal_moments, dtype=float)
    return np.full(3, moments.mean()) if template.is_sphere else moments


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
        self.last_checkpoint = None  # step of the newest checkpoint this run folder holds
        self._signals = None  # installed by start/resume, restored when execute ends
        self._energy = None  # (step, mechanical energy) at the last health check
        self._lock = RunLock(self.dir)  # held from the folder's creation or resume until close
        # provenance.json's record of the contact scratch (Simulation.scratch_growths): its rows at
        # the end, and each growth with the steps that were run again
        self.contact_scratch = {"rows": None, "growths": []}

    # -- setup ---------------------------------------------------------------------------------
    def _prepare(self):
        import numba

        if self.threads:
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
        self.templates, self.group_template = build_templates(self.case)
        self.dt, self.t_rayleigh, self.t_hertz, self.impact_speed = time_step(self.case, self.templates)
        self.overlap_limit, self.speed_bound = overlap_limit(self.case)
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
        if self.speed_bound:
            lines.append(f"  health: overlaps up to {100 * self.overlap_limit:.3g}% of the smaller radius "
                         f"({OVERLAP_MARGIN:g} x a Hertz wall impact at {self.speed_bound:.3g} m/s, the speed bound)")
        lines.append(f"  steps: {s.settle_steps} settling + {s.rotation_steps} turning, a frame every {s.frame_every}")
        print("\n".join(lines), file=sys.stderr, flush=True)

    def _say(self, text):
        if not self.quiet:
            print(f"lsdem: {text}", file=sys.stderr, flush=True)

    @classmethod
    def start(cls, case, run_dir, threads=0, quiet=False, command_line=None):
        """A new run folder (which must not hold a run already).

        Everything that can fail on the case (templates, the fill, overlapping
        or escaping initial positions, a folder that cannot be written, too
        little free space) fails before the folder is created or written to.
        """
        run = cls(case, run_dir, threads, quiet, command_line)
        with run._guard():
            check_new_run_folder(run.dir)
            run._prepare()
            run._initialize()
            run._check_space()
            run._create()
        return run

    @contextmanager
    def _guard(self):
        """SIGINT/SIGTERM from here on only set a flag: a signal during the set-up is acted on by
        ``execute`` (a checkpoint, then exit), not lost in the middle of writing the folder."""
        self._signals = _Signals().__enter__()
        try:
            yield
        except BaseException as error:
            self._signals.__exit__()
            self._signals = None
            self._lock.release()
            if isinstance(error, MemoryError):
                raise RunError(f"{self.dir}: not enough memory to set up the run ({error or 'MemoryError'}); "
                               "check the particle count and [levelset] sizes") from None
            raise

    def _initialize(self):
        """State at t = 0, in memory only (the seeded fill draws from the case's SeedSequence)."""
        case = self.case
        self.rng = np.random.default_rng(case.seed_sequence())
        particles, state = initial_conditions(case, self.templates, self.group_template, self.rng,
                                              progress=not self.quiet)
        self.particles, self.state = particles, state
        self.clock = Clock(rng_state=self.rng.bit_generator.state)
        self.rotation_start = None if self.schedule.energy_mode else self.schedule.settle_steps
        self.sim = Simulation(self.templates, particles, state, material_law(case), self.walls,
                              gravity=case.time.gravity, dt=self.dt)
        self.contact_scratch["growths"].clear()
        self._report_scratch(0, 0)
        self._energy = None
        self._check_health(initial=True)

    def _create(self, restart=False):
        """Write the run folder: case.toml, templates, the writers and frame 0.

        restart : the folder holds a run that never reached a checkpoint (or whose
            trajectory was damaged); its outputs are replaced, its case.toml kept.
        """
        self.dir.mkdir(parents=True, exist_ok=True)
        if not restart:
            self._take_lock()
            check_new_run_folder(self.dir)  # again: another run may have taken the folder since the first check
        from shtools.io import atomic_write_text
        from shtools.template import save

        if restart:
            for _, path in checkpoints.list_checkpoints(self.dir):  # an abandoned timeline
                path.unlink()
            (self.dir / "thermo.csv").unlink(missing_ok=True)  # ThermoWriter would continue it
        else:
            atomic_write_text(self.dir / "case.toml", case_to_toml(self.case))
        for k, template in enumerate(self.templates):
            save(template, self.dir / f"template_{k}.h5")
        faults.point("run.start", self.dir)
        self._open_writers(resume=False)
        self._write_frame()

    def _report_scratch(self, first_step, last_step):
        """Say once for each growth of the contact scratch since the last report (a contact search
        in steps first_step .. last_step found more nodes than it held; those steps were run again
        with more, so no contact was dropped), and keep it for provenance.json."""
        growths = self.contact_scratch["growths"]
        for before, after, dropped in self.sim.scratch_growths[len(growths):]:
            where = f"step {first_step}" if first_step == last_step else f"steps {first_step}-{last_step}"
            self._say(f"contact scratch grown to {after} nodes at {where} ({dropped} penetrating nodes did not "
                      f"fit its {before} rows: run again from the same state, so no contact was dropped)")
            growths.append({"first_step": first_step, "last_step": last_step, "rows_before": before,
                            "rows": after, "nodes_that_did_not_fit": dropped})
        self.contact_scratch["rows"] = self.sim.contact_capacity

    def _check_space(self):
        """Fail before writing when the disk cannot hold the start of the run; warn when it cannot hold it all."""
        probe = _existing_ancestor(self.dir)
        try:
            stats = os.statvfs(probe)
        except OSError:
            return
        free = stats.f_bavail * stats.f_frsize
        n = self.particles.count
        templates = sum(_template_bytes(t) for t in self.templates)
        state = sum(np.asarray(getattr(self.state, k)).nbytes for k in self.state.__dataclass_fields__)
        checkpoint = state + sum(np.asarray(v).nbytes for v in self.sim.contact_arrays().values())
        frame = n * 13 * 8 + 4 * 8 * 8 * n  # trajectory arrays plus a few contacts a particle
        picture = n * 162 * 12 + n * 320 * 4 * 8  # a VTP frame, uncompressed
        start = templates + 2 * checkpoint + 2 * (frame + picture)
        s = self.schedule
        frames = (s.settle_steps + s.rotation_steps) // s.frame_every + 2
        whole = templates + (self.case.output.checkpoints_kept + 1) * checkpoint + frames * (frame + picture)
        if free < start:
            raise RunError(f"--out {self.dir}: {_megabytes(free)} free on its disk, and the run needs about "
                           f"{_megabytes(start)} to start (about {_megabytes(whole)} in all); free some space "
                           "or choose another --out")
        if free < whole:
            self._say(f"warning: {_megabytes(free)} free on the disk of {self.dir}, and the run may write about "
                      f"{_megabytes(whole)}; it stops with its last checkpoint kept if the disk fills")

    @classmethod
    def resume(cls, run_dir, threads=0, quiet=False, command_line=None):
        """Continue the run in ``run_dir`` from its latest good checkpoint.

        A run killed before its first checkpoint (or whose trajectory a crash
        damaged) is started again from step 0 from its case.toml: a
        deterministic run then writes the same frames again.
        """
        run_dir = Path(run_dir)
        if not (run_dir / "case.toml").exists():
            raise RunError(f"{run_dir} is not a run folder (no case.toml); a run killed before it wrote its "
                           "case.toml has nothing to resume: start it again with `lsdem run CASE --out DIR`")
        check_writable(run_dir, "the run folder")
        case = load_case(run_dir / "case.toml")
        run = cls(case, run_dir, threads, quiet, command_line)
        with run._guard():
            run._take_lock()
            run._resume()
        return run

    def _take_lock(self):
        """RunError, before the folder is read or changed, when another `lsdem run` is writing it."""
        if not self._lock.acquire():
            holder = self._lock.holder() or "a process"
            raise RunError(f"{self.dir} is being written by another lsdem run ({holder} holds {self._lock.path}); "
                           "let it end, or stop it, before running this folder again")

    def _resume(self):
        run, run_dir, case, quiet = self, self.dir, self.case, self.quiet
        run._prepare()
        # every check that can refuse comes before the first change to the folder (temporaries
        # removed, the trajectory and thermo.csv cut back to the checkpoint's step)
        skipped = []
        found = checkpoints.load_latest(run_dir, on_skip=skipped.append)
        if found is None:
            if skipped:
                older = f" (and the {len(skipped) - 1} older one(s) fail too)" if len(skipped) > 1 else ""
                raise RunError(f"{skipped[0]}{older}: no good checkpoint to resume from, so the run cannot "
                               "continue exactly; nothing in the run folder was changed")
            _remove_temporaries(run_dir)
            run._say(f"{run_dir} has no checkpoint yet: starting it again from step 0")
            run._initialize()
            run._create(restart=True)
            return
        path, clock, state, history, extra = found
        hashes = [t.content_hash for t in run.templates]
        if list(extra.get("template_hashes", [])) != hashes:
            raise RunError(f"{path}: the templates rebuilt from case.toml differ from the run's (different "
                           "shape files or shtools version); cannot continue exactly")
        for error in skipped:  # said even when quiet: work after that checkpoint is lost
            print(f"lsdem: warning: {error}; skipped: resuming from the previous good checkpoint, {path.name}",
                  file=sys.stderr, flush=True)
        _remove_temporaries(run_dir)
        run.clock = clock
        run.rng = np.random.default_rng(case.seed_sequence())
        run.rng.bit_generator.state = clock.rng_state
        particles = particle_table(case, run.templates, run.group_template, species=extra["species"])
        run.particles, run.state = particles, state
        start = int(extra.get("rotation_start", -1))
        run.rotation_start = None if start < 0 else start
        run.sim = Simulation(run.templates, particles, state, material_law(case), run.walls,
                             gravity=case.time.gravity, dt=run.dt, initialize=False,
                             omega_drum=float(extra["omega_drum"]), drum_angle=clock.drum_angle)
        run.sim.restore_contacts(history)
        run.last_checkpoint = clock.step
        try:
            run._open_writers(resume=True)
        except TrajectoryError as damage:
            run._say(f"{damage}; starting the run again from step 0")
            run._initialize()
            run._create(restart=True)
            return
        run._check_health(initial=True)
        if not quiet:
            print(f"lsdem: resuming {run_dir} at step {clock.step} (t = {clock.time:.4f} s) from {path.name}",
                  file=sys.stderr, flush=True)

    def _open_writers(self, resume):
        records = [template_record(t, file=f"template_{k}.h5") for k, t in enumerate(self.templates)]
        import numba

        self.provenance = provenance.collect(self.command_line, numba.get_num_threads(),
                                             extra={"dt": self.dt, "resumed": resume,
                                                    "overlap_limit": self.overlap_limit,
                                                    "contact_scratch": self.contact_scratch})
        self.contact_scratch["rows"] = self.sim.contact_capacity
        if resume:
            self.trajectory = TrajectoryWriter.open_existing(self.dir / "trajectory.h5", self.clock.frames)
            try:
                self.paraview = ParaviewWriter.open_existing(self.dir, records, self.clock.frames)
                if self.paraview.frames != self.clock.frames:
                    raise TrajectoryError(self.dir / "trajectory.pvd", f"lists {self.paraview.frames} frames, "
                                          f"the checkpoint counts {self.clock.frames}")
                self.thermo = ThermoWriter(self.dir / "thermo.csv")
                self.thermo.truncate(self.clock.step)
            except BaseException:
                self.trajectory.close()
                raise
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
        faults.point("run.frame", self.dir)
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
        # the frames and rows the checkpoint counts reach the disk before it does
        self.trajectory.sync()
        self.thermo.sync()
        self.clock.drum_angle = self.sim.drum_angle
        self.clock.rng_state = self.rng.bit_generator.state
        extra = {}
        extra.update(species=self.particles.species, omega_drum=self.sim.omega_drum,
                     rotation_start=-1 if self.rotation_start is None else self.rotation_start,
                     template_hashes=[t.content_hash for t in self.templates], dt=self.dt)
        checkpoints.save_checkpoint(self.dir, self.clock, self.state, self.sim.contact_store, extra,
                                    keep=self.case.output.checkpoints_kept)
        self.last_checkpoint = self.clock.step

    # -- health --------------------------------------------------------------------------------
    def _kept(self):
        if self.last_checkpoint is None:
            return "no checkpoint was written yet"
        return f"the last good checkpoint (step {self.last_checkpoint}) is kept"

    def _time_step_cause(self, what="the stiffness", more=""):
        """The likely cause: "the time step ... is probably too large for <what>" + more + a hint."""
        m = self.case.material
        chosen = "the time step" if self.case.time.auto_dt else "the time step (time.dt)"
        ratio = self.t_hertz / self.dt
        share = (f"1/{ratio:.3g} of the Hertz collision time" if ratio >= 1 else
                 f"{1 / ratio:.3g} times the Hertz collision time")
        text = (f"{chosen} {self.dt:.3g} s ({share} {self.t_hertz:.3g} s, {self.dt / self.t_rayleigh:.3g} of the "
                f"Rayleigh time) is probably too large for {what} (E = {m.youngs_modulus:.3g} Pa){more}")
        if not self.case.time.auto_dt:
            text += '; try time.dt = "auto"'
        return text

    def _template_cause(self):
        shaped = [t.name for t in self.templates if not t.is_sphere]
        return f", or a bad template ({', '.join(shaped)}: check its level set and nodes)" if shaped else ""

    def _diverged(self, initial, text, cause):
        if initial and self.clock.step:
            where = f"at step {self.clock.step}, the state the run resumed from"
            tail = self._kept()
        elif initial:
            where = f"{_source(self.case)}at the start (t = 0)"
            tail = "nothing was written" if self.last_checkpoint is None else f"{self._kept()}"
        else:
            where = f"at step {self.clock.step} (t = {self.clock.time:.6g} s)"
            tail = f"{self._kept()} and this step's frame was not written"
        return RunError(f"{where}: {text}: {cause}; {tail}")

    def _check_health(self, initial=False):
        """Stop a run that diverged before its state is written (see HEALTH in the module notes).

        Checks, in this order: non-finite values; particles outside the drum or
        behind a flat wall; an overlap deeper than the run's overlap limit of the
        smaller radius (OVERLAP_LIMIT at step 0); a rise of the mechanical energy
        (kinetic + gravitational + elastic) since the last check beyond what the turning drum can supply.
        """
        s, p = self.state, self.particles
        ids = lambda mask: _first(np.flatnonzero(mask))  # noqa: E731
        names = [k for k in ("position", "velocity", "quaternion", "angular_momentum", "force", "torque")
                 if not np.all(np.isfinite(getattr(s, k)))]
        if names:
            bad = np.zeros(p.count, dtype=bool)
            for k in names:
                bad |= ~np.all(np.isfinite(getattr(s, k)), axis=1)
            raise self._diverged(initial, f"non-finite {', '.join(names)} of particle(s) {ids(bad)}",
                                 self._time_step_cause(more=self._template_cause()))
        speed = self._initial_speed_cause()
        if self.case.drum is not None:
            drum = self.case.drum
            r = np.hypot(s.position[:, 0], s.position[:, 1])
            out = (r > drum.radius + p.bounding_radius) | (np.abs(s.position[:, 2]) > 0.5 * drum.length + p.bounding_radius)
            if out.any():
                k = int(np.flatnonzero(out)[0])
                raise self._diverged(initial, f"particle(s) {ids(out)} left the drum (particle {k} at {r[k]:.4g} m "
                                     f"from the axis, z = {s.position[k, 2]:.4g} m; the drum has R = {drum.radius} m, "
                                     f"L = {drum.length} m)",
                                     ("the initial positions lie outside the drum" if initial else
                                      self._time_step_cause("the speeds", speed)))
        for w, wall in enumerate(self.case.walls):
            depth = (s.position - np.asarray(wall.point)) @ np.asarray(wall.normal)
            behind = depth < -p.bounding_radius
            if behind.any():
                raise self._diverged(initial, f"particle(s) {ids(behind)} passed through the flat wall walls[{w}]",
                                     ("the initial positions lie behind it" if initial else
                                      self._time_step_cause("the speeds", speed)))
        contacts = self.sim.contacts()
        if len(contacts["i"]):
            i, j = contacts["i"], contacts["j"]
            smaller = np.where(j >= 0, np.minimum(p.radius[i], p.radius[np.maximum(j, 0)]), p.radius[i])
            ratio = contacts["overlap"] / smaller
            worst = int(np.argmax(ratio))
            # at step 0 nothing has hit anything yet: only the fixed limit applies (a resumed
            # run's state may hold the overlaps of impacts)
            limit = OVERLAP_LIMIT if self.clock.step == 0 else self.overlap_limit
            if ratio[worst] > limit:
                deep = ratio > limit
                partner = f"particle {int(j[worst])}" if j[worst] >= 0 else _wall_name(int(j[worst]))
                text = (f"particle {int(i[worst])} overlaps {partner} by {100 * ratio[worst]:.3g}% of the smaller "
                        f"radius (limit {100 * limit:.3g}%; {int(np.count_nonzero(deep))} contact(s) beyond it, "
                        f"particles {_first(np.unique(np.concatenate([i[deep], j[deep][j[deep] >= 0]])))})")
                cause = ("the initial positions overlap" + self._template_cause() if initial else
                         self._time_step_cause(more=", or the stiffness too low for the impact speeds"
                                               + speed + self._template_cause()))
                raise self._diverged(initial, text, cause)
        energy = self._mechanical_energy(contacts)
        if not np.isfinite(energy):
            raise self._diverged(initial, "non-finite energy", self._time_step_cause(more=self._template_cause()))
        if self._energy is not None and not initial:
            step0, energy0, scale0 = self._energy
            seconds = (self.clock.step - step0) * self.dt
            supply = self._drum_power() * seconds
            allowance = supply + ENERGY_TOLERANCE * scale0
            if energy - energy0 > allowance:
                speed_now = np.linalg.norm(s.velocity, axis=1)
                fast = speed_now > 0.5 * speed_now.max()
                raise self._diverged(
                    initial,
                    f"the energy (kinetic + gravitational + elastic) rose from {energy0:.4g} J at step {step0} to "
                    f"{energy:.4g} J, {energy - energy0:.3g} J more than the drum can supply ({supply:.3g} J) plus "
                    f"{100 * ENERGY_TOLERANCE:g}% of the energy scale; fastest particle(s) {ids(fast)}",
                    self._time_step_cause(more=self._template_cause()))
        self._energy = (self.clock.step, energy, self._energy_scale(contacts))

    def _mechanical_energy(self, contacts):
        """Kinetic + gravitational (relative to the origin) + Hertz elastic energy of the contacts, J."""
        translational, rotational = self.sim.kinetic_energy()
        p = self.particles
        potential = -float(np.sum(p.mass * (self.state.position @ np.asarray(self.case.time.gravity, float))))
        return translational + rotational + potential + self._elastic_energy(contacts)

    def _elastic_energy(self, contacts):
        if not len(contacts["i"]):
            return 0.0
        p = self.particles
        i, j = contacts["i"], contacts["j"]
        ri = p.radius[i]
        rj = p.radius[np.maximum(j, 0)]
        reduced = np.where(j >= 0, ri * rj / (ri + rj), ri)  # a wall: infinite radius
        delta = np.maximum(contacts["overlap"], 0.0)
        e_star = self.case.material.youngs_modulus / (2.0 * (1.0 - self.case.material.poisson_ratio ** 2))
        return float(np.sum(8.0 / 15.0 * e_star * np.sqrt(reduced) * delta ** 2.5))

    def _energy_scale(self, contacts):
        """What a legitimate step-to-step energy change is measured against (J)."""
        p = self.particles
        g = float(np.linalg.norm(self.case.time.gravity))
        translational, rotational = self.sim.kinetic_energy()
        drop = float(np.sum(p.mass * g * 2.0 * p.radius))  # every particle falling one diameter
        wall = 0.0
        if self.case.drum is not None:
            wall = 0.5 * float(np.sum(p.mass)) * (abs(self.omega_target) * self.case.drum.radius) ** 2
        floor = 0.5 * float(np.sum(p.mass)) * 1e-6 ** 2  # (1 um/s)^2: at rest without gravity
        return translational + rotational + self._elastic_energy(contacts) + drop + wall + floor

    def _drum_power(self):
        """An upper bound (W) of the power the turning drum can feed into the bed: ten times the
        whole weight (and centripetal load) carried at the wall speed."""
        if self.case.drum is None or not self.sim.omega_drum:
            return 0.0
        g = float(np.linalg.norm(self.case.time.gravity))
        omega, radius = abs(self.sim.omega_drum), self.case.drum.radius
        return 10.0 * float(np.sum(self.particles.mass)) * (g + omega ** 2 * radius) * omega * radius

    def _initial_speed_cause(self):
        fastest = fastest_initial_speed(self.case)
        return f", or the initial velocities are too high (up to {fastest:.4g} m/s)" if fastest else ""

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
        """Run to the end (or to a signal). Returns "completed" or "interrupted".

        Raises RunError when the run diverges (nothing of the bad state is
        written) or a write fails (a full disk: the last checkpoint is kept and
        the run can be resumed once there is space).
        """
        try:
            return self._execute()
        except RunError:
            self._stop("diverged")
            raise
        except MemoryError:
            self._stop("failed")
            raise RunError(f"{self.dir}: out of memory at step {self.clock.step}; {self._kept()}") from None
        except OSError as error:
            self._stop("failed")
            where = error.filename or self.dir
            resume = (f"resume with `lsdem run --resume {self.dir}`" if self.last_checkpoint is not None else
                      f"`lsdem run --resume {self.dir}` starts it again from step 0")
            raise RunError(f"{where}: {error.strerror or error}: the run stopped at step {self.clock.step}; "
                           f"{self._kept()}; once the disk has room (or the folder is fixed) {resume}") from None

    def _execute(self):
        s = self.schedule
        wall_start = time.perf_counter()
        last_report = wall_start
        recent_rate = None
        status = "completed"
        self._announce()
        signals = self._signals or _Signals().__enter__()
        self._signals = None
        with signals:
            if signals.received:  # during the set-up
                self._checkpoint()
                status = "interrupted"
            while status == "completed" and self.clock.step < self.total_steps():
                step = self.clock.step
                if self.rotation_start is not None and not self.clock.rotating and step >= self.rotation_start:
                    self._start_rotation()  # settle = 0: the drum turns from the first step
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
                self._report_scratch(step + 1, target)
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

    def _stop(self, status):
        """Close what can be closed after a failure; errors while doing so are not the news."""
        for writer in (getattr(self, "trajectory", None), getattr(self, "thermo", None)):
            try:
                if writer is not None:
                    writer.close()
            except (OSError, ValueError, RuntimeError):
                pass
        try:
            provenance.finish(self.provenance, status)
            provenance.write(self.dir, self.provenance)
        except (OSError, ValueError, TypeError, AttributeError):
            pass
        self._lock.release()

    def close(self, status="completed"):
        for writer in (self.trajectory, self.thermo):
            writer.close()
        provenance.finish(self.provenance, status)
        provenance.write(self.dir, self.provenance)
        self._lock.release()


# ----------------------------------------------------------------------------- folders
def _existing_ancestor(path):
    probe = Path(os.path.abspath(path))
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def check_writable(folder, what="the folder"):
    """RunError unless a file can be created in ``folder`` (a real probe: root ignores permission bits,
    not read-only mounts)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".lsdem-probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as error:
        raise RunError(f"{folder}: cannot write in {what} ({error.strerror or error})") from None


def check_new_run_folder(run_dir):
    """RunError, before anything is written, unless ``run_dir`` can become a new run folder."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunError(f"--out {run_dir} exists and is not a folder")
    if run_dir.is_dir() and ((run_dir / "trajectory.h5").exists() or (run_dir / "checkpoints").exists()):
        raise RunError(f"{run_dir} already holds a run; resume it with `lsdem run --resume {run_dir}` "
                       "or choose another --out")
    probe = _existing_ancestor(run_dir)
    if not probe.is_dir():
        raise RunError(f"--out {run_dir}: {probe} is a file, not a folder")
    check_writable(probe, "the folder" if probe == Path(os.path.abspath(run_dir)) else f"{probe}, where --out {run_dir} would be made")


_TEMPORARY = (re.compile(r"^\.(case\.toml|thermo\.csv|trajectory\.pvd|trajectory\.h5|provenance\.json)\..+\.tmp$"),
              re.compile(r"^\.template_\d+\.h5\.tmp$"), re.compile(r"^\.lsdem-probe-"))


def _remove_temporaries(run_dir):
    """Temporary files a killed run left behind (their targets were never replaced)."""
    run_dir = Path(run_dir)
    for item in run_dir.iterdir():
        if item.is_file() and any(p.match(item.name) for p in _TEMPORARY):
            item.unlink(missing_ok=True)
    folder = checkpoints.checkpoint_dir(run_dir)
    if folder.is_dir():
        for item in folder.iterdir():
            if item.name.startswith(".step_") and item.name.endswith(".tmp"):
                item.unlink(missing_ok=True)


def _template_bytes(template):
    arrays = (template.vertices, template.faces, template.nodes, template.node_areas, template.node_normals,
              template.grid.values)
    return sum(a.nbytes for a in arrays) + 4096


def _megabytes(n):
    return f"{n / 1e6:.3g} MB"


def _first(indices, limit=5):
    indices = [int(k) for k in indices]
    return str(indices[:limit])[:-1] + (f", ... ({len(indices)} in all)]" if len(indices) > limit else "]")


def _wall_name(j):
    if j in (-1, -2, -3):
        return {-1: "the drum wall", -2: "the drum's end plate at z = -L/2", -3: "the drum's end plate at z = +L/2"}[j]
    return f"the flat wall walls[{-10 - j}]"
