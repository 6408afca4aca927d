"""`lsdem analyze` on run folders with known answers, and on a real (tiny) run."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from lsdem import cli
from lsdem.analysis.analyze import AnalysisError, analyze_run
from lsdem.case import case_to_toml, loads_case
from lsdem.write import TrajectoryWriter

DRUM_R, DRUM_L, RADIUS = 0.05, 0.02, 1e-3
ANGLE = 25.0


def _inclined_bed(rng, angle_deg, count):
    """Particle centres (count, 3) filling the disk below a line through the centre at angle_deg."""
    slope = math.tan(math.radians(angle_deg))
    points = []
    while len(points) < count:
        x, y = rng.uniform(-DRUM_R, DRUM_R, 2)
        if math.hypot(x, y) < DRUM_R - RADIUS and y + RADIUS < slope * x:
            points.append((x, y, rng.uniform(-0.5 * DRUM_L + RADIUS, 0.5 * DRUM_L - RADIUS)))
    return np.array(points)


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory):
    """A run folder whose every measure is known.

    Frame 0 is the bed segregated by x (M = 0); the last two frames carry the
    species shuffled over the bed (M = 1 within noise); positions lie below
    a 25 deg line; velocities and spins are set so the energies are exact; each
    frame has a known contact list.
    """
    rng = np.random.default_rng(11)
    run = tmp_path_factory.mktemp("synthetic")
    n, frames = 3000, 6
    base = _inclined_bed(rng, ANGLE, n)
    species = (base[:, 0] >= 0).astype(np.int64)
    case = loads_case(f"""
