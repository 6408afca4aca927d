"""Parameter studies: ``lsdem study STUDY.toml [--out DIR] [--workers N | --scheduler ADDRESS]``.

A study file names a base case and a sweep; every combination of the swept
values is one case::

    name = "demo"                  # optional, default: the file's stem
    case = "drum.toml"             # the base case, relative to this file
    threads = 1                    # numba threads per case (default 1: cases run side by side)
    [set]                          # optional: overrides applied to every case (case keys, --set syntax)
    "time.duration" = 3.0
    [sweep]                        # case keys x values; the cases are their Cartesian product
    "particles.0.shape" = ["sphere", "../shapes/sphericity/S0.80_N10.anm"]
    "drum.rpm" = [20.0, 40.0]
    [analysis]                     # optional: what `lsdem analyze` gets
    window = [1.5, 3.0]            # rotation-time window (s) of the steady-flow averages
    plots = true
    fit_m0 = false                 # true: lsdem analyze --fit-m0 (Eq. 15 from the first frame's M0)

A study of several series (the paper's sphericity series, its degree series,
the twins of a chaotic run) gives each its own table; its cases are the union
of the series' cases, a case that two series share is run once::

    [[series]]
    name = "sphericity"            # the series' name: results.csv's `series` column, figures/<name>/
    [series.sweep]
    "particles.0.shape" = ["sphere", "../shapes/sphericity/S0.80_N10.anm"]
    "drum.rpm" = [20.0, 40.0]
    [[series]]
    name = "twin"
    [series.set]                   # optional: overrides of this series only (after the study's [set])
    "time.dt" = 1.7e-5
    [series.sweep]
    "particles.0.shape" = ["sphere"]

A series' case id joins its own [set] values and its swept values; the
top-level [sweep], if there is one, is a series of its own whose ids are the
swept values alone.

Keys are the ``--set`` paths of the case (``section.key``, array entries by
index); relative shape paths in ``[set]`` and ``[sweep]`` are resolved against
the base case's folder, as the case's own paths are. Every case is checked
(the whole case file contract) before anything runs.

The study folder::

    OUT/study.toml           the study file as read
    OUT/cases/<id>.toml      each expanded, resolved case
    OUT/runs/<id>/           each run folder (DESIGN.md §5), with analysis/
    OUT/logs/<id>.log        the run's and the analysis' output
    OUT/results.csv          one row per case: series, swept values, shape descriptors (sphericity,
                             degree, rpm, Froude number), status, measures; rewritten as each
                             case ends, so a study stopped part-way keeps its finished rows
    OUT/figures/*.png        the paper-style figures (Figs. 11-14, 16, 17); figures/<series>/ per series

Cases run as ``lsdem run`` / ``lsdem analyze`` subprocesses (a crash or a
kill takes down one case, not the study; signals and threads behave as on
the command line), on a local process pool (``--workers N``) or on a Dask
distributed cluster (``--scheduler tcp://host:8786``; the workers must see the
study folder at the same path, as on a shared file system). A failed case is
reported and the others go on. Rerunning the study skips finished cases
(their metrics are read back), resumes interrupted ones from their last
checkpoint and retries failed ones.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .progress import LiveLine, seconds_text

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

STUDY_KEYS = {"name", "case", "threads", "set", "sweep", "series", "analysis"}
SERIES_KEYS = {"name", "set", "sweep"}
ANALYSIS_KEYS = {"window", "plots", "fit_m0"}
MEASURES = ("mixing_rate", "mixing_rate_stderr", "mixing_rate_residual", "mixing_m0", "repose_angle_deg",
            "mean_coordination_number", "mean_wall_coordination_number", "start_coordination_number",
            "end_coordination_number", "mean_translational_energy", "mean_rotational_energy", "final_lacey")


class StudyError(ValueError):
    """A study file that cannot be run; the message names the file and key."""


@dataclass(frozen=True)
class CaseSpec:
    """One case of a study: its id, overrides and folders (picklable: it travels to workers)."""

    case_id: str
    values: dict
    overrides: tuple
    case_file: str
    run_dir: str
    log_file: str
    threads: int
    window: tuple | None
    plots: bool
    descriptors: dict = field(default_factory=dict)
    fit_m0: bool = False


@dataclass(frozen=True)
class Series:
    """One table of a study: its name ("" for the top-level [sweep]), its own overrides, its sweep."""

    name: str
    fixed: dict
    sweep: dict


@dataclass(frozen=True)
class Study:
    name: str
    source: Path
    base_case: Path
    threads: int
    fixed: dict
    sweep: dict  # the top-level [sweep] ({} when the study has only [[series]])
    window: tuple | None
    plots: bool
    fit_m0: bool = False
    series: tuple = ()  # Series, the top-level [sweep] first


def _check_sweep(path, where, sweep):
    if not isinstance(sweep, dict):
        raise StudyError(f"{path}: {where} must be a table of case keys")
    for key, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise StudyError(f"{path}: {where} {key!r} must be a non-empty array of values")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise StudyError(f"{path}: {where} {key!r} repeats a value")


def _load_series(path, entries):
    """The [[series]] tables of a study file, checked."""
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise StudyError(f"{path}: series must be an array of tables: [[series]] name = ..., [series.sweep]")
    out, names = [], set()
    for k, entry in enumerate(entries):
        where = f"[[series]] #{k + 1}"
        unknown = sorted(set(entry) - SERIES_KEYS)
        if unknown:
            raise StudyError(f"{path}: {where}: unknown key {unknown[0]!r} (expected name, set, sweep)")
        name = entry.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise StudyError(f"{path}: {where}: name = {name!r} must be a word of letters, digits, _ . -")
        if name in names:
            raise StudyError(f"{path}: {where}: a second series named {name!r}")
        names.add(name)
        where = f"[[series]] {name!r}"
        fixed = entry.get("set", {})
        if not isinstance(fixed, dict):
            raise StudyError(f"{path}: {where}: [series.set] must be a table of case keys")
        sweep = entry.get("sweep", {})
        if not sweep:
            raise StudyError(f"{path}: {where}: [series.sweep] is empty: give at least one case key and its values")
        _check_sweep(path, f"{where} [series.sweep]", sweep)
        out.append(Series(name, fixed, sweep))
    return out


def load_study(path):
    """Read and check a study file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise StudyError(f"{path}: cannot read the study file: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise StudyError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"{path}: invalid TOML: {error}") from None
    unknown = sorted(set(data) - STUDY_KEYS)
    if unknown:
        raise StudyError(f"{path}: unknown key {unknown[0]!r} (expected {', '.join(sorted(STUDY_KEYS))})")
    if "case" not in data or not isinstance(data["case"], str):
        raise StudyError(f"{path}: case = \"base.toml\" (the base case file) is required")
    base = (path.parent / data["case"]).resolve()
    if not base.exists():
        raise StudyError(f"{path}: case = {data['case']!r}: no such file {base}")
    threads = data.get("threads", 1)
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 0:
        raise StudyError(f"{path}: threads = {threads!r} must be an integer >= 0")
    fixed = data.get("set", {})
    sweep = data.get("sweep", {})
    for key, table in (("set", fixed), ("sweep", sweep)):
        if not isinstance(table, dict):
            raise StudyError(f"{path}: [{key}] must be a table of case keys")
    series = _load_series(path, data["series"]) if "series" in data else []
    if not sweep and not series:
        raise StudyError(f"{path}: [sweep] is empty: give at least one case key and its values "
                         "(or [[series]] tables, each with its [series.sweep])")
    if sweep:
        _check_sweep(path, "[sweep]", sweep)
        series.insert(0, Series("", {}, sweep))
    analysis = data.get("analysis", {})
    if not isinstance(analysis, dict) or set(analysis) - ANALYSIS_KEYS:
        bad = sorted(set(analysis) - ANALYSIS_KEYS) if isinstance(analysis, dict) else ["analysis"]
        raise StudyError(f"{path}: [analysis] unknown key {bad[0]!r} (expected window, plots, fit_m0)")
    window = analysis.get("window")
    if window is not None:
        if (not isinstance(window, list) or len(window) != 2
                or not all(isinstance(w, (int, float)) and not isinstance(w, bool) for w in window)
                or window[0] > window[1]):
            raise StudyError(f"{path}: [analysis] window = {window!r} must be [T0, T1] with T0 <= T1 (s)")
        window = (float(window[0]), float(window[1]))
    plots = analysis.get("plots", True)
    if not isinstance(plots, bool):
        raise StudyError(f"{path}: [analysis] plots = {plots!r} must be true or false")
    fit_m0 = analysis.get("fit_m0", False)
    if not isinstance(fit_m0, bool):
        raise StudyError(f"{path}: [analysis] fit_m0 = {fit_m0!r} must be true or false")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise StudyError(f"{path}: name must be a non-empty string")
    return Study(name, path, base, threads, fixed, sweep, window, plots, fit_m0=fit_m0, series=tuple(series))


def _override_text(key, value):
    from .case import toml_value

    return f"{key}={toml_value(value)}"


def _short(key, value):
    label = key.split(".")[-1]
    if isinstance(value, str):
        text = Path(value).stem if ("/" in value or "." in value) else value
    elif isinstance(value, float):
        text = f"{value:g}"
    else:
        text = str(value)
    return re.sub(r"[^A-Za-z0-9._=+-]+", "-", f"{label}={text}").strip("-")


def shape_descriptors(case):
    """Sphericity and SH degree of the first particle group (what Figs. 12-14 plot against)."""
    from shtools.io import load_shape
    from shtools.massprops import quadrature_properties

    group = case.particles[0]
    if group.shape_kind == "sphere":
        return {"shape": "sphere", "sphericity": 1.0, "degree": 0}
    if group.shape_kind == "template":
        from shtools import template as templates

        t = templates.load(group.shape)
        return {"shape": t.name, "sphericity": float(t.sphericity) if hasattr(t, "sphericity") else math.nan,
                "degree": -1}
    shape = load_shape(group.shape)
    props = quadrature_properties(shape)
    degree = shape.degree
    return {"shape": Path(group.shape).stem, "sphericity": round(props.sphericity, 6),
            "degree": -1 if degree is None else int(degree)}


def combinations(study):
    """The study's distinct cases: a list of (case_id, values, overrides, series names).

    values maps each of the case's swept and series-set keys to its value;
    overrides are the --set texts (the study's [set], the series' [set], the
    swept values). A case that two series give alike (the same keys and
    values) is listed once, under its first id, with both series' names.
    """
    fixed = tuple(_override_text(k, v) for k, v in study.fixed.items())
    cases, by_values, by_id = [], {}, {}
    for series in study.series:
        keys = list(series.sweep)
        for combination in itertools.product(*(series.sweep[k] for k in keys)):
            values = {**series.fixed, **dict(zip(keys, combination))}
            case_id = "__".join(_short(k, v) for k, v in values.items())
            signature = json.dumps(values, sort_keys=True)
            if signature in by_values:
                names = by_values[signature][3]
                if series.name not in names:
                    names.append(series.name)
                continue
            if case_id in by_id:
                raise StudyError(f"{study.source}: two cases would share the folder name {case_id!r}")
            overrides = fixed + tuple(_override_text(k, v) for k, v in values.items())
            entry = (case_id, values, overrides, [series.name])
            by_values[signature] = by_id[case_id] = entry
            cases.append(entry)
    return cases


def _series_text(names):
    return "+".join(name or "sweep" for name in names)


def expand(study, out):
    """The study's cases, each checked against the case contract and written to OUT/cases/."""
    from .case import CaseError, case_to_toml, load_case

    out = Path(out)
    specs = []
    for case_id, values, overrides, series in combinations(study):
        try:
            case = load_case(study.base_case, overrides=overrides)
        except CaseError as error:
            raise StudyError(f"{study.source}: case {case_id}: {error}") from None
        try:
            descriptors = shape_descriptors(case)
        except ValueError as error:
            raise StudyError(f"{study.source}: case {case_id}: particles[0].shape: {error}") from None
        descriptors["rpm"] = case.drum.rpm if case.drum is not None else math.nan
        descriptors["froude"] = (case.drum.froude(case.time.gravity_magnitude)
                                 if case.drum is not None and case.time.gravity_magnitude > 0 else math.nan)
        if len(study.series) > 1 or study.series[0].name:
            descriptors = {"series": _series_text(series), **descriptors}
        specs.append((CaseSpec(case_id, values, overrides, str(out / "cases" / f"{case_id}.toml"),
                               str(out / "runs" / case_id), str(out / "logs" / f"{case_id}.log"),
                               study.threads, study.window, study.plots, descriptors, fit_m0=study.fit_m0),
                      case_to_toml(case)))
    return specs


def _lsdem(*args):
    return [sys.executable, "-m", "lsdem.cli", *args]


def _last_line(path):
    try:
        lines = [line.strip() for line in Path(path).read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return ""
    errors = [line for line in lines if "error" in line.lower()]
    return (errors or lines or [""])[-1]


def _status(run_dir):
    try:
        return json.loads((Path(run_dir) / "provenance.json").read_text()).get("status")
    except (OSError, ValueError):
        return None


LOCK_WAIT = 120.0
"""Seconds a case waits for its run folder's lock (RUN/run.lock) before it fails: where a lost worker's
`lsdem run` cannot be made to die with it (no PR_SET_PDEATHSIG), that run may go on writing the folder."""
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_worker():
    """A ``preexec_fn`` for the case's subprocesses, or None where the platform has none.

    On Linux the child asks for SIGKILL when the thread that started it ends
    (prctl PR_SET_PDEATHSIG): that thread waits in ``subprocess.run`` until
    the child exits, so it ends early only when the worker process dies (a
    SIGKILLed Dask worker, an out-of-memory kill). Without this the child
    would go on writing the run folder while the rescheduled case resumes it.
    prctl is looked up here, before the fork: the child only calls it.
    """
    if not sys.platform.startswith("linux"):
        return None
    import ctypes
    import signal

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = (ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong)
    prctl.restype = ctypes.c_int
    worker, kill = os.getpid(), int(signal.SIGKILL)

    def setup():
        prctl(_PR_SET_PDEATHSIG, kill, 0, 0, 0)
        if os.getppid() != worker:  # the worker died before the request was in place
            os._exit(1)

    return setup


def _wait_for_folder(run_dir, handle):
    """Wait up to LOCK_WAIT s until no `lsdem run` holds the run folder; its holder ("" when free)."""
    from .lock import RunLock

    if not run_dir.is_dir():
        return ""
    lock = RunLock(run_dir)
    if not lock.acquire():
        handle.write(f"waiting for {lock.holder() or 'another process'}, which holds {lock.path}\n")
        handle.flush()
        if not lock.acquire(wait=LOCK_WAIT):
            return lock.holder() or "another process"
    lock.release()
    return ""


def _first(values):
    return values[0] if values else None


def _last(values):
    return values[-1] if values else None


def run_case(spec: CaseSpec):
    """Run (or resume, or skip) one case and analyse it; returns its result row.

    Runs in a worker process (local pool or Dask worker); every step is a
    subprocess so that a crash stays inside the case, and dies with the worker
    (see _die_with_worker). A case rescheduled after its worker was lost first
    waits for the run folder's lock, then resumes the run from its last
    checkpoint (or starts it again, before the first one): the resumed run is
    bit-identical to an uninterrupted one, so the case's row is too.
    """
    start = time.time()
    run_dir, log = Path(spec.run_dir), Path(spec.log_file)
    log.parent.mkdir(parents=True, exist_ok=True)
    row = {"case": spec.case_id, **spec.values, **spec.descriptors}
    metrics_file = run_dir / "analysis" / "metrics.json"
    try:
        with open(log, "a") as handle:
            handle.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} case {spec.case_id}\n")
            handle.flush()
            holder = _wait_for_folder(run_dir, handle)
            if holder:
                return {**row, "status": "failed", "wall_seconds": time.time() - start,
                        "error": f"{run_dir} is still being written by {holder} after {LOCK_WAIT:g} s"}
            status = _status(run_dir)
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            preexec = _die_with_worker()

            def failed(name, command):
                """Run the ``lsdem name`` command with its output in the case's log: the case's failed
                row when it exits non-zero, else None."""
                handle.write("$ " + " ".join(command) + "\n")
                handle.flush()
                code = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, env=env,
                                      preexec_fn=preexec).returncode
                if code == 0:
                    return None
                return {**row, "status": "failed", "error": f"lsdem {name} exited {code}: {_last_line(log)}",
                        "wall_seconds": time.time() - start}

            if status == "completed" and metrics_file.exists():
                row["status"] = "done"
            else:
                if status != "completed":
                    if run_dir.exists() and any((run_dir / "checkpoints").glob("*")):
                        command = _lsdem("run", "--resume", str(run_dir), "--threads", str(spec.threads))
                    else:
                        if run_dir.exists():  # a run that died before its first checkpoint: nothing to resume
                            shutil.rmtree(run_dir)
                        command = _lsdem("run", spec.case_file, "--out", str(run_dir), "--threads", str(spec.threads))
                    failure = failed("run", command)
                    if failure:
                        return failure
                command = _lsdem("analyze", str(run_dir))
                if spec.window is not None:
                    command += ["--window", repr(spec.window[0]), repr(spec.window[1])]
                if spec.plots:
                    command.append("--plots")
                if spec.fit_m0:
                    command.append("--fit-m0")
                failure = failed("analyze", command)
                if failure:
                    return failure
                row["status"] = "completed"
        metrics = json.loads(metrics_file.read_text())
    except OSError as error:
        return {**row, "status": "failed", "error": f"{error.filename or ''}: {error.strerror or error}",
                "wall_seconds": time.time() - start}
    lacey = metrics["lacey"]["M"]
    row.update(mixing_rate=metrics.get("mixing_rate"), mixing_rate_stderr=metrics.get("mixing_rate_stderr"),
               mixing_rate_residual=metrics.get("mixing_rate_residual"), mixing_m0=metrics.get("mixing_m0"),
               repose_angle_deg=metrics.get("repose_angle_deg"),
               mean_coordination_number=metrics.get("mean_coordination_number"),
               start_coordination_number=_first(metrics.get("coordination_number", {}).get("value")),
               end_coordination_number=_last(metrics.get("coordination_number", {}).get("value")),
               mean_wall_coordination_number=metrics.get("mean_wall_coordination_number"),
               mean_translational_energy=metrics["mean_kinetic_energy"]["translational"],
               mean_rotational_energy=metrics["mean_kinetic_energy"]["rotational"],
               final_lacey=lacey[-1] if lacey else None, particles=metrics.get("particles"),
               error="", wall_seconds=time.time() - start)
    try:
        row["run_wall_seconds"] = json.loads((run_dir / "provenance.json").read_text()).get("wall_seconds")
    except (OSError, ValueError):
        pass
    return row


