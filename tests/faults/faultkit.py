"""Shared pieces of the fault-injection tests (imported by the test modules; fixtures in conftest.py): tiny cases, `lsdem run` subprocesses, run-folder checks.

Every run here is single-threaded (``--threads 1``) and tiny (a handful of
spheres, coarse templates), so that a run costs about two seconds of start-up
and a fraction of a second of stepping.
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from lsdem.write.checkpoint import list_checkpoints, load_checkpoint
from lsdem.write.paraview import read_pvd
from lsdem.write.trajectory import FRAME_FIELDS, read_trajectory

REPO = Path(__file__).resolve().parents[2]

# 8 spheres settle in a small drum and turn: a frame every 0.002 s (116 steps),
# a checkpoint every two frames.
TINY = """\
seed = {seed}
[run]
deterministic = true
threads = 1
[drum]
radius = 0.02
length = 0.01
rpm = 30.0
[[particles]]
shape = "sphere"
count = {count}
equivalent_diameter = 0.004
[levelset]
cells_per_diameter = 10
nodes = 100
[time]
settle = {settle}
duration = {duration}
[output]
frame_interval = {frame}
checkpoint_interval = {checkpoint}
checkpoints_kept = {kept}
"""

# 20 concave S_r 0.80 bodies (SH degree 10, 200 nodes) fall into a small drum and turn: they
# meet from t ~ 0.04 s on, and from ~ 0.05 s some pairs touch at two or more patches. A frame
# every 0.004 s (231 steps), a checkpoint every two frames; every checkpoint is kept, so a
# reference run lists the states that hold multi-patch tangential history.
LEVELSET_SHAPE = REPO / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"
LEVELSET = """\
seed = 4
[run]
deterministic = true
threads = 1
[drum]
radius = 0.016
length = 0.008
rpm = 40.0
[[particles]]
shape = "{shape}"
count = 20
equivalent_diameter = 0.004
[levelset]
cells_per_diameter = 12
nodes = 200
[time]
settle = {settle}
duration = {duration}
[output]
frame_interval = 0.004
checkpoint_interval = 0.008
checkpoints_kept = 1000
"""

TRAJECTORY_KEYS = ("frames/time", "frames/position", "frames/quaternion", "frames/velocity",
                   "frames/angular_velocity", "frames/drum_angle", "particles/species", "particles/template",
                   "particles/radius", "particles/mass", "contacts/frame_offset", "contacts/i", "contacts/j",
                   "contacts/normal_force", "contacts/normal")
THERMO_EXACT = ("step", "time", "kinetic_translational", "kinetic_rotational", "contacts", "wall_contacts",
                "max_overlap_ratio")  # steps_per_second is wall-clock


def write_case(folder, name="tiny.toml", seed=3, count=8, settle=0.02, duration=0.06, frame=0.002,
               checkpoint=0.004, kept=3, extra=""):
    path = Path(folder) / name
    path.write_text(TINY.format(seed=seed, count=count, settle=settle, duration=duration, frame=frame,
                                checkpoint=checkpoint, kept=kept) + extra)
    return path


def write_levelset_case(folder, name="levelset.toml", settle=0.04, duration=0.08):
    path = Path(folder) / name
    path.write_text(LEVELSET.format(shape=LEVELSET_SHAPE.as_posix(), settle=settle, duration=duration))
    return path


def multi_patch_pairs(checkpoint_path):
    """Particle pairs of a checkpoint that touch at >= 2 patches, each with a non-zero tangential
    spring (the history a resumed level-set run must carry on bit for bit)."""
    contacts = load_checkpoint(checkpoint_path)[2]  # the contact store's arrays
    count = np.asarray(contacts["pair_count"])  # (pairs,) patches in use
    spring = np.asarray(contacts["pair_spring"])  # (pairs, MAX_PATCHES, 3) m
    in_use = np.arange(spring.shape[1])[None, :] < count[:, None]
    held = np.count_nonzero(in_use & np.any(spring != 0.0, axis=2), axis=1)
    return int(np.count_nonzero((count >= 2) & (held >= 2)))


def lsdem_env(fault=None):
    env = dict(os.environ)
    env.pop("LSDEM_FAULT", None)
    env.update(NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    if fault:
        env["LSDEM_FAULT"] = fault
    return env


def lsdem_command(*args):
    return [sys.executable, "-m", "lsdem.cli", *map(str, args)]


def start_command(case_path, run_dir):
    return lsdem_command("run", case_path, "--out", run_dir, "--threads", "1")


def resume_command(run_dir):
    return lsdem_command("run", "--resume", run_dir, "--threads", "1")


def run_lsdem(*args, fault=None, timeout=300):
    return subprocess.run(lsdem_command(*args), env=lsdem_env(fault), capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def popen(command, fault=None):
    return subprocess.Popen(command, env=lsdem_env(fault), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, cwd=REPO)


def reference_run(folder, **case_options):
    """An uninterrupted run of a tiny case in ``folder`` (a subprocess, like the runs it is compared with)."""
    folder = Path(folder)
    case = write_case(folder, **case_options)
    done = subprocess.run(start_command(case, folder / "run"), env=lsdem_env(), capture_output=True, text=True,
                          timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr
    return case, folder / "run"


def expected_times(case_path):
    """The frame times the schedule promises: every frame_every steps from 0, and the last step."""
    from lsdem.case import load_case
    from lsdem.run import Schedule, build_templates, time_step

    case = load_case(case_path)
    templates, _ = build_templates(case)
    dt = time_step(case, templates)[0]
    schedule = Schedule(case, dt)
    total = schedule.settle_steps + schedule.rotation_steps
    steps = list(range(0, total + 1, schedule.frame_every))
    if steps[-1] != total:
        steps.append(total)
    return np.array(steps) * dt, np.array(steps)


def read_every_dataset(path):
    """Read every dataset of an HDF5 file in full (raises if any is unreadable); returns their count."""
    count = 0
    with h5py.File(path, "r") as h5:
        def visit(name, item):
            nonlocal count
            if isinstance(item, h5py.Dataset):
                item[()]
                count += 1
        h5.visititems(visit)
    return count


def assert_complete_run(run_dir, case_path):
    """The run folder holds every frame once, on the schedule's grid, every dataset readable."""
    run_dir = Path(run_dir)
    times, steps = expected_times(case_path)
    data = read_trajectory(run_dir / "trajectory.h5")
    assert data["frames_complete"] == len(times), (data["frames_complete"], len(times))
    for key in FRAME_FIELDS:
        assert len(data[f"frames/{key}"]) == len(times), key
    got = data["frames/time"]
    assert np.all(np.diff(got) > 0), "frame times not strictly increasing (a duplicated or reordered frame)"
    np.testing.assert_array_equal(got, times)
    norms = np.linalg.norm(data["frames/quaternion"], axis=2)
    np.testing.assert_allclose(norms, 1.0, atol=1e-12)  # a lost chunk reads back as zeros
    assert np.all(np.diff(data["contacts/frame_offset"]) >= 0)
    assert data["contacts/frame_offset"][-1] == len(data["contacts/i"])
    with h5py.File(run_dir / "trajectory.h5", "r") as h5:
        for key in FRAME_FIELDS:  # nothing beyond the counted frames is left in the file either
            assert h5["frames"][key].shape[0] == len(times), key
    assert read_every_dataset(run_dir / "trajectory.h5") > 10
    thermo = pd.read_csv(run_dir / "thermo.csv")
    assert thermo["step"].tolist() == steps.tolist()
    entries = read_pvd(run_dir / "trajectory.pvd")
    assert [e[0] for e in entries] == list(range(len(times)))
    np.testing.assert_array_equal([e[1] for e in entries], times)
    for _, _, file in entries:
        assert (run_dir / file).is_file(), file
    assert sorted(p.name for p in (run_dir / "paraview").iterdir()) == sorted(Path(e[2]).name for e in entries)
    found = list_checkpoints(run_dir)
    assert found and found[-1][0] == steps[-1]
    for _, path in found:
        load_checkpoint(path)  # sha256-checked
    leftovers = sorted(str(p.relative_to(run_dir)) for p in run_dir.rglob(".*"))
    assert not leftovers, f"temporary files left behind: {leftovers}"
    return data