seed = 1
[drum]
radius = {DRUM_R}
length = {DRUM_L}
rpm = 30.0
[[particles]]
shape = "sphere"
count = {n}
equivalent_diameter = {2 * RADIUS}
""")
    (run / "case.toml").write_text(case_to_toml(case))
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=RADIUS)
    mass = np.full(n, 2500 * 4 / 3 * math.pi * RADIUS ** 3)
    inertia = np.tile(0.4 * mass[:1, None] * RADIUS ** 2, (n, 3))
    particles = {"species": species, "template": np.zeros(n, np.int64), "radius": np.full(n, RADIUS),
                 "mass": mass, "inertia": inertia}
    writer = TrajectoryWriter(run / "trajectory.h5", particles,
                              [("sphere", "0" * 64, np.asarray(mesh.vertices), np.asarray(mesh.faces))])
    writer.set_species(species, rotation_start_time=0.5)
    expected = {"translational": [], "rotational": [], "cn": [], "wall": []}
    for f in range(frames):
        position = base.copy()
        if f >= frames - 2:  # fully mixed: the same sites, species drawn at random
            position = base[rng.permutation(n)]
        speed = 0.01 * (f + 1)
        velocity = np.tile([speed, 0.0, 0.0], (n, 1))
        omega = np.tile([0.0, 0.0, 2.0 * (f + 1)], (n, 1))
        # contacts: a chain i - i+1 for the first 10 f particles, one duplicated row (a two-patch pair),
        # and f wall contacts
        pairs = [(k, k + 1, 1.0 + k) for k in range(10 * f)] + ([(0, 1, 0.5)] if f else [])
        walls = [(k, -1, 2.0) for k in range(f)]
        rows = pairs + walls
        contacts = {"i": np.array([r[0] for r in rows], np.int64), "j": np.array([r[1] for r in rows], np.int64),
                    "normal_force": np.array([r[2] for r in rows], float),
                    "normal": np.tile([0.0, 1.0, 0.0], (len(rows), 1))}
        writer.append_frame(0.5 + 0.1 * f, position, np.tile([1.0, 0, 0, 0], (n, 1)), velocity, omega, 0.0,
                            contacts)
        expected["translational"].append(0.5 * mass.sum() * speed ** 2)
        expected["rotational"].append(0.5 * inertia[:, 2].sum() * (2.0 * (f + 1)) ** 2)
        expected["cn"].append(2 * 10 * f / n)
        expected["wall"].append(f / n)
    writer.close()
    return run, expected


def test_metrics_of_a_synthetic_run(synthetic_run):
    run, expected = synthetic_run
    metrics = analyze_run(run)
    assert set(metrics) >= {"lacey", "mixing_rate", "mixing_rate_stderr", "repose_angle_deg", "coordination_number",
                            "kinetic_energy", "mean_kinetic_energy", "normal_force_pdf"}
    assert json.loads((run / "analysis" / "metrics.json").read_text()) == metrics
    # times are rotation times (the drum started at 0.5 s)
    np.testing.assert_allclose(metrics["lacey"]["time"], 0.1 * np.arange(6), atol=1e-12)
    lacey = np.array(metrics["lacey"]["M"])
    assert abs(lacey[0]) < 0.1 and np.all(np.abs(lacey[-2:] - 1.0) < 0.15)
    assert metrics["repose_angle_deg"] == pytest.approx(ANGLE, abs=0.5)
    np.testing.assert_allclose(metrics["kinetic_energy"]["translational"], expected["translational"], rtol=1e-12)
    np.testing.assert_allclose(metrics["kinetic_energy"]["rotational"], expected["rotational"], rtol=1e-12)
    np.testing.assert_allclose(metrics["coordination_number"]["value"], expected["cn"], rtol=1e-12)
    np.testing.assert_allclose(metrics["coordination_number"]["wall"], expected["wall"], rtol=1e-12)
    # default window: the second half of the rotation (0.25-0.5 s): frames 3, 4, 5
    assert metrics["window"] == pytest.approx([0.25, 0.5])
    assert metrics["mean_kinetic_energy"]["translational"] == pytest.approx(np.mean(expected["translational"][3:]))
    assert metrics["mean_coordination_number"] == pytest.approx(np.mean(expected["cn"][3:]))
    # force PDF over particle-particle contacts of the window only (walls excluded): normalised
    pdf = metrics["normal_force_pdf"]
    forces = np.concatenate([np.r_[1.0 + np.arange(10 * f), 0.5] for f in (3, 4, 5)])
    assert pdf["contacts"] == len(forces) and pdf["mean_force"] == pytest.approx(forces.mean())
    edges = np.sqrt(np.array(pdf["bin_centres"][:-1]) * np.array(pdf["bin_centres"][1:]))
    assert len(edges) > 5
    table = pd.read_csv(run / "analysis" / "kinetic_energy.csv")
    np.testing.assert_allclose(table["translational"], expected["translational"], rtol=1e-9)


def test_window_selects_frames_and_is_checked(synthetic_run):
    run, expected = synthetic_run
    metrics = analyze_run(run, window=(0.0, 0.15))
    assert metrics["mean_kinetic_energy"]["translational"] == pytest.approx(np.mean(expected["translational"][:2]))
    with pytest.raises(AnalysisError, match="no frame"):
        analyze_run(run, window=(7.0, 8.0))
    with pytest.raises(AnalysisError, match="T0 must not exceed"):
        analyze_run(run, window=(0.3, 0.1))


def test_analyze_cli_writes_plots_and_reports_errors(synthetic_run, tmp_path, capsys):
    run, _ = synthetic_run
    assert cli.main(["analyze", str(run), "--plots"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["repose_angle_deg"] == pytest.approx(ANGLE, abs=0.5)
    pngs = {p.name for p in (run / "analysis").glob("*.png")}
    assert {"lacey.png", "kinetic_energy.png", "coordination.png", "force_pdf.png", "velocity_field.png"} <= pngs
    assert sum(name.startswith("snapshot_") for name in pngs) == 3
    # The 3-D snapshot of the last frame is there, or a note says in one line why not.
    notes = json.loads((run / "analysis" / "metrics.json").read_text())["notes"]
    skipped = [note for note in notes if note.startswith("3-D snapshot skipped: ")]
    assert ("snapshot3d_t000.500s.png" in pngs) != bool(skipped)
    assert not list((run / "analysis").glob(".*"))  # no temporary files left behind
    assert cli.main(["analyze", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a run folder" in err[0]


def test_analyze_refuses_a_run_that_never_turned(tmp_path):
    case = loads_case("seed = 1\n[drum]\nradius = 0.05\nlength = 0.02\nrpm = 30.0\n"
                      "[[particles]]\nshape = \"sphere\"\ncount = 2\nequivalent_diameter = 0.002\n")
    (tmp_path / "case.toml").write_text(case_to_toml(case))
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=1e-3)
    particles = {"species": np.zeros(2, np.int64), "template": np.zeros(2, np.int64), "radius": np.full(2, 1e-3),
                 "mass": np.full(2, 1e-5)}
    with TrajectoryWriter(tmp_path / "trajectory.h5", particles,
                          [("s", "0" * 64, np.asarray(mesh.vertices), np.asarray(mesh.faces))]) as writer:
        for f in range(3):
            writer.append_frame(0.1 * f, np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros((2, 3)),
                                np.zeros((2, 3)), 0.0)
    with pytest.raises(AnalysisError, match="rotation_start_time"):
        analyze_run(tmp_path)


def test_a_free_space_run_gets_the_measures_that_need_no_drum(tmp_path):
    case = loads_case("seed = 1\n[[particles]]\nshape = \"sphere\"\nequivalent_diameter = 0.002\n"
                      "positions = [[-0.01, 0.0, 0.0], [0.01, 0.0, 0.0]]\n")
    (tmp_path / "case.toml").write_text(case_to_toml(case))
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=1e-3)
    mass = np.full(2, 1e-5)
    particles = {"species": np.array([0, 1]), "template": np.zeros(2, np.int64), "radius": np.full(2, 1e-3),
                 "mass": mass}
    with TrajectoryWriter(tmp_path / "trajectory.h5", particles,
                          [("s", "0" * 64, np.asarray(mesh.vertices), np.asarray(mesh.faces))]) as writer:
        for f in range(4):
            v = np.array([[0.1 * f, 0, 0], [-0.1 * f, 0, 0]])
            writer.append_frame(1.0 + 0.1 * f, np.array([[-0.01, 0, 0], [0.01, 0, 0]]),
                                np.tile([1.0, 0, 0, 0], (2, 1)), v, np.zeros((2, 3)), 0.0)
    metrics = analyze_run(tmp_path, plots=True)
    assert metrics["repose_angle_deg"] is None and metrics["notes"]
    np.testing.assert_allclose(metrics["kinetic_energy"]["time"], [0.0, 0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(metrics["kinetic_energy"]["translational"], [0.5 * 2e-5 * (0.1 * f) ** 2
                                                                            for f in range(4)], rtol=1e-12)
    assert metrics["mixing_rate"] is None  # one particle per cube: the Lacey index is undefined


def test_repose_in_a_small_drum_uses_narrow_columns(tmp_path):
    """R = 6 diameters (the demo's drum): the default 2-diameter columns leave too few
    surface points; analyze switches to 1-diameter columns and recovers the angle."""
    rng = np.random.default_rng(5)
    radius, drum_r, n = 1.5e-3, 0.018, 1500
    slope = math.tan(math.radians(35.0))
    points = []
    while len(points) < n:
        x, y = rng.uniform(-drum_r, drum_r, 2)
        if math.hypot(x, y) < drum_r - radius and y + radius < slope * x - 0.002:
            points.append((x, y, rng.uniform(-0.004, 0.004)))
    base = np.array(points)
    case = loads_case(f"seed = 1\n[drum]\nradius = {drum_r}\nlength = 0.012\nrpm = 30.0\n[[particles]]\n"
                      f"shape = \"sphere\"\ncount = 40\nequivalent_diameter = {2 * radius}\n")
    (tmp_path / "case.toml").write_text(case_to_toml(case))
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    species = (base[:, 0] >= 0).astype(np.int64)
    particles = {"species": species, "template": np.zeros(n, np.int64), "radius": np.full(n, radius),
                 "mass": np.full(n, 1e-5)}
    with TrajectoryWriter(tmp_path / "trajectory.h5", particles,
                          [("s", "0" * 64, np.asarray(mesh.vertices), np.asarray(mesh.faces))]) as writer:
        writer.set_species(species, rotation_start_time=0.0)
        for f in range(3):
            writer.append_frame(0.1 * f, base, np.tile([1.0, 0, 0, 0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)),
                                0.0)
    from lsdem.analysis import measures

    with pytest.raises(ValueError):  # the measure's defaults cannot fit this bed
        measures.repose_angle(base, np.full(n, radius), drum_r)
    assert analyze_run(tmp_path, window=(0.0, 0.2))["repose_angle_deg"] == pytest.approx(35.0, abs=1.5)


def _rms_misfit(metrics, m0):
    time, lacey = np.array(metrics["lacey"]["time"]), np.array(metrics["lacey"]["M"])
    model = m0 + (1.0 - m0) * np.asarray([math.erf(metrics["mixing_rate"] * t) for t in time])
    return float(np.sqrt(np.mean((lacey - model) ** 2)))


def test_metrics_say_which_fit_and_how_good(synthetic_run, capsys):
    run, _ = synthetic_run
    paper = analyze_run(run)
    assert paper["mixing_model"] == "erf(M_r t)" and paper["mixing_m0"] == 0.0
    assert paper["mixing_rate_stderr"] > 0
    assert paper["mixing_rate_residual"] == pytest.approx(_rms_misfit(paper, 0.0), rel=1e-9)
    # --fit-m0: M0 is the first frame's measured index, and the residual is that model's.
    assert cli.main(["analyze", str(run), "--fit-m0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    measured = json.loads((run / "analysis" / "metrics.json").read_text())
    assert summary["mixing_model"] == measured["mixing_model"] == "M0 + (1 - M0) erf(M_r t)"
    assert measured["mixing_m0"] == measured["lacey"]["M"][0] != 0.0
    assert summary["mixing_rate_residual"] == measured["mixing_rate_residual"]
    assert measured["mixing_rate_residual"] == pytest.approx(_rms_misfit(measured, measured["mixing_m0"]), rel=1e-9)
    assert measured["mixing_rate"] != paper["mixing_rate"]


def test_a_study_passes_fit_m0_to_analyze_and_reports_the_residual(synthetic_run, tmp_path):
    import shutil

    from lsdem.study import CaseSpec, StudyError, load_study, run_case

    (tmp_path / "base.toml").write_text((synthetic_run[0] / "case.toml").read_text())
    (tmp_path / "study.toml").write_text('case = "base.toml"\n[sweep]\n"drum.rpm" = [30.0]\n'
                                         "[analysis]\nplots = false\nfit_m0 = true\n")
    assert load_study(tmp_path / "study.toml").fit_m0 is True
    (tmp_path / "bad.toml").write_text('case = "base.toml"\n[sweep]\n"drum.rpm" = [30.0]\n[analysis]\nfit_m0 = 1\n')
    with pytest.raises(StudyError, match="fit_m0 = 1 must be true or false"):
        load_study(tmp_path / "bad.toml")
    # A finished run without its analysis: run_case only analyses it.
    run = tmp_path / "run"
    shutil.copytree(synthetic_run[0], run, ignore=shutil.ignore_patterns("analysis"))
    (run / "provenance.json").write_text(json.dumps({"status": "completed"}))
    spec = CaseSpec("one", {}, (), str(run / "case.toml"), str(run), str(tmp_path / "one.log"), 1, None, False,
                    fit_m0=True)
    row = run_case(spec)
    assert row["status"] == "completed", row.get("error")
    metrics = json.loads((run / "analysis" / "metrics.json").read_text())
    assert metrics["mixing_model"] == "M0 + (1 - M0) erf(M_r t)"
    assert row["mixing_m0"] == metrics["mixing_m0"] == metrics["lacey"]["M"][0]
    assert row["mixing_rate_residual"] == metrics["mixing_rate_residual"] > 0
