"""Analyse a run folder: ``lsdem analyze RUN [--window T0 T1] [--plots] [--fit-m0]``.

Reads only the run-folder layout of DESIGN.md §5 (``case.toml`` and
``trajectory.h5``), so it works unchanged on runs parsed from LIGGGHTS and
YADE. Writes ``RUN/analysis/``:

    metrics.json        the measures (keys below), every file written atomically
    lacey.csv           time, M
    coordination.csv    time, particle, wall
    kinetic_energy.csv  time, translational, rotational
    repose.csv          time, angle_deg            (frames of the window)
    force_pdf.csv       bin_centre, density        (f / <f>, particle-particle contacts in the window)
    velocity_field.csv  x, y, mean_speed, count    (bin centres, window frames)
    *.png               with --plots: Lacey curve, cross-section snapshots (each body's
                        section by the mid-plane z = 0), a 3-D snapshot of the last frame
                        (skipped, with a note, without a headless OpenGL), velocity field,
                        energies, coordination number, force PDF

Times. The trajectory's ``rotation_start_time`` attribute marks when the drum
started (the end of settling); every time in metrics.json is **rotation time**,
t - rotation_start_time, in s. The Lacey curve and the mixing-rate fit use
all frames from the start of rotation on (Eq. 15 with M_0 = 0 at t = 0, or,
with ``--fit-m0``, with M_0 the first frame's measured index).
The *window* (``--window T0 T1``, rotation time) is where the steady-flow
measures are averaged: angle of repose (the free surface in columns of two
particle diameters, one in drums smaller than 15 diameters), coordination number, kinetic
energies, force PDF, velocity field. Left out, it is the second half of the
rotation (the paper averages over 3-14 s of a 50 s run; a short demo has
no such steady stretch, and its second half is the best stand-in).

metrics.json keys (a contract, shared with ``reference compare``): ``lacey``
{time, M}, ``mixing_rate`` (1/s), ``mixing_rate_stderr``, ``mixing_rate_residual``
(RMS of M - model over the fitted frames), ``mixing_model`` (the fitted formula,
``erf(M_r t)`` or ``M0 + (1 - M0) erf(M_r t)``), ``mixing_m0``, ``repose_angle_deg``
(window mean; null without a drum), ``coordination_number`` {time, value}
(particle-particle contacts per particle; wall contacts per particle under
``wall``), ``kinetic_energy`` {time, translational, rotational} (J),
``mean_kinetic_energy`` {translational, rotational} (J, window mean),
``normal_force_pdf`` {bin_centres, density}; plus ``window``, ``frames``,
``particles``, ``engine``, ``cube_size`` and the window means of the
coordination numbers.
"""

import math
from pathlib import Path

import numpy as np

from . import measures

CHUNK_FRAMES = 32
"""Frames read at a time: a 10,000-particle run then needs ~40 MB, not the whole file."""


SMALL_DRUM_DIAMETERS = 15.0
"""Below this drum radius (in particle diameters) the free surface is found in 1-diameter columns."""


class AnalysisError(ValueError):
    """A run folder that cannot be analysed; the message names the folder or file."""


def _load_case(run_dir):
    from ..case import CaseError, load_case

    path = run_dir / "case.toml"
    if not path.exists():
        raise AnalysisError(f"{run_dir} is not a run folder (no case.toml)")
    try:
        return load_case(path)
    except CaseError as error:
        raise AnalysisError(str(error)) from None


def _frame_chunks(path, frames, contacts):
    from ..write.trajectory import read_trajectory

    for start in range(0, len(frames), CHUNK_FRAMES):
        yield read_trajectory(path, frames=frames[start:start + CHUNK_FRAMES], contacts=contacts)


