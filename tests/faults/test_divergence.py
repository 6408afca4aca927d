"""Divergence is caught, not written (issue 6, point 3).

Each health check of ``Run._check_health`` is provoked through the CLI: a
time step far beyond the automatic one (an overlap beyond 10% of a radius,
particles thrown out of the drum, the integrator gaining energy), a particle
given a huge initial velocity, a template whose level set is broken
(non-finite forces) and explicit positions that overlap. Each run must stop
with exit status 2 and one line naming the step, the particles and the likely
cause; the frames, thermo rows and checkpoints written before are kept whole
and nothing of the bad state is written.
"""

import dataclasses
import json
import re

import numpy as np
import pandas as pd
import pytest

import faultkit
from faultkit import run_cli
from lsdem.run import OVERLAP_CEILING, OVERLAP_LIMIT, overlap_limit
from lsdem.write.checkpoint import list_checkpoints, load_checkpoint
from lsdem.write.trajectory import read_trajectory

STEP = re.compile(r"at step (\d+) \(t = ")
KEPT = re.compile(r"the last good checkpoint \(step (\d+)\) is kept and this step's frame was not written")

pytestmark = pytest.mark.usefixtures("one_thread")


def error_line(status, err):
    assert status == 2, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("lsdem run: error:")]
    assert len(lines) == 1, err
    # the run's own progress lines come before; the error is the last thing said
    assert err.strip().splitlines()[-1] == lines[0]
    return lines[0]


def assert_nothing_bad_written(run_dir, line, case_path, overrides=()):
    """The step named is past everything written: frames, thermo rows and checkpoints stop before it,
    and every frame written is healthy."""
    from lsdem.case import load_case
    from lsdem.run import Schedule, build_templates, time_step

    step = int(STEP.search(line).group(1))
    case = load_case(case_path, overrides=overrides)
    dt = time_step(case, build_templates(case)[0])[0]
    schedule = Schedule(case, dt)
    data = read_trajectory(run_dir / "trajectory.h5")
    frame_steps = np.arange(0, step, schedule.frame_every)  # every frame before the bad step, none at it
    np.testing.assert_array_equal(data["frames/time"], frame_steps * dt)
    for key in ("frames/position", "frames/velocity", "frames/quaternion", "frames/angular_velocity"):
        assert np.all(np.isfinite(data[key])), key
    if case.drum is not None:
        r = np.hypot(data["frames/position"][..., 0], data["frames/position"][..., 1])
        assert np.all(r < case.drum.radius), "a frame shows a particle outside the drum"
    thermo = pd.read_csv(run_dir / "thermo.csv")
    assert thermo["step"].tolist() == frame_steps.tolist()
    limit = json.loads((run_dir / "provenance.json").read_text())["overlap_limit"]
    assert OVERLAP_LIMIT <= limit <= OVERLAP_CEILING
    assert (thermo["max_overlap_ratio"] <= limit).all()
    kept = [s for s, _ in list_checkpoints(run_dir)]
    expected = [s for s in range(0, step, schedule.checkpoint_every) if s > 0][-case.output.checkpoints_kept:]
    assert kept == expected, (kept, expected)
    if kept:
        assert int(KEPT.search(line).group(1)) == kept[-1]
        clock = load_checkpoint(list_checkpoints(run_dir)[-1][1])[0]
        assert clock.frames <= data["frames_complete"]
    else:
        assert "no checkpoint was written yet and this step's frame was not written" in line
    return step


DRUM = dict(settle=0.3, duration=0.2, frame=0.002, checkpoint=0.004)


@pytest.mark.parametrize("dt, check, needles", [
    ("2e-3", "overlap", ("overlaps", "% of the smaller radius (limit 15.3%")),
    ("1e-3", "left", ("left the drum", "the drum has R = 0.02 m")),
    ("2e-4", "energy", ("the energy (kinetic + gravitational + elastic) rose from", "more than the drum can supply")),
])
def test_a_huge_time_step_is_caught(dt, check, needles, tmp_path, capfd):
    case_path = faultkit.write_case(tmp_path, **DRUM)
    run_dir = tmp_path / "run"
    overrides = [f"time.dt={dt}"]
    status, err = run_cli(capfd, "run", case_path, "--out", run_dir, "--set", overrides[0])
    line = error_line(status, err)
    for needle in needles:
        assert needle in line, line
    assert re.search(r"particle(\(s\)|s)? \[?\d", line), f"no particle named: {line}"
    assert f"the time step (time.dt) {float(dt):.3g} s" in line and "is probably too large for" in line, line
    assert 'try time.dt = "auto"' in line
    assert_nothing_bad_written(run_dir, line, case_path, overrides)


FALL = """\
seed = 1
[drum]                 # the paper's drum and material (Table 2), without damping
radius = 0.1
length = 0.05
rpm = 30.0
[material]
damping_normal = 0.0
[[particles]]
shape = "sphere"
equivalent_diameter = 0.004
positions = [[0.0, -0.09, 0.0]]
velocities = [[0.0, -1.95, 0.0]]
[levelset]
cells_per_diameter = 10
nodes = 100
[time]
settle = 0.0065
duration = 0.0
[output]
frame_interval = 2e-5
checkpoint_interval = 0.0
contacts = false
"""


