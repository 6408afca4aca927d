"""Write an engine's parsed frames as a run folder (DESIGN.md §5), like ``lsdem run`` does.

RUN/case.toml (the deck's resolved case), RUN/provenance.json (engine, versions, the
deck, the engine's wall time), RUN/thermo.csv (kinetic energies and contact counts
per frame) and RUN/trajectory.h5 through ``lsdem.write.trajectory.TrajectoryWriter``
with ``engine="liggghts"|"yade"``. The trajectory is written under a temporary
name and renamed when complete, so a failed parse never leaves a half file that
looks like a run.
"""

import shutil
import subprocess
from pathlib import Path

import numpy as np
from shtools import atomic

from .errors import ReferenceError


class Frame:
    """One parsed frame (SI, world frame, lsdem particle order).

    step, time (s), position (N, 3), quaternion (N, 4) w x y z, velocity (N, 3),
    angular_velocity (N, 3) rad/s, drum_angle (rad), contacts: dict i, j, normal_force,
    normal (or None).
    """

    __slots__ = ("step", "time", "position", "quaternion", "velocity", "angular_velocity", "drum_angle",
                 "contacts")

    def __init__(self, step, time, position, quaternion, velocity, angular_velocity, drum_angle, contacts):
        self.step, self.time = int(step), float(time)
        self.position, self.quaternion = position, quaternion
        self.velocity, self.angular_velocity = velocity, angular_velocity
        self.drum_angle, self.contacts = float(drum_angle), contacts


ENGINE_NAMES = {"liggghts": "LIGGGHTS", "yade": "YADE"}


def engine_outputs(deck_dir, record, output):
    """(the dump ``record["files"][output]``, the start-of-rotation dump) of a deck folder the
    engine has run; ReferenceError naming the one that is missing."""
    path = deck_dir / record["files"][output]
    if not path.exists():
        raise ReferenceError(f"{path}: missing; run the deck first (`lsdem reference run {deck_dir}`)")
    start_path = deck_dir / record["files"]["start"]
    if not start_path.exists():
        raise ReferenceError(f"{start_path}: missing: the run did not reach the start of rotation "
                             f"(see {deck_dir / 'stdout.log'})")
    return path, start_path


def first_frame(path, frames):
    """The first of the frames an engine dump reader yields for ``path`` (all are read, so a
    damaged one raises its DumpError); DumpError when the file holds none."""
    from .dumps import DumpError

    frames = list(frames)
    if not frames:
        raise DumpError(path, 0, "holds no frame")
    return frames[0]


def parse_deck(deck_dir, run_dir, engine, frames, command_line=""):
    """Write the run folder ``run_dir`` from the ``engine`` deck folder ``deck_dir``, whose frames
    ``frames(deck_dir, record)`` gives as (species, rotation start time s, iterator of Frame);
    returns the frame count."""
    from .deck import read_deck, read_particles

    record = read_deck(deck_dir)
    if record["engine"] != engine:
        raise ReferenceError(f"{deck_dir}: a {record['engine']} deck, not a {ENGINE_NAMES[engine]} one")
    arrays, records = read_particles(deck_dir)
    species, start_time, stream = frames(deck_dir, record)
    run_dir = prepare_run(run_dir)
    return write_run(run_dir, deck_dir, record, arrays, records, species, start_time, stream, command_line)


def prepare_run(run_dir):
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ReferenceError(f"--out {run_dir}: exists and is not a folder")
    if (run_dir / "trajectory.h5").exists():
        raise ReferenceError(f"--out {run_dir}: already holds a run (trajectory.h5); choose another folder")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReferenceError(f"--out {run_dir}: cannot create the folder ({error.strerror or error})") from None
    return run_dir


