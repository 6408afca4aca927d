"""The run pipeline: run folder layout, species, Ctrl-C + resume identity, a turning bed."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from lsdem.case import load_case, loads_case
from lsdem.cli import main as lsdem_main
from lsdem.run import Run
from lsdem.write.trajectory import read_trajectory

TINY = """
seed = 5
[drum]
radius = 0.025
length = 0.012
rpm = 30.0
[[particles]]
shape = "sphere"
count = 60
equivalent_diameter = 0.004
[time]
settle = {settle}
duration = {duration}
[output]
frame_interval = 0.01
checkpoint_interval = {checkpoint}
"""


def tiny_case(tmp_path, settle=0.05, duration=0.1, checkpoint=0.05):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(settle=settle, duration=duration, checkpoint=checkpoint))
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    folder = tmp_path_factory.mktemp("runs")
    case_path = tiny_case(folder)
    status = lsdem_main(["run", str(case_path), "--out", str(folder / "a")])
    assert status == 0
    return folder, case_path


def test_run_folder_has_the_documented_layout(finished):
    folder, _ = finished
    run = folder / "a"
    for name in ("case.toml", "provenance.json", "thermo.csv", "trajectory.h5", "trajectory.pvd", "template_0.h5"):
        assert (run / name).is_file(), name
    data = read_trajectory(run / "trajectory.h5")
    frames = data["frames/time"]
    # frame 0 at t = 0, one every 0.01 s to the end (settle 0.05 + turn 0.1)
    assert frames[0] == 0.0 and frames[-1] == pytest.approx(0.15, abs=2e-5)
    assert len(frames) == 16
    assert data["frames/position"].shape == (16, 60, 3) and data["frames/quaternion"].shape == (16, 60, 4)
    np.testing.assert_allclose(np.linalg.norm(data["frames/quaternion"], axis=2), 1.0, atol=1e-12)
    # the drum turned at 30 rpm for 0.1 s
    assert data["frames/drum_angle"][-1] == pytest.approx(np.pi * 0.1, rel=1e-3)
    assert len(list((run / "paraview").glob("frame_*.vtp"))) == 16
    assert not [p for p in run.rglob(".*")], "temporary files left behind"


def test_species_are_assigned_when_the_drum_starts(finished):
    folder, _ = finished
    with h5py.File(folder / "a" / "trajectory.h5", "r") as h5:
        start = h5.attrs["rotation_start_time"]
        species = h5["particles/species"][()]
        times = h5["frames/time"][()]
        k = int(np.argmin(np.abs(times - start)))
        x = h5["frames/position"][k, :, 0]
    assert start == pytest.approx(0.05, abs=2e-5)
    np.testing.assert_array_equal(species, (x >= 0).astype(int))
    assert 0 < species.sum() < len(species)


def test_thermo_rows_match_the_frames(finished):
    import pandas as pd

    folder, _ = finished
    thermo = pd.read_csv(folder / "a" / "thermo.csv")
    assert list(thermo.columns[:3]) == ["step", "time", "kinetic_translational"]
    assert len(thermo) == 16 and thermo["step"].is_monotonic_increasing
    assert (thermo["max_overlap_ratio"] < 0.05).all()


def test_interrupted_run_resumes_bit_identically(finished, tmp_path):
    folder, case_path = finished
    run_b = tmp_path / "b"
    env = dict(os.environ)
    command = [sys.executable, "-m", "lsdem.cli", "run", str(case_path), "--out", str(run_b)]
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    # interrupt once the run is past its first checkpoint, in the middle of the schedule
    while time.time() < deadline and process.poll() is None:
        if list((run_b / "checkpoints").glob("step_*.h5")):
            break
        time.sleep(0.02)
    # at once: the loop looks at signals after every frame (~580 steps here), well before the end
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=240)
    if process.returncode == 0:
        pytest.fail("the run finished before it could be interrupted; make the case longer")
    assert process.returncode == 130, err
    assert "Resume with: lsdem run --resume" in err and "Traceback" not in err
    assert lsdem_main(["run", "--resume", str(run_b)]) == 0
    a = read_trajectory(folder / "a" / "trajectory.h5")
    b = read_trajectory(run_b / "trajectory.h5")
    for key in ("frames/time", "frames/position", "frames/quaternion", "frames/velocity",
                "frames/angular_velocity", "frames/drum_angle", "particles/species", "contacts/frame_offset",
                "contacts/i", "contacts/j", "contacts/normal_force", "contacts/normal"):
        assert np.array_equal(a[key], b[key]), key
    import pandas as pd

    ta = pd.read_csv(folder / "a" / "thermo.csv")
    tb = pd.read_csv(run_b / "thermo.csv")
    assert ta["step"].tolist() == tb["step"].tolist()
    np.testing.assert_array_equal(ta["kinetic_translational"], tb["kinetic_translational"])


def test_run_errors_are_one_line(tmp_path, capsys):
    case_path = tiny_case(tmp_path)
    assert lsdem_main(["run", str(case_path), "--out", str(tmp_path / "r"), "--set", "drum.rpm=abc"]) == 2
    assert lsdem_main(["run", "--resume", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("lsdem run: error:") for line in err)


def test_dry_run_reports_the_step_counts(tmp_path, capsys):
    import json

    assert lsdem_main(["run", str(tiny_case(tmp_path)), "--out", str(tmp_path / "r"), "--dry-run"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["particles"] == 60
    assert report["total_steps"] == report["settle_steps"] + report["rotation_steps"]
    assert report["settle_steps"] == round(0.05 / report["dt"])
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_a_turning_drum_forms_an_inclined_bed(tmp_path):
    """Settle 120 spheres, turn the drum at 30 rpm (counter-clockwise about +z): the bed
    is dragged up the rising side (x > 0 goes up for counter-clockwise rotation... the
    centre of mass moves to the side the wall carries the particles up), and its free
    surface tilts."""
    case = loads_case(TINY.replace("count = 60", "count = 150").format(settle=0.4, duration=1.5, checkpoint=0),
                      source="bed.toml")
    run = Run.start(case, tmp_path / "bed", quiet=True)
    assert run.execute() == "completed"
    data = read_trajectory(tmp_path / "bed" / "trajectory.h5")
    times = data["frames/time"]
    x = data["frames/position"]
    settled = x[np.argmin(np.abs(times - 0.4))]
    final = x[-1]
    # at rest before turning: tiny kinetic energy, bed centred
    assert abs(settled[:, 0].mean()) < 1e-3
    # counter-clockwise wall motion (omega > 0 about +z) lifts the bed on the +x side... the
    # wall at the bottom moves towards +x, carrying the bed up the right-hand side
    shift = final[:, 0].mean()
    assert shift > 1.5e-3, f"bed centre moved only {shift:.2e} m"
    # the free surface: the top particles in bins across x, fitted by a line, is inclined
    top = final[final[:, 1] > np.percentile(final[:, 1], 60)]
    slope = np.polyfit(top[:, 0], top[:, 1], 1)[0]
    assert np.degrees(np.arctan(abs(slope))) > 10.0


def test_a_resume_rebuilds_the_particles_without_filling_the_bed_again(tmp_path, monkeypatch):
    """A resumed run takes positions from its checkpoint; the shape-checked fill (minutes for a large
    concave bed) must not run again, and the particle table must be the one the run started with."""
    from lsdem import fill

    shape = Path(__file__).resolve().parents[2] / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"
    case_path = tmp_path / "concave.toml"
    case_path.write_text(TINY.replace('shape = "sphere"\ncount = 60', f'shape = "{shape}"\ncount = 8')
                         .format(settle=0.01, duration=0.01, checkpoint=0.01)
                         + "[levelset]\nnodes = 200\ncells_per_diameter = 12\n")
    started = Run.start(load_case(case_path), tmp_path / "run", quiet=True)
    assert started.execute() == "completed"

    def refill(*args, **kwargs):
        raise AssertionError("the resume filled the bed again")

    monkeypatch.setattr(fill, "shape_fill", refill)
    resumed = Run.resume(tmp_path / "run", quiet=True)
    for name in ("template", "species", "mass", "inertia", "radius", "bounding_radius"):
        assert np.array_equal(getattr(resumed.particles, name), getattr(started.particles, name)), name
    assert resumed.execute() == "completed"