def test_a_soft_sphere_hitting_the_wall_as_fast_as_a_fall_across_the_drum_is_healthy(tmp_path, capfd):
    """At E = 1e7 Pa a sphere hitting the wall at the speed of a fall across the paper's drum
    (1.95 m/s from 0.194 m) overlaps it by 13.6 % of its radius without damping (9.6 % with
    C_n = 0.3; a 2000-sphere fill reached 10.5 %): sound physics (the time step is 1/22 of the
    Hertz time) that a fixed 10 % limit stopped. The run's limit is twice the Hertz wall overlap
    at its speed bound (here the initial speed + the fall + the wall speed, so the ceiling)."""
    from lsdem import drum
    from lsdem.case import load_case
    from reference.mapping import impact_ode

    case_path = tmp_path / "fall.toml"
    case_path.write_text(FALL)
    status, err = run_cli(capfd, "run", case_path, "--out", tmp_path / "run")
    assert status == 0, err
    limit, speed = overlap_limit(load_case(case_path))
    assert speed == pytest.approx(1.95 + np.sqrt(4 * 9.81 * 0.1) + np.pi * 0.1, rel=1e-12)
    assert limit == min(OVERLAP_CEILING, 2 * drum.hertz_wall_overlap_ratio(2500.0, 1e7, 0.3, speed)) == 0.5
    assert f"health: overlaps up to 50% of the smaller radius (2 x a Hertz wall impact at {speed:.3g} m/s" in err
    assert json.loads((tmp_path / "run" / "provenance.json").read_text())["overlap_limit"] == limit
    deepest = pd.read_csv(tmp_path / "run" / "thermo.csv")["max_overlap_ratio"].max()
    radius, mass = 0.002, 2500.0 * 4.0 / 3.0 * np.pi * 0.002 ** 3
    hit = np.sqrt(1.95 ** 2 + 2 * 9.81 * (0.1 - radius - 0.09))
    ode = impact_ode(1e7 / (2 * (1 - 0.3 ** 2)), radius, mass, 0.0, hit)[2] / radius
    # frames every 2e-5 s sample the 5e-4 s contact within 0.2 % of its deepest point
    assert deepest == pytest.approx(ode, rel=1e-2) and OVERLAP_LIMIT < deepest < limit


THROWN = """\
seed = 1
[drum]
radius = 0.02
length = 0.01
rpm = 30.0
[[particles]]
shape = "sphere"
equivalent_diameter = 0.004
positions = [[0.0, 0.0, 0.0], [0.0, -0.015, 0.0]]
velocities = [[{speed}, 0.0, 0.0], [0.0, 0.0, 0.0]]
[levelset]
cells_per_diameter = 10
nodes = 100
[time]
settle = 0.01
duration = 0.01
[output]
frame_interval = 0.002
checkpoint_interval = 0.004
"""


def test_a_particle_thrown_out_of_the_drum_is_caught(tmp_path, capfd):
    case_path = tmp_path / "thrown.toml"
    case_path.write_text(THROWN.format(speed=5000.0))
    status, err = run_cli(capfd, "run", case_path, "--out", tmp_path / "run")
    line = error_line(status, err)
    assert "particle(s) [0] left the drum" in line, line
    assert "the initial velocities are too high (up to 5000 m/s)" in line
    step = assert_nothing_bad_written(tmp_path / "run", line, case_path)
    assert step > 0


def test_overlapping_initial_positions_write_nothing(tmp_path, capfd):
    case_path = tmp_path / "overlap.toml"
    text = THROWN.format(speed=0.0).replace("[0.0, -0.015, 0.0]]", "[0.0032, 0.0, 0.0]]")  # 0.8 diameters apart
    case_path.write_text(text)
    status, err = run_cli(capfd, "run", case_path, "--out", tmp_path / "run")
    line = error_line(status, err)
    radius, distance = 0.002, 0.0032
    share = 100 * (2 * radius - distance) / radius  # Hertz overlap: the sum of both radii less the distance
    assert f"at the start (t = 0): particle 0 overlaps particle 1 by {share:.3g}% of the smaller radius" in line, line
    assert "the initial positions overlap" in line and "nothing was written" in line
    assert not (tmp_path / "run").exists()


BROKEN = """\
seed = 1
[[particles]]
shape = "broken.h5"
positions = [[-0.004, 0.0, 0.0], [0.004, 0.0, 0.0]]
velocities = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]
[time]
gravity = [0.0, 0.0, 0.0]
settle = 0.0
duration = 0.02
[output]
frame_interval = 0.002
checkpoint_interval = 0.004
"""


def test_a_bad_template_giving_non_finite_forces_is_caught(tmp_path, capfd):
    """An ellipsoid template whose level set reads -1e300 inside: the first touch gives infinite forces."""
    from shtools import levelset, template as templates
    from shtools.shape import Ellipsoid

    good = templates.build_template(Ellipsoid(2.5e-3, 2e-3, 1.6e-3), name="broken", node_count=100,
                                    cells_per_diameter=10)
    grid = good.grid
    broken = dataclasses.replace(good, grid=levelset.LevelSetGrid(grid.origin, grid.spacing,
                                                                   np.where(grid.values < 0, -1e300, grid.values)))
    templates.save(broken, tmp_path / "broken.h5")  # a consistent file: its content hash matches
    case_path = tmp_path / "broken.toml"
    case_path.write_text(BROKEN)
    status, err = run_cli(capfd, "run", case_path, "--out", tmp_path / "run")
    line = error_line(status, err)
    assert re.search(r"non-finite [a-z_, ]*position[a-z_, ]* of particle\(s\) \[0, 1\]", line), line
    assert "or a bad template (broken: check its level set and nodes)" in line
    assert_nothing_bad_written(tmp_path / "run", line, case_path)
