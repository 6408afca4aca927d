"""The run loop: a case's run folder written from its set-up to its last checkpoint (HOOMD-style).

``Run.start(case, dir)`` or ``Run.resume(dir)``, then ``execute()``; ``close``
ends it (``execute`` calls it). The parts live beside this module:
lsdem.setup (templates, initial conditions, walls, time step), lsdem.triggers
(which steps get a frame, a checkpoint, the drum's start), lsdem.health (the
divergence checks), lsdem.folder (can the folder be written, is there room)
and lsdem.lock (one writer per folder).

START (``Run.start``), before anything is written: the output folder can be
written (a real probe file: root ignores permission bits), the set-up (templates,
dt, schedule, walls), the state at t = 0 (the seeded fill), its health check,
the disk can hold at least the start of the run. So a case that cannot run
leaves no run folder behind. Then the folder is locked (RUN/run.lock: a second
`lsdem run` on it refuses) and written: case.toml, the templates, the writers
and frame 0. From the first check on, SIGINT/SIGTERM only set a flag that
``execute`` acts on (a checkpoint, then the end).

LOOP ORDER (``Run.execute``). Each pass of the loop is one ``Simulation.advance``
call, so there is no per-step Python work:

  1. the drum starts if its start step is reached (settle = 0: at step 0);
  2. the call runs to the nearest stop of the schedule (Schedule.next_stop: the
     run's last step, the next frame, the next checkpoint, the drum's start),
     at most about a second of wall time (so progress and signals stay
     responsive); a growth of the contact scratch in it is said and kept for
     provenance.json (those steps were run again: no contact is dropped);
  3. the health check of the new state (lsdem.health), before anything of it
     is written: a divergence stops the run with RunError, the last good
     checkpoint kept and no frame of the bad state written;
  4. the drum starts if its start step is reached (settle_mode = "time");
  5. at a frame step (Schedule.frame_due, also the last step): in settle_mode
     = "energy" the drum starts if the bed settled (Schedule.settled); then the
     frame goes to trajectory.h5, then to ParaView, then its row to thermo.csv;
  6. at a checkpoint step: a checkpoint (trajectory.h5 and thermo.csv synced
     first, so the frames and rows it counts are on the disk before it);
  7. a progress line, about once a second;
  8. a signal received (SIGINT/SIGTERM): a checkpoint, and the loop ends as
     "interrupted" (exit status 130 in the CLI, saying how to resume).

At the end: a last checkpoint (completed runs), the final progress line, the
writers closed, provenance.json written with the status, the lock released.
A failed write (a full disk) or a lack of memory stops the run with RunError,
the previous checkpoint intact.

RESUME (``Run.resume``). A checkpoint holds the state, the contact slots and
the pair list exactly, so a resumed run continues bit for bit; frames and
thermo rows written after the checkpoint are cut away, never duplicated. A
run killed before its first checkpoint, or whose trajectory a crash damaged,
is started again from step 0 (its case.toml holds the seed, so a
deterministic run writes the same frames again). A newest checkpoint that
fails its sha256 is named on stderr and passed over for the one before it;
with none good the resume refuses, before anything in the folder is changed.

``lsdem.run`` also names what the set-up, health and trigger modules define
(RunError, Schedule, build_templates, time_step, overlap_limit, ...), for
code that imports them from here.
"""

import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import drum as drums, provenance
from .case import case_to_toml, load_case
from .folder import check_new_run_folder, check_space, check_writable, remove_temporaries
from .health import (ENERGY_TOLERANCE, OVERLAP_CEILING, OVERLAP_LIMIT, OVERLAP_MARGIN, Health,
                     fastest_initial_speed, kept, overlap_limit)
from .lock import RunLock
from .setup import (RunError, body_moments, build_templates, initial_conditions, material_law,
                    particle_table, time_step, walls_of)
from .simulation import Simulation
from .state import Clock
from .triggers import Schedule
from .write import checkpoint as checkpoints, faults
from .write.paraview import ParaviewWriter
from .write.table import ThermoWriter
from .write.trajectory import TrajectoryError, TrajectoryWriter, template_record

__all__ = ["Run", "RunError", "Interrupted", "Schedule", "build_templates", "initial_conditions",
           "particle_table", "walls_of", "time_step", "body_moments", "material_law", "overlap_limit",
           "fastest_initial_speed", "check_writable", "check_new_run_folder", "OVERLAP_LIMIT",
           "OVERLAP_MARGIN", "OVERLAP_CEILING", "ENERGY_TOLERANCE"]


