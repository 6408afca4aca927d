"""``--model multisphere`` in LIGGGHTS and YADE: clump decks from a tiny case, runs, parsing.

A handful of ellipsoid clumps (cases/shapes/ellipsoid_2.5_2.5_5.toml, 10 spheres fitted by
shtools.multisphere, ``edt``) dropped in a small turning drum for 0.1 s in both engines: the run
folders hold one clump per particle, unit quaternions, the clump mass is the particle's
(density_scale of the deck), and ``lsdem analyze``'s readers take them. Physics: one clump falling
freely for 0.1 s moves g t^2 / 2 within 1 % and keeps its (tilted) orientation in both engines.
"""

import json
import math

import h5py
import numpy as np
import pytest

from refharness import REPO
from reference.deck import read_deck
from reference.engines import run_deck, write_deck

SHAPE = REPO / "cases" / "shapes" / "ellipsoid_2.5_2.5_5.toml"
G = 9.81
ENGINES = ("liggghts", "yade")

DRUM = f"""# five ellipsoid clumps dropped into a small drum turning at 30 rpm (0.05 s settle, 0.05 s turn)
seed = 3
[drum]
radius = 0.02
length = 0.012
rpm = 30.0
[[particles]]
shape = "{SHAPE}"
count = 5
[time]
dt = 2e-5
gravity = [0.0, -{G}, 0.0]
settle = 0.05
settle_mode = "time"
duration = 0.05
[output]
frame_interval = 0.01
checkpoint_interval = 0.0
contacts = true
"""

# tilted 40 deg about z and 25 deg about x: the clump's long (x) axis is off every world axis
Q = (np.array([math.cos(0.35), 0.0, 0.0, math.sin(0.35)]), np.array([math.cos(0.22), math.sin(0.22), 0.0, 0.0]))
Q_FALL = np.array([Q[0][0] * Q[1][0], Q[0][0] * Q[1][1], Q[0][3] * Q[1][1], Q[0][3] * Q[1][0]])

FALL = f"""# one ellipsoid clump falling freely for 0.1 s (no walls, no contacts)
seed = 1
[[particles]]
shape = "{SHAPE}"
positions = [[0.001, 0.002, -0.003]]
orientations = [{Q_FALL.tolist()}]
[time]
dt = 2e-5
gravity = [0.0, -{G}, 0.0]
settle = 0.0
duration = 0.1
[output]
frame_interval = 0.01
checkpoint_interval = 0.0
"""


def _deck_run_parse(case_text, engine, tmp, spheres=10):
    case = tmp / "case.toml"
    case.write_text(case_text)
    deck, run = tmp / "deck", tmp / "run"
    write_deck(case, engine, "multisphere", deck, spheres=spheres, clump_method="edt")
    run_deck(deck, quiet=True, timeout=120)
    if engine == "liggghts":
        from reference.liggghts.parse import parse
    else:
        from reference.yade.parse import parse
    parse(deck, run)
    return deck, run


def _engine_runs(tmp_path_factory, case_text, name):
    """{engine: (deck, run)} of ``case_text`` run by each engine, in folders ms_<name>_<engine>."""
    return {engine: _deck_run_parse(case_text, engine, tmp_path_factory.mktemp(f"ms_{name}_{engine}"))
            for engine in ENGINES}


@pytest.fixture(scope="module")
def drums(tmp_path_factory, engines_installed):
    return _engine_runs(tmp_path_factory, DRUM, "drum")


@pytest.fixture(scope="module")
def falls(tmp_path_factory, engines_installed):
    return _engine_runs(tmp_path_factory, FALL, "fall")


@pytest.mark.parametrize("engine", ENGINES)
def test_drum_run_folder_has_the_clumps(drums, engine):
    deck, run = drums[engine]
    record = read_deck(deck)
    assert record["model"] == "multisphere" and record["n_particles"] == 5
    assert (deck / record["clumps"][0]["file"]).is_file()
    header = (deck / record["files"]["input"]).read_text()
    assert "density_scale" in header and "union volume error" in header
    with h5py.File(run / "trajectory.h5") as f:
        q = f["frames/quaternion"][:]
        x = f["frames/position"][:]
        mass = f["particles/mass"][:]
        assert x.shape[1] == 5 and q.shape[1:] == (5, 4) and len(q) >= 10
        assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
        assert np.all(np.isfinite(x))
        # inside the drum at the end (nothing escaped), and the clumps fell to the bottom half
        assert np.all(np.hypot(x[-1, :, 0], x[-1, :, 1]) < 0.02) and np.all(x[-1, :, 1] < 0.0)
    # clump mass = particle mass: the deck's density correction on the fitted union volume
    fit = record["clumps"][0]
    density = 2500.0 if "density" not in record["mapping"].get("values", {}) else record["mapping"]["values"]["density"]
    union_mass = density * fit["density_scale"] * fit["report"]["volume_union"]
    assert np.allclose(union_mass, mass, rtol=1e-6)
    assert abs(fit["report"]["volume_error"]) < 0.05


