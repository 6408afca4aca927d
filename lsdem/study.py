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

Keys are the ``--set`` paths of the case (``section.key``, array entries by
index); relative shape paths in ``[set]`` and ``[sweep]`` are resolved against
the base case's folder, as the case's own paths are. Every case is checked
(the whole case file contract) before anything runs.

The study folder::

    OUT/study.toml           the study file as read
    OUT/cases/<id>.toml      each expanded, resolved case
    OUT/runs/<id>/           each run folder (DESIGN.md §5), with analysis/
    OUT/logs/<id>.log        the run's and the analysis' output
    OUT/results.csv          one row per case: swept values, shape descriptors, status, measures
    OUT/figures/*.png        the paper-style figures (Figs. 11-14, 16, 17)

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

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

STUDY_KEYS = {"name", "case", "threads", "set", "sweep", "analysis"}
ANALYSIS_KEYS = {"window", "plots"}
MEASURES = ("mixing_rate", "mixing_rate_stderr", "repose_angle_deg", "mean_coordination_number",
            "mean_wall_coordination_number", "mean_translational_energy", "mean_rotational_energy",
            "final_lacey")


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


@dataclass(frozen=True)
class Study:
    name: str
    source: Path
    base_case: Path
    threads: int
    fixed: dict
    sweep: dict
    window: tuple | None
    plots: bool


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
    if not sweep:
        raise StudyError(f"{path}: [sweep] is empty: give at least one case key and its values")
    for key, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise StudyError(f"{path}: [sweep] {key!r} must be a non-empty array of values")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise StudyError(f"{path}: [sweep] {key!r} repeats a value")
    analysis = data.get("analysis", {})
    if not isinstance(analysis, dict) or set(analysis) - ANALYSIS_KEYS:
        bad = sorted(set(analysis) - ANALYSIS_KEYS) if isinstance(analysis, dict) else ["analysis"]
        raise StudyError(f"{path}: [analysis] unknown key {bad[0]!r} (expected window, plots)")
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
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise StudyError(f"{path}: name must be a non-empty string")
    return Study(name, path, base, threads, fixed, sweep, window, plots)


def _override_text(key, value):
    from .case import _toml_value

    return f"{key}={_toml_value(value)}"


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


def expand(study, out):
    """The study's cases, each checked against the case contract and written to OUT/cases/."""
    from .case import CaseError, case_to_toml, load_case

    out = Path(out)
    keys = list(study.sweep)
    fixed = tuple(_override_text(k, v) for k, v in study.fixed.items())
    specs, seen = [], set()
    for combination in itertools.product(*(study.sweep[k] for k in keys)):
        values = dict(zip(keys, combination))
        case_id = "__".join(_short(k, v) for k, v in values.items())
        if case_id in seen:
            raise StudyError(f"{study.source}: two cases would share the folder name {case_id!r}")
        seen.add(case_id)
        overrides = fixed + tuple(_override_text(k, v) for k, v in values.items())
        try:
            case = load_case(study.base_case, overrides=overrides)
        except CaseError as error:
            raise StudyError(f"{study.source}: case {case_id}: {error}") from None
        try:
            descriptors = shape_descriptors(case)
            descriptors["rpm"] = case.drum.rpm if case.drum is not None else math.nan
        except ValueError as error:
            raise StudyError(f"{study.source}: case {case_id}: particles[0].shape: {error}") from None
        specs.append((CaseSpec(case_id, values, overrides, str(out / "cases" / f"{case_id}.toml"),
                               str(out / "runs" / case_id), str(out / "logs" / f"{case_id}.log"),
                               study.threads, study.window, study.plots, descriptors), case_to_toml(case)))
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


def run_case(spec: CaseSpec):
    """Run (or resume, or skip) one case and analyse it; returns its result row.

    Runs in a worker process (local pool or Dask worker); every step is a
    subprocess so that a crash stays inside the case.
    """
    start = time.time()
    run_dir, log = Path(spec.run_dir), Path(spec.log_file)
    log.parent.mkdir(parents=True, exist_ok=True)
    row = {"case": spec.case_id, **spec.values, **spec.descriptors}
    metrics_file = run_dir / "analysis" / "metrics.json"
    status = _status(run_dir)
    try:
        with open(log, "a") as handle:
            handle.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} case {spec.case_id}\n")
            handle.flush()
            env = dict(os.environ, PYTHONUNBUFFERED="1")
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
                    handle.write("$ " + " ".join(command) + "\n")
                    handle.flush()
                    code = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, env=env).returncode
                    if code != 0:
                        return {**row, "status": "failed", "error": f"lsdem run exited {code}: {_last_line(log)}",
                                "wall_seconds": time.time() - start}
                command = _lsdem("analyze", str(run_dir))
                if spec.window is not None:
                    command += ["--window", repr(spec.window[0]), repr(spec.window[1])]
                if spec.plots:
                    command.append("--plots")
                handle.write("$ " + " ".join(command) + "\n")
                handle.flush()
                code = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, env=env).returncode
                if code != 0:
                    return {**row, "status": "failed", "error": f"lsdem analyze exited {code}: {_last_line(log)}",
                            "wall_seconds": time.time() - start}
                row["status"] = "completed"
        metrics = json.loads(metrics_file.read_text())
    except OSError as error:
        return {**row, "status": "failed", "error": f"{error.filename or ''}: {error.strerror or error}",
                "wall_seconds": time.time() - start}
    lacey = metrics["lacey"]["M"]
    row.update(mixing_rate=metrics.get("mixing_rate"), mixing_rate_stderr=metrics.get("mixing_rate_stderr"),
               repose_angle_deg=metrics.get("repose_angle_deg"),
               mean_coordination_number=metrics.get("mean_coordination_number"),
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


def _submit_local(specs, workers, report):
    from concurrent.futures import ProcessPoolExecutor, as_completed
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_case, spec): spec for spec in specs}
        for future in as_completed(futures):
            report(futures[future], future)


def _submit_dask(specs, address, report):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise StudyError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as error:
        raise StudyError(f"--scheduler {address}: cannot reach the Dask scheduler ({error})") from None
    try:
        futures = {client.submit(run_case, spec, key=f"lsdem-{spec.case_id}-{time.time_ns()}", pure=False): spec
                   for spec in specs}
        for future in as_completed(list(futures)):
            report(futures[future], future)
    finally:
        client.close()


def run_study(study_file, out=None, workers=None, scheduler=None, dry_run=False, echo=print):
    """Expand, run and analyse a study; write OUT/results.csv and OUT/figures/. Returns (rows, failed)."""
    import pandas as pd
    from shtools.io import atomic_write_text

    study = load_study(study_file)
    out = Path(out) if out else study.source.parent / "out" / study.name
    if dry_run:
        from .case import load_case
        from .estimate import estimate_loaded_case
        from .run import build_templates

        rows, built = [], {}
        threads = study.threads or os.cpu_count() or 1
        for key_values in itertools.product(*(study.sweep[k] for k in study.sweep)):
            values = dict(zip(study.sweep, key_values))
            overrides = tuple(_override_text(k, v) for k, v in study.fixed.items()) + tuple(
                _override_text(k, v) for k, v in values.items())
            case = load_case(study.base_case, overrides=overrides)
            shapes = (tuple((g.shape, g.equivalent_diameter) for g in case.particles),
                      case.levelset.nodes, case.levelset.cells_per_diameter)
            if shapes not in built:  # a template is built once per shape, not once per case
                built[shapes] = build_templates(case)
            rows.append({"case": "__".join(_short(k, v) for k, v in values.items()),
                         **estimate_loaded_case(case, threads, templates=built[shapes])})
        return rows, []
    specs = expand(study, out)
    for folder in ("cases", "runs", "logs", "figures"):
        (out / folder).mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "study.toml", study.source.read_text())
    for spec, text in specs:
        atomic_write_text(spec.case_file, text)
    specs = [spec for spec, _ in specs]
    echo(f"study {study.name}: {len(specs)} cases -> {out}")
    rows, failed = [], []
    began = time.time()

    def report(spec, future):
        try:
            row = future.result()
        except Exception as error:  # the worker itself died: the case failed, the study goes on
            row = {"case": spec.case_id, **spec.values, **spec.descriptors, "status": "failed",
                   "error": f"{type(error).__name__}: {error}"}
        rows.append(row)
        if row["status"] == "failed":
            failed.append(row)
        done = len(rows)
        extra = row.get("error") if row["status"] == "failed" else (
            f"M_r = {row.get('mixing_rate') or float('nan'):.3g} 1/s, "
            f"repose = {row.get('repose_angle_deg') or float('nan'):.1f} deg, "
            f"CN = {row.get('mean_coordination_number') or float('nan'):.2f}")
        echo(f"[{done}/{len(specs)} {time.time() - began:6.0f} s] {spec.case_id}: {row['status']}: {extra}",
             flush=True)

    if scheduler:
        _submit_dask(specs, scheduler, report)
    else:
        _submit_local(specs, workers or max(1, (os.cpu_count() or 1) // max(1, study.threads)), report)
    order = {spec.case_id: k for k, spec in enumerate(specs)}
    rows.sort(key=lambda r: order[r["case"]])
    table = pd.DataFrame(rows)
    atomic_write_text(out / "results.csv", table.to_csv(index=False, float_format="%.6g"))
    from .study_figures import study_figures

    written = study_figures(out, table, list(study.sweep))
    echo(f"study {study.name}: {len(rows) - len(failed)} of {len(rows)} cases done in {time.time() - began:.0f} s; "
         f"table {out / 'results.csv'}; {len(written)} figures in {out / 'figures'}")
    return rows, failed