def write_run(run_dir, deck_dir, record, arrays, records, species, rotation_start_time, frames, command_line,
              engine_info=None):
    """Write the run folder. ``frames`` is an iterable of :class:`Frame`; ``species`` (N,) int
    from the positions at the start of rotation. Returns the number of frames written."""
    from lsdem import provenance
    from lsdem.write.table import ThermoWriter
    from lsdem.write.trajectory import TrajectoryWriter

    run_dir, deck_dir = Path(run_dir), Path(deck_dir)
    engine = record["engine"]
    particles = {"species": np.asarray(species, np.int64), "template": arrays["template"],
                 "radius": arrays["radius"], "mass": arrays["mass"], "inertia": arrays["inertia"]}
    info = {"engine": engine, "engine_version": engine_info or engine_version(engine), "deck": str(deck_dir.resolve()),
            "model": record["model"], "dt": record["dt"], "engine_wall_seconds": engine_wall_seconds(deck_dir),
            "parsed_from": {k: v for k, v in record["files"].items()}}
    prov = provenance.collect(command_line, threads=record.get("threads", 1), extra={"reference": info})
    thermo_path = run_dir / "thermo.csv"
    if thermo_path.exists():
        thermo_path.unlink()
    count = 0
    mass = np.asarray(arrays["mass"], float)
    inertia = np.asarray(arrays["inertia"], float)
    with atomic.replacing(run_dir / "trajectory.h5", run_dir / ".trajectory.h5.partial") as tmp:
        writer = TrajectoryWriter(tmp, particles, records, engine=engine)
        thermo = ThermoWriter(thermo_path)
        try:
            with provenance.phase(prov, "parse"):
                for frame in frames:
                    writer.append_frame(frame.time, frame.position, frame.quaternion, frame.velocity,
                                        frame.angular_velocity, frame.drum_angle, frame.contacts)
                    count += 1
                    translational = 0.5 * float(np.sum(mass * np.sum(frame.velocity ** 2, axis=1)))
                    # spheres: isotropic inertia; clumps: body-frame moments (the parsers give world omega)
                    from lsdem.state import rotate_inverse

                    body = rotate_inverse(frame.quaternion, frame.angular_velocity)
                    rotational = 0.5 * float(np.sum(inertia * body ** 2))
                    c = frame.contacts
                    wall = np.zeros(0, bool) if c is None else np.asarray(c["j"]) < 0
                    ratio = float("nan")
                    thermo.write(step=frame.step, time=frame.time, kinetic_translational=translational,
                                 kinetic_rotational=rotational, contacts=int(np.count_nonzero(~wall)),
                                 wall_contacts=int(np.count_nonzero(wall)), max_overlap_ratio=ratio,
                                 steps_per_second=float("nan"))
            if count == 0:
                raise ReferenceError(f"{deck_dir}: the dumps hold no frames")
            if rotation_start_time is not None:
                writer.set_species(species, rotation_start_time=rotation_start_time)
        finally:
            writer.close()
            thermo.close()
    with atomic.replacing(run_dir / "case.toml", run_dir / ".case.toml.tmp") as tmp:
        shutil.copyfile(deck_dir / record["case"], tmp)
    provenance.finish(prov, "completed")
    provenance.write(run_dir, prov)
    return count


def engine_version(engine):
    """The installed engine's version line (Debian package version), or None."""
    package = {"liggghts": "liggghts", "yade": "yade"}[engine]
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", package], capture_output=True, text=True,
                             timeout=10)
        return f"{package} {out.stdout.strip()}" if out.returncode == 0 and out.stdout.strip() else None
    except (OSError, subprocess.SubprocessError):
        return None


def engine_wall_seconds(deck_dir):
    """The engine's wall time from DIR/stdout.log's last line (written by `reference run`), or None."""
    path = Path(deck_dir) / "stdout.log"
    try:
        last = path.read_text(errors="replace").rstrip().splitlines()[-1]
    except (OSError, IndexError):
        return None
    if last.startswith("# exit status"):
        try:
            return float(last.rsplit(",", 1)[1].strip().rstrip("s").strip())
        except (ValueError, IndexError):
            return None
    return None


def species_from(position):
    """Species at the start of rotation: 0 (blue) for x < 0, else 1 (red)."""
    return (np.asarray(position)[:, 0] >= 0).astype(np.int64)