def assert_same_run(reference_dir, run_dir):
    """Bit-identical trajectories, thermo rows (but the wall-clock column) and ParaView frames."""
    a = read_trajectory(Path(reference_dir) / "trajectory.h5")
    b = read_trajectory(Path(run_dir) / "trajectory.h5")
    assert a["frames_complete"] == b["frames_complete"]
    for key in TRAJECTORY_KEYS:
        assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
        assert np.array_equal(a[key], b[key]), f"{key} differs from the uninterrupted run"
    assert a["attrs"].get("rotation_start_time") == b["attrs"].get("rotation_start_time")
    ta = pd.read_csv(Path(reference_dir) / "thermo.csv")
    tb = pd.read_csv(Path(run_dir) / "thermo.csv")
    for column in THERMO_EXACT:
        assert np.array_equal(ta[column].to_numpy(), tb[column].to_numpy()), column
    assert read_pvd(Path(reference_dir) / "trajectory.pvd") == read_pvd(Path(run_dir) / "trajectory.pvd")
    for path in sorted((Path(reference_dir) / "paraview").iterdir()):
        assert path.read_bytes() == (Path(run_dir) / "paraview" / path.name).read_bytes(), path.name


def folder_listing(folder):
    folder = Path(folder)
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else None


def finite_float(text):
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def run_cli(capfd, *argv):
    """``lsdem ARGV --threads 1`` in-process: (exit status, what it wrote to stderr)."""
    from lsdem.cli import main

    capfd.readouterr()
    status = main([*map(str, argv), "--threads", "1"])
    return status, capfd.readouterr().err