# A progress line in a case's log, as ``lsdem run`` prints it when its stderr is not a terminal
# (lsdem.run.Run._progress): simulated time, step, the run's total steps (in settle_mode = "energy"
# the total drops to the rotation start plus the duration once the drum turns), the phase.
_RUN_PROGRESS = re.compile(r"^t =\s*([-+0-9.eE]+) s\s+step (\d+)/(\d+)\s")
_CASE_HEADER = re.compile(r"^=== .* case (\S+)$")
PLAIN_INTERVAL = 30.0  # s between two aggregate lines when stdout is not a terminal


def _target_time(case_file):
    """settle + duration (s) of a resolved case file: the run's end when it settles for the whole
    ``settle`` (settle_mode = "energy" may start turning, and end, earlier); NaN if unreadable."""
    try:
        timing = tomllib.loads(Path(case_file).read_text(encoding="utf-8"))["time"]
        return float(timing["settle"]) + float(timing["duration"])
    except (OSError, ValueError, KeyError, TypeError):
        return math.nan


@dataclass
class _Watch:
    """What the main process has read of one case: its log from ``offset`` on, its run folder."""

    spec: CaseSpec
    offset: int  # bytes of the log read so far (the size at the study's start: older sessions are skipped)
    target: float  # simulated seconds the run ends at
    state: str = "waiting"  # waiting, setting up, running, analysing, then the row's status
    partial: str = ""  # a log line not yet ended by a newline
    started_at: float | None = None  # wall clock (the tracker's) of the start line
    finished_at: float | None = None
    dt: float | None = None  # the run's time step (s), from thermo.csv
    time: float | None = None  # the latest simulated time read (s)
    first: tuple | None = None  # (wall, simulated time) of the first progress line read
    latest: tuple | None = None  # (wall, simulated time) of the latest one
    starts: int = 0  # case headers seen (a Dask worker lost mid-case runs it again)