def analyze_run(run_dir, window=None, plots=False, cube_factor=3.0, by="volume", fit_m0=False, quiet=True):
    """Compute every measure of a run folder and write ``RUN/analysis/``.

    run_dir : a run folder (lsdem's, or one written by ``lsdem reference parse``).
    window : (t0, t1) rotation-time window in s for the steady-flow averages,
        or None for the second half of the rotation.
    plots : also write the PNG figures.
    cube_factor : Lacey cube side in equivalent diameters (the paper: 3).
    by : "volume" or "number" -- how a cube's species share is counted.
    fit_m0 : fit Eq. (15) from the first frame's measured M0 instead of M0 = 0.
    Returns the metrics dict that is written to ``analysis/metrics.json``.
    """
    from ..write.trajectory import TrajectoryError, read_trajectory

    run_dir = Path(run_dir)
    case = _load_case(run_dir)
    path = run_dir / "trajectory.h5"
    if not path.exists():
        raise AnalysisError(f"{path}: no trajectory (has the run written its first frame?)")
    try:
        head = read_trajectory(path, frames=[], contacts=False)
    except TrajectoryError as error:
        raise AnalysisError(str(error)) from None
    complete = int(head["frames_complete"])
    if complete < 2:
        raise AnalysisError(f"{path}: {complete} complete frame(s); the analysis needs at least two")
    from ..write.trajectory import open_read  # the same locking-free reader read_trajectory uses

    with open_read(path) as h5:
        times = h5["frames/time"][:complete]
    start = head["attrs"].get("rotation_start_time")
    notes = []
    if start is None:
        if case.drum is not None:
            raise AnalysisError(f"{path}: no rotation_start_time attribute: the drum has not started turning "
                                "(the run is still settling)")
        start = float(times[0])  # a free-space or flat-wall run: times from its first frame
        notes.append("no drum: times are measured from the first frame; no repose angle or velocity field")
    rotation_time = times - float(start)
    rotating = np.flatnonzero(rotation_time >= -1e-12)
    if len(rotating) < 2:
        raise AnalysisError(f"{path}: fewer than two frames after the rotation started at t = {start:g} s")
    duration = float(rotation_time[rotating[-1]])
    if window is None:
        window = (0.5 * duration, duration)
    t0, t1 = (float(w) for w in window)
    if not t0 <= t1:
        raise AnalysisError(f"--window {t0:g} {t1:g}: T0 must not exceed T1")
    in_window = rotating[(rotation_time[rotating] >= t0 - 1e-12) & (rotation_time[rotating] <= t1 + 1e-12)]
    if len(in_window) == 0:
        raise AnalysisError(f"--window {t0:g} {t1:g}: no frame in it (rotation runs from 0 to {duration:g} s)")

    species = head["particles/species"]
    radius = head["particles/radius"]
    mass = head["particles/mass"]
    inertia = head.get("particles/inertia")
    n = len(mass)
    volume = 4.0 / 3.0 * math.pi * radius ** 3
    diameter = 2.0 * float(np.mean(radius))
    cube = cube_factor * diameter
    drum = case.drum
    origin = None if drum is None else np.array([-drum.radius, -drum.radius, -0.5 * drum.length])

    # Small drums (the demo: R = 6 diameters) leave too few surface columns of the measure's
    # default 2-diameter width once the wall columns are dropped; one diameter keeps enough.
    repose_options = {}
    if drum is not None and drum.radius < SMALL_DRUM_DIAMETERS * diameter:
        repose_options = {"column_width": diameter, "wall_margin": 0.5 * diameter}
    lacey = np.empty(len(rotating))
    coordination = np.empty(len(rotating))
    wall_coordination = np.empty(len(rotating))
    translational = np.empty(len(rotating))
    rotational = np.empty(len(rotating))
    repose = []
    forces = []
    field_positions, field_velocities = [], []
    window_set = set(int(f) for f in in_window)
    snapshot_frames = sorted({int(rotating[0]), int(rotating[len(rotating) // 2]), int(rotating[-1])})
    snapshots = {}
    for chunk_start in range(0, len(rotating), CHUNK_FRAMES):
        frames = rotating[chunk_start:chunk_start + CHUNK_FRAMES]
        data = read_trajectory(path, frames=frames, contacts=True)
        position = data["frames/position"]
        sl = slice(chunk_start, chunk_start + len(frames))
        try:
            lacey[sl] = measures.lacey_series(position, species, volume, cube, by=by, origin=origin)
        except ValueError as error:  # one species, or one particle per cube: M is undefined
            lacey[sl] = np.nan
            if not any(n.startswith("Lacey") for n in notes):
                notes.append(f"Lacey index undefined: {error}")
        cn = measures.coordination_number(data["contacts/frame_offset"], data["contacts/i"], data["contacts/j"], n)
        coordination[sl] = cn.particle
        wall_coordination[sl] = cn.wall
        et, er = measures.kinetic_energies(mass, data["frames/velocity"], data["frames/angular_velocity"],
                                           data["frames/quaternion"], inertia, radius=radius)
        translational[sl], rotational[sl] = et, er
        offsets = data["contacts/frame_offset"]
        for local, frame in enumerate(frames):
            frame = int(frame)
            if frame in snapshot_frames:
                snapshots[frame] = (position[local], data["frames/quaternion"][local])
            if frame not in window_set:
                continue
            if drum is not None:
                repose.append(measures.repose_series(position[local:local + 1], radius, drum.radius,
                                                     **repose_options)[0])
                field_positions.append(position[local])
                field_velocities.append(data["frames/velocity"][local])
            lo, hi = int(offsets[local]), int(offsets[local + 1])
            pair = data["contacts/j"][lo:hi] >= 0
            forces.append(data["contacts/normal_force"][lo:hi][pair])
    forces = np.concatenate(forces) if forces else np.zeros(0)
    forces = forces[forces > 0]

    t_rot = rotation_time[rotating]
    metrics = {"engine": head["attrs"].get("engine", "lsdem"), "particles": n, "frames": int(len(rotating)),
               "rotation_start_time": float(start), "window": [t0, t1], "cube_size": cube, "lacey_by": by,
               "lacey": {"time": t_rot.tolist(), "M": [None if not np.isfinite(m) else float(m) for m in lacey]},
               "notes": notes}
    metrics["mixing_model"] = measures.MIXING_MODELS[bool(fit_m0)]
    try:
        if not np.all(np.isfinite(lacey)):
            raise ValueError("the Lacey index is undefined in some frames")
        fit = measures.fit_mixing_rate(t_rot, lacey, fit_m0=fit_m0)
        metrics.update(mixing_rate=fit.rate, mixing_rate_stderr=fit.stderr, mixing_rate_residual=fit.residual,
                       mixing_m0=fit.M0)
    except (RuntimeError, ValueError) as error:  # a curve erf cannot fit: report, do not invent a rate
        metrics.update(mixing_rate=None, mixing_rate_stderr=None, mixing_rate_residual=None, mixing_m0=None,
                       mixing_rate_error=str(error))
    repose = np.asarray(repose, dtype=float)
    good = np.isfinite(repose)
    metrics["repose_angle_deg"] = float(np.mean(repose[good])) if good.any() else None
    metrics["repose_angle_std_deg"] = float(np.std(repose[good])) if good.any() else None
    window_index = np.isin(rotating, in_window)
    metrics["coordination_number"] = {"time": t_rot.tolist(), "value": coordination.tolist(),
                                      "wall": wall_coordination.tolist()}
    metrics["mean_coordination_number"] = float(np.mean(coordination[window_index]))
    metrics["mean_wall_coordination_number"] = float(np.mean(wall_coordination[window_index]))
    metrics["kinetic_energy"] = {"time": t_rot.tolist(), "translational": translational.tolist(),
                                 "rotational": rotational.tolist()}
    metrics["mean_kinetic_energy"] = {"translational": float(np.mean(translational[window_index])),
                                      "rotational": float(np.mean(rotational[window_index]))}
    if len(forces) >= 2 and forces.max() > forces.min():
        centres, density = measures.normal_force_pdf(forces)
        metrics["normal_force_pdf"] = {"bin_centres": centres.tolist(), "density": density.tolist(),
                                       "mean_force": float(np.mean(forces)), "contacts": int(len(forces))}
    else:
        metrics["normal_force_pdf"] = {"bin_centres": [], "density": [], "mean_force": None,
                                       "contacts": int(len(forces))}
    field = None
    if drum is not None:
        field = measures.velocity_field(np.stack(field_positions), np.stack(field_velocities), drum.radius)

    out = run_dir / "analysis"
    out.mkdir(exist_ok=True)
    _write_tables(out, metrics, in_window, rotation_time, repose, field)
    if plots:
        bodies = {"template": head["particles/template"], "records": head["templates"], "run_dir": run_dir}
        _write_plots(out, metrics, species, radius, drum, snapshots, rotation_time, field, bodies, quiet)
    _write_json(out / "metrics.json", metrics)
    return metrics


def _write_json(path, data):
    from shtools import atomic

    atomic.write_json(path, data, indent=1, allow_nan=False, default=_json_default)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def _write_csv(path, frame):
    from shtools import atomic

    atomic.write_text(path, frame.to_csv(index=False, float_format="%.10g"))


def _write_tables(out, metrics, in_window, rotation_time, repose, field):
    import pandas as pd

    lacey = metrics["lacey"]
    _write_csv(out / "lacey.csv", pd.DataFrame({"time": lacey["time"], "M": lacey["M"]}))
    cn = metrics["coordination_number"]
    _write_csv(out / "coordination.csv", pd.DataFrame({"time": cn["time"], "particle": cn["value"],
                                                       "wall": cn["wall"]}))
    ke = metrics["kinetic_energy"]
    _write_csv(out / "kinetic_energy.csv", pd.DataFrame(ke))
    if len(repose):
        _write_csv(out / "repose.csv", pd.DataFrame({"time": rotation_time[in_window], "angle_deg": repose}))
    pdf = metrics["normal_force_pdf"]
    _write_csv(out / "force_pdf.csv", pd.DataFrame({"bin_centre": pdf["bin_centres"], "density": pdf["density"]}))
    if field is not None:
        xc = 0.5 * (field.x_edges[1:] + field.x_edges[:-1])
        yc = 0.5 * (field.y_edges[1:] + field.y_edges[:-1])
        x, y = np.meshgrid(xc, yc, indexing="ij")
        _write_csv(out / "velocity_field.csv", pd.DataFrame({"x": x.ravel(), "y": y.ravel(),
                                                             "mean_speed": field.mean_speed.ravel(),
                                                             "count": field.count.ravel()}))


SCENE_TRIANGLES = 2_000_000
"""Triangles a 3-D snapshot draws at most with the analysis' fine meshes; beyond, the trajectory's coarse ones."""


def _write_plots(out, metrics, species, radius, drum, snapshots, rotation_time, field, bodies, quiet=True):
    import sys

    from . import figures
    from .bodies import BodyMesh, load_body_meshes
    from .scene import snapshot_3d

    lacey = metrics["lacey"]
    lacey_m = np.array(lacey["M"], dtype=float)  # None (undefined) -> nan
    if np.isfinite(lacey_m).any():
        keep = np.isfinite(lacey_m)
        figures.plot_lacey(np.array(lacey["time"])[keep], lacey_m[keep], out / "lacey.png",
                           M_r=metrics["mixing_rate"], label=metrics["engine"], M0=metrics["mixing_m0"] or 0.0,
                           residual=metrics["mixing_rate_residual"])
    ke = metrics["kinetic_energy"]
    figures.plot_series(np.array(ke["time"]), {"translational": np.array(ke["translational"]),
                                               "rotational": np.array(ke["rotational"])},
                        out / "kinetic_energy.png", ylabel="kinetic energy (J)")
    cn = metrics["coordination_number"]
    figures.plot_series(np.array(cn["time"]), {"particle-particle": np.array(cn["value"]),
                                               "wall": np.array(cn["wall"])},
                        out / "coordination.png", ylabel="contacts per particle")
    pdf = metrics["normal_force_pdf"]
    if pdf["bin_centres"]:
        figures.plot_force_pdf({metrics["engine"]: (np.array(pdf["bin_centres"]), np.array(pdf["density"]))},
                               out / "force_pdf.png")
    if drum is not None:
        meshes, notes = load_body_meshes(bodies["run_dir"], bodies["records"])
        metrics["notes"].extend(notes)
        template = bodies["template"]
        for frame, (position, quaternion) in sorted(snapshots.items()):
            t = rotation_time[frame]
            figures.plot_snapshot(position, species, radius, drum.radius, out / f"snapshot_t{t:07.3f}s.png",
                                  title=f"t = {t:.2f} s of rotation, section z = 0", quaternion=quaternion,
                                  template=template, meshes=meshes, plane_z=0.0)
        frame = max(snapshots)
        t = rotation_time[frame]
        triangles = int(np.array([len(m.faces) for m in meshes])[template].sum())
        drawn = meshes if triangles <= SCENE_TRIANGLES else [BodyMesh.from_mesh(r["vertices"], r["faces"])
                                                             for r in bodies["records"]]
        written, message = snapshot_3d(out / f"snapshot3d_t{t:07.3f}s.png", *snapshots[frame], species, template,
                                       drawn, drum.radius, drum.length, title=f"t = {t:.2f} s of rotation")
        if message:
            metrics["notes"].append(message)
            if not quiet:
                print(f"lsdem analyze: {message}", file=sys.stderr)
        figures.plot_velocity_field(field, drum.radius, out / "velocity_field.png",
                                    title=f"mean speed, {metrics['window'][0]:.2f}-{metrics['window'][1]:.2f} s")