@pytest.mark.parametrize("engine", ENGINES)
def test_engine_clump_mass_is_the_particles(drums, engine):
    deck, _ = drums[engine]
    with np.load(deck / "particles.npz") as data:
        mass = data["mass"]
    log = (deck / "stdout.log").read_text()
    if engine == "liggghts":
        # "inserted 1 particle templates (mass M) at step 1" per insertion fix
        inserted = [float(line.split("(mass ")[1].split(")")[0]) for line in log.splitlines()
                    if "particle templates (mass" in line and "inserted 1 " in line]
        assert len(inserted) == 5
        assert np.allclose(sorted(inserted), sorted(mass), rtol=1e-5)
    else:
        # YADE integrates the member union itself (grid): with the density correction it is the particle's mass
        ratios = [float(line.rsplit("ratio ", 1)[1].rstrip(")")) for line in log.splitlines() if "set to the particle" in line]
        assert len(ratios) == 5
        assert np.allclose(ratios, 1.0, atol=0.01)


@pytest.mark.parametrize("engine", ENGINES)
def test_free_fall_clump(falls, engine):
    deck, run = falls[engine]
    with h5py.File(run / "trajectory.h5") as f:
        t = f["frames/time"][:]
        x = f["frames/position"][:, 0]
        q = f["frames/quaternion"][:, 0]
    assert t[-1] == pytest.approx(0.1)
    drop = x[0, 1] - x[-1, 1]
    expected = 0.5 * G * t[-1] ** 2
    print(f"\n{engine}: free fall {drop:.6e} m, g t^2/2 = {expected:.6e} m, relative {drop / expected - 1:+.2e}")
    assert drop == pytest.approx(expected, rel=0.01)
    assert np.allclose(x[:, [0, 2]], [0.001, -0.003], atol=1e-6)
    # the start pose is lsdem's, and without contacts the orientation stays constant
    assert abs(abs(float(np.dot(q[0], Q_FALL))) - 1.0) < 1e-6
    assert np.all(np.abs(np.abs(q @ Q_FALL) - 1.0) < 1e-6)


@pytest.mark.parametrize("engine", ENGINES)
def test_analyze_reads_the_clump_run(drums, engine):
    from lsdem.analysis.analyze import analyze_run

    _, run = drums[engine]
    metrics = analyze_run(run)
    assert metrics["engine"] == engine
    assert metrics["frames"] >= 5  # the turning part (0.05 s, a frame every 0.01 s)
    assert math.isfinite(metrics["mean_coordination_number"])


def test_cli_deck_options(tmp_path, capsys):
    """`lsdem reference deck --model multisphere --spheres K --clump-method surface` writes a K-sphere clump."""
    from lsdem.cli import main

    case = tmp_path / "fall.toml"
    case.write_text(FALL)
    out = tmp_path / "deck"
    assert main(["reference", "deck", str(case), "--engine", "liggghts", "--model", "multisphere", "--spheres", "4",
                 "--clump-method", "surface", "--out", str(out)]) == 0
    record = read_deck(out)
    assert record["clumps"][0]["spheres"] == 4 and record["clumps"][0]["report"]["method"] == "surface"
    script = (out / "in.liggghts").read_text()
    assert "particletemplate/multisphere" in script and "fix integr all multisphere" in script
    assert "nve/sphere" not in script
    assert len((out / "clump_0.liggghts").read_text().split("\n")) == 5
    try:
        status = main(["reference", "deck", str(case), "--engine", "yade", "--model", "multisphere", "--spheres", "0",
                       "--out", str(tmp_path / "bad")])
    except SystemExit as error:  # argparse's one-line usage error
        status = error.code
    assert status == 2