class StudyProgress:
    """The study's progress, read from each case's log and run folder by the main process.

    A case has started when its log gains a ``=== <date> case <id>`` header (written by
    :func:`run_case` in the worker); its simulated time and target come from the
    progress lines ``lsdem run`` writes into the log (about one a second) and the
    time step from its thermo.csv (step, time), the target before the first
    progress line from the resolved case (settle + duration). Workers need no
    channel of their own.

    specs : the CaseSpec list; slots : cases that run at once (workers), for the ETA;
    clock : the wall clock (s; tests pass their own).
    """

    def __init__(self, specs, slots, name="", clock=time.monotonic):
        self.name = name
        self.slots = max(1, int(slots))
        self.clock = clock
        self.watches = {}
        for spec in specs:
            try:
                offset = os.path.getsize(spec.log_file)
            except OSError:
                offset = 0
            self.watches[spec.case_id] = _Watch(spec, offset, _target_time(spec.case_file))

    def poll(self):
        """Read what the logs gained; returns the ids of the cases that started (or started again) since."""
        now = self.clock()
        started = []
        for watch in self.watches.values():
            if watch.finished_at is not None:
                continue
            try:
                with open(watch.spec.log_file, "rb") as handle:
                    handle.seek(watch.offset)
                    data = handle.read()
            except OSError:
                continue
            if not data:
                continue
            watch.offset += len(data)
            lines = (watch.partial + data.decode("utf-8", errors="replace")).split("\n")
            watch.partial = lines.pop()
            for line in lines:
                self._read_line(watch, line.strip(), now, started)
        return started

    def _read_line(self, watch, line, now, started):
        header = _CASE_HEADER.match(line)
        if header and header.group(1) == watch.spec.case_id:
            watch.starts += 1
            watch.state = "setting up"
            watch.first = watch.latest = None
            if watch.started_at is None:
                watch.started_at = now
            started.append(watch.spec.case_id)
        elif line.startswith("$ ") and " analyze " in f"{line} ":
            watch.state = "analysing"
        elif (match := _RUN_PROGRESS.match(line)) is not None:
            step, total = int(match.group(2)), int(match.group(3))
            if watch.dt is None and step > 0:
                watch.dt = self._time_step(watch)
            simulated = step * watch.dt if watch.dt else float(match.group(1))
            if watch.dt:
                watch.target = total * watch.dt
            watch.state, watch.time = "running", simulated
            watch.latest = (now, simulated)
            if watch.first is None:
                watch.first = watch.latest

    @staticmethod
    def _time_step(watch):
        """dt (s) = time / step of the first thermo row past step 0, or None before there is one."""
        try:
            with open(Path(watch.spec.run_dir) / "thermo.csv") as handle:
                columns = handle.readline().strip().split(",")
                for line in itertools.islice(handle, 4):
                    row = dict(zip(columns, line.strip().split(",")))
                    if int(row["step"]) > 0:
                        return float(row["time"]) / int(row["step"])
        except (OSError, ValueError, KeyError):
            pass
        return None

    def finish(self, case_id, status):
        """The case's row came back with ``status`` (completed, done or failed)."""
        watch = self.watches[case_id]
        watch.state, watch.finished_at = status, self.clock()
        if watch.started_at is None:
            watch.started_at = watch.finished_at

    def _rate(self, watch):
        """Simulated seconds per wall second of a running case, from its progress lines read so far."""
        if watch.first is None or watch.latest[0] <= watch.first[0] or watch.latest[1] <= watch.first[1]:
            return None
        return (watch.latest[1] - watch.first[1]) / (watch.latest[0] - watch.first[0])

    def eta(self):
        """Wall seconds (estimated) until every case has ended; NaN before any rate is known.

        A running case needs its remaining simulated time at its own rate; a waiting
        case its whole target at the mean rate of the cases that ran this session
        (whole wall time from start to end for the finished ones, set-up and analysis
        included), given to the slot that frees first.
        """
        now = self.clock()
        running = [w for w in self.watches.values() if w.started_at is not None and w.finished_at is None]
        finished = [w for w in self.watches.values() if w.state == "completed" and w.finished_at > w.started_at]
        rates = [w.target / (w.finished_at - w.started_at) for w in finished if math.isfinite(w.target)]
        running_rates = {w.spec.case_id: self._rate(w) for w in running}
        known = rates or [r for r in running_rates.values() if r]
        if not known:
            return math.nan
        mean_rate = sum(known) / len(known)
        free = []
        for watch in running:
            rate = running_rates[watch.spec.case_id] or mean_rate
            done = watch.time if watch.time is not None and watch.state == "running" else 0.0
            left = 0.0 if watch.state == "analysing" else max(0.0, watch.target - done) / rate
            free.append(left)
        free = sorted(free + [0.0] * max(0, self.slots - len(free)))
        for watch in self.watches.values():
            if watch.started_at is None:
                free[0] += watch.target / mean_rate
                free.sort()
        return max(free)

    def counts(self):
        """(done, running, failed, waiting): done counts completed and skipped cases."""
        states = [w.state for w in self.watches.values()]
        failed = states.count("failed")
        done = sum(s in ("completed", "done") for s in states)
        waiting = states.count("waiting")
        return done, len(states) - done - failed - waiting, failed, waiting

    def line(self):
        """The aggregate line: counts, the ETA, each running case's simulated time against its target."""
        done, running, failed, waiting = self.counts()
        parts = []
        for watch in self.watches.values():
            if watch.finished_at is not None or watch.started_at is None:
                continue
            if watch.state == "running":
                parts.append(f"{watch.spec.case_id} {watch.time:.3f}/{watch.target:.3f} s")
            else:
                parts.append(f"{watch.spec.case_id} {watch.state}")
        # the ETA before the cases: a terminal's line is cut at its width
        text = (f"study {self.name}: {done} done, {running} running, {failed} failed, {waiting} waiting; "
                f"ETA {seconds_text(self.eta())}")
        return "; ".join([text, ", ".join(parts)]) if parts else text