class Interrupted(Exception):
    """A run stopped by a signal (kept for callers that catch it; ``execute`` returns "interrupted")."""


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
        self.health = Health(self.case, self.templates, self.dt, self.t_rayleigh, self.t_hertz,
                             self.overlap_limit, self.omega_target)

    def _announce(self):
        if self.quiet:
            return
        radius = min(t.equivalent_radius for t in self.templates)
        hertz = self.case.material.law == "hertz-mindlin"
        law = "Hertz" if hertz else "linear-law"
        lines = [f"lsdem: {self.case.n_particles} particles, {len(self.templates)} template(s), "
                 f"nodes {[len(t.nodes) for t in self.templates]}, grids {[t.grid.shape for t in self.templates]}",
                 f"  time step {self.dt:.3e} s = {self.dt / self.t_rayleigh:.3f} of the Rayleigh time "
                 f"{self.t_rayleigh:.3e} s and 1/{self.t_hertz / self.dt:.1f} of the {law} collision time "
                 f"{self.t_hertz:.3e} s (" + (f"at {self.impact_speed:.2f} m/s, " if hertz else "") +
                 f"R = {radius:.3e} m)"]
        if self.case.drum:
            g = float(np.linalg.norm(self.case.time.gravity)) or 9.81
            lines.append(f"  drum R = {self.case.drum.radius} m, L = {self.case.drum.length} m, "
                         f"{self.case.drum.rpm} rpm, Froude number {drums.froude_number(self.omega_target, self.case.drum.radius, g):.4f}")
        s = self.schedule
        if self.speed_bound:
            lines.append(f"  health: overlaps up to {100 * self.overlap_limit:.3g}% of the smaller radius "
                         f"({OVERLAP_MARGIN:g} x a {law} wall impact at {self.speed_bound:.3g} m/s, the speed bound)")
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
        self.health.previous = None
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
        from shtools import atomic
        from shtools.template import save

        if restart:
            for _, path in checkpoints.list_checkpoints(self.dir):  # an abandoned timeline
                path.unlink()
            (self.dir / "thermo.csv").unlink(missing_ok=True)  # ThermoWriter would continue it
        else:
            atomic.write_text(self.dir / "case.toml", case_to_toml(self.case))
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
        warning = check_space(self.dir, self.templates, self.state, self.sim, self.schedule,
                              self.case.output.checkpoints_kept)
        if warning:
            self._say(warning)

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
            remove_temporaries(run_dir)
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
        remove_temporaries(run_dir)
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

    def _check_health(self, initial=False):
        """Stop the run (RunError) when its state diverged, before that state is written (lsdem.health)."""
        self.health.check(self.sim, self.state, self.particles, self.clock, self.last_checkpoint, initial)

    def _drum_start(self):
        """The trigger of the drum's start, while its step is known and the drum is not yet turning."""
        return self.schedule.drum_start(self.rotation_start, self.clock.rotating)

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
            raise RunError(f"{self.dir}: out of memory at step {self.clock.step}; {kept(self.last_checkpoint)}") from None
        except OSError as error:
            self._stop("failed")
            where = error.filename or self.dir
            resume = (f"resume with `lsdem run --resume {self.dir}`" if self.last_checkpoint is not None else
                      f"`lsdem run --resume {self.dir}` starts it again from step 0")
            raise RunError(f"{where}: {error.strerror or error}: the run stopped at step {self.clock.step}; "
                           f"{kept(self.last_checkpoint)}; once the disk has room (or the folder is fixed) {resume}") from None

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
                if self._drum_start()(step):
                    self._start_rotation()  # settle = 0: the drum turns from the first step
                # keep each call near a second of wall time so progress and signals stay responsive
                cap = max(1, int(recent_rate)) if recent_rate else 50
                target = min(s.next_stop(step, self.total_steps(), self._drum_start()), step + cap)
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
                if self._drum_start()(target):
                    self._start_rotation()
                if s.frame_due(target, self.total_steps()):
                    if not self.clock.rotating and self.rotation_start is None:  # settle_mode = "energy"
                        if s.settled(target, sum(self.sim.kinetic_energy()) / self.particles.count):
                            self._start_rotation()
                    with provenance.phase(self.provenance, "output"):
                        self._write_frame()
                if s.checkpoints(target):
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