def _collect(pending, wait_some, report, tick, poll):
    """Report each future of ``pending`` (future -> spec) as it ends; ``tick()`` at least every ``poll`` s."""
    while pending:
        for future in wait_some(list(pending), poll):
            report(pending.pop(future), future)
        tick()


def _submit_local(specs, workers, report, tick, poll=1.0):
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        pending = {pool.submit(run_case, spec): spec for spec in specs}
        _collect(pending, lambda futures, timeout: wait(futures, timeout, FIRST_COMPLETED).done, report, tick, poll)


def _submit_dask(specs, address, report, tick, progress, poll=1.0):
    try:
        from distributed import Client, wait
    except ImportError:
        raise StudyError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as error:
        raise StudyError(f"--scheduler {address}: cannot reach the Dask scheduler ({error})") from None

    def wait_some(futures, timeout):
        try:
            wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass
        return [future for future in futures if future.done()]

    try:
        progress.slots = max(1, len(client.scheduler_info().get("workers", {})))
        pending = {client.submit(run_case, spec, key=f"lsdem-{spec.case_id}-{time.time_ns()}", pure=False): spec
                   for spec in specs}
        _collect(pending, wait_some, report, tick, poll)
    finally:
        client.close()


def run_study(study_file, out=None, workers=None, scheduler=None, dry_run=False, echo=print,
              progress_interval=PLAIN_INTERVAL):
    """Expand, run and analyse a study; write OUT/results.csv and OUT/figures/. Returns (rows, failed).

    Prints a line as each case starts and ends, and the aggregate line of
    :class:`StudyProgress`: redrawn in place when ``echo`` is print and stdout
    is a terminal, else passed to ``echo`` at most every ``progress_interval`` s.
    """
    import pandas as pd
    from shtools import atomic

    study = load_study(study_file)
    out = Path(out) if out else study.source.parent / "out" / study.name
    if dry_run:
        from .case import load_case
        from .estimate import estimate_loaded_case
        from .setup import build_templates

        rows, built = [], {}
        threads = study.threads or os.cpu_count() or 1
        for case_id, _, overrides, _ in combinations(study):
            case = load_case(study.base_case, overrides=overrides)
            shapes = (tuple((g.shape, g.equivalent_diameter) for g in case.particles),
                      case.levelset.nodes, case.levelset.cells_per_diameter)
            if shapes not in built:  # a template is built once per shape, not once per case
                built[shapes] = build_templates(case)
            rows.append({"case": case_id, **estimate_loaded_case(case, threads, templates=built[shapes])})
        return rows, []
    specs = expand(study, out)
    for folder in ("cases", "runs", "logs", "figures"):
        (out / folder).mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "study.toml", study.source.read_text())
    for spec, text in specs:
        atomic.write_text(spec.case_file, text)
    specs = [spec for spec, _ in specs]
    echo(f"study {study.name}: {len(specs)} cases -> {out}")
    rows, failed = [], []
    began = time.time()
    slots = workers or max(1, (os.cpu_count() or 1) // max(1, study.threads))
    progress = StudyProgress(specs, slots, name=study.name)
    live = LiveLine(sys.stdout, interval=progress_interval, tty=None if echo is print else False,
                    write=lambda text: echo(text, flush=True))

    def stamp():
        return f"[{len(rows)}/{len(specs)} {time.time() - began:6.0f} s]"

    def announce_starts():
        for case_id in progress.poll():
            again = " again" if progress.watches[case_id].starts > 1 else ""
            live.print(f"{stamp()} {case_id}: started{again}")

    def tick():
        announce_starts()
        live.update(progress.line())

    order = {spec.case_id: k for k, spec in enumerate(specs)}

    def write_table():
        """OUT/results.csv of the rows so far, in the study's order; returns the table."""
        table = pd.DataFrame(sorted(rows, key=lambda r: order[r["case"]]))
        atomic.write_text(out / "results.csv", table.to_csv(index=False, float_format="%.6g"))
        return table

    def report(spec, future):
        try:
            row = future.result()
        except Exception as error:  # the worker itself died: the case failed, the study goes on
            row = {"case": spec.case_id, **spec.values, **spec.descriptors, "status": "failed",
                   "error": f"{type(error).__name__}: {error}"}
        announce_starts()
        progress.finish(spec.case_id, row["status"])
        rows.append(row)
        if row["status"] == "failed":
            failed.append(row)
        extra = row.get("error") if row["status"] == "failed" else (
            f"M_r = {row.get('mixing_rate') or float('nan'):.3g} 1/s, "
            f"repose = {row.get('repose_angle_deg') or float('nan'):.1f} deg, "
            f"CN = {row.get('mean_coordination_number') or float('nan'):.2f}")
        live.print(f"{stamp()} {spec.case_id}: {row['status']}: {extra}")
        write_table()  # the table so far: a study stopped part-way still leaves its finished rows

    try:
        if scheduler:
            _submit_dask(specs, scheduler, report, tick, progress)
        else:
            _submit_local(specs, slots, report, tick)
    finally:
        live.close()
    rows.sort(key=lambda r: order[r["case"]])
    table = write_table()
    from .study_figures import study_figures

    written = []
    for series in study.series:
        if not series.name:
            written += study_figures(out, table, list(series.sweep))
        elif "series" in table:
            member = table["series"].astype(str).str.split("+").apply(lambda names: series.name in names)
            written += study_figures(out, table[member], list(series.sweep), subfolder=series.name)
    echo(f"study {study.name}: {len(rows) - len(failed)} of {len(rows)} cases done in {time.time() - began:.0f} s; "
         f"table {out / 'results.csv'}; {len(written)} figures in {out / 'figures'}")
    return rows, failed
