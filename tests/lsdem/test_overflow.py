"""No contact is dropped when a contact search finds more nodes than the scratch holds.

A Simulation given 16 rows of contact scratch (``contact_capacity``) on a bed of touching
level-set ellipsoids (600 nodes; a contact has ~15-30 nodes within the band) overflows it; the
call is undone, the scratch grown and the call run again, so the state, the contact slots and
the forces are bit for bit those of the default 512 rows, which never overflow here. A run
through ``lsdem.run`` says so on stderr and in provenance.json, and writes the same frames.
"""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lsdem import simulation
from lsdem.case import loads_case
from lsdem.run import Run
from lsdem.simulation import MaterialLaw, Simulation, Walls
from lsdem.state import Particles, State
from lsdem.write.trajectory import read_trajectory
from shtools import shape as S
from shtools import template as T

R = 2e-3
RHO = 2500.0
SMALL = 16  # rows: a contact of these beds holds more nodes within the band
STATE = ("position", "velocity", "quaternion", "angular_momentum", "force", "torque")


@pytest.fixture(scope="module", autouse=True)
def _one_thread(single_thread):
    """Eight bodies: one thread (tests/lsdem/conftest.py)."""


@pytest.fixture(scope="module")
def ellipsoid():
    return T.build_template(S.Ellipsoid(0.8 * R, R, 1.25 * R), node_count=600)


def bed(template, spacing, seed, capacity=None, speed=0.3):
    """Eight ellipsoids on a 2 x 2 x 2 lattice ``spacing`` equivalent radii apart (seeded jitter,
    orientations and spins), moving towards the centre at 0.3 m/s, over a floor, under gravity."""
    rng = np.random.default_rng(seed)
    lattice = np.array([[i, j, k] for i in range(2) for j in range(2) for k in range(2)], dtype=float)
    n = len(lattice)
    x = (lattice - 0.5) * spacing * R + rng.uniform(-0.05, 0.05, (n, 3)) * R
    mass, inertia = RHO * template.volume, RHO * template.principal_moments
    particles = Particles(np.zeros(n, np.int64), np.arange(n) % 2, np.full(n, mass), np.tile(inertia, (n, 1)),
                          np.full(n, template.equivalent_radius), np.full(n, template.bounding_radius))
    velocity = -speed * x / np.linalg.norm(x, axis=1)[:, None]
    state = State(x, velocity, Rotation.random(n, random_state=seed).as_quat(scalar_first=True),
                  rng.normal(size=(n, 3)) * inertia * 20.0, np.zeros((n, 3)), np.zeros((n, 3)))
    floor = Walls().with_plane((0.0, -(0.65 * spacing + 1.0) * R, 0.0), (0.0, 1.0, 0.0), -10)
    return Simulation([template], particles, state, MaterialLaw(1e7, 0.3, 0.3, 0.002, 0.3, 0.3), walls=floor,
                      gravity=(0.0, -9.81, 0.0), dt=2e-6, contact_capacity=capacity)


def assert_same_bits(a, b):
    for name in STATE:
        np.testing.assert_array_equal(getattr(a.state, name), getattr(b.state, name), err_msg=name)
    for name, array in a.contact_arrays().items():
        np.testing.assert_array_equal(array, b.contact_arrays()[name], err_msg=name)
    np.testing.assert_array_equal(a.omega, b.omega)
    assert a.drum_angle == b.drum_angle and a.rebuilds == b.rebuilds


def test_scratch_grown_inside_advance_gives_the_bits_of_ample_scratch(ellipsoid):
    """The bodies start apart and collide during the calls: the overflow is met inside ``advance``,
    after steps that changed the state, the slots and the pair list (rebuilds), all undone."""
    ample, small = bed(ellipsoid, 2.4, 0, speed=0.6), bed(ellipsoid, 2.4, 0, capacity=SMALL, speed=0.6)
    assert small.contact_capacity == SMALL and small.scratch_growths == []  # no contact yet
    assert_same_bits(ample, small)
    first_growth = None
    for call in range(6):
        ample.advance(120)
        small.advance(120)
        assert_same_bits(ample, small)
        if small.scratch_growths and first_growth is None:
            first_growth = (call, small.rebuilds)
    contacts = ample.contacts()
    print(f"\n{len(contacts['i'])} contacts, {ample.rebuilds} rebuilds; growths {small.scratch_growths} "
          f"from call {first_growth and first_growth[0]} (after {first_growth and first_growth[1]} rebuilds)")
    assert first_growth is not None, "the small scratch never overflowed: the test proves nothing"
    assert first_growth[0] > 0 and first_growth[1] > 0  # met in a later call, with the pair list rebuilt
    assert len(contacts["i"]) >= 2
    assert small.contact_capacity > SMALL and small.overflow > 0
    assert ample.scratch_growths == [] and ample.overflow == 0 and ample.contact_capacity == 512
    rows = [before for before, _, _ in small.scratch_growths[1:]] + [small.contact_capacity]
    assert [after for _, after, _ in small.scratch_growths] == rows  # each growth starts where the last ended


def test_scratch_grown_at_the_first_forces_gives_the_bits_of_ample_scratch(ellipsoid):
    """Bodies overlapping from the start: ``evaluate_forces`` (at construction) overflows."""
    ample, small = bed(ellipsoid, 2.2, 0), bed(ellipsoid, 2.2, 0, capacity=SMALL)
    assert small.scratch_growths and small.scratch_growths[0][0] == SMALL
    assert np.abs(ample.state.force).max() > 0.0
    assert_same_bits(ample, small)
    ample.advance(200)
    small.advance(200)
    assert_same_bits(ample, small)


def test_scratch_grows_no_further_than_the_largest_body(ellipsoid):
    """Deep overlaps (up to 0.3 R): the scratch grows at most to the node count of a body, where no
    search can drop a node, and a Simulation with that many rows copies nothing."""
    small = bed(ellipsoid, 2.0, 0, capacity=SMALL)
    small.advance(100)
    assert small.node_limit == len(ellipsoid.nodes)
    assert small.scratch_growths and small.contact_capacity <= small.node_limit
    ample = bed(ellipsoid, 2.0, 0, capacity=small.node_limit)
    ample.advance(100)
    assert ample.scratch_growths == []
    assert_same_bits(ample, small)


PILE = """
seed = 2
[[particles]]
shape = "{shape}"
positions = [[0.0, 0.00255, 0.0], [0.0, 0.00255, 0.0051], [0.0, 0.00715, 0.00255]]
velocities = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -0.5, 0.0]]
[[walls]]
type = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
[levelset]
nodes = 600
cells_per_diameter = 20
[time]
gravity = [0.0, -9.81, 0.0]
settle = 0.0
duration = 0.002
[output]
frame_interval = 0.0005
checkpoint_interval = 0.0
"""


def test_a_run_reports_the_grown_scratch_and_writes_the_frames_of_ample_scratch(tmp_path, monkeypatch, capfd):
    """Three prolate ellipsoids (2.5 x 2.5 x 5 mm, the long axis along x): two side by side just
    above a floor, the third falling onto them at 0.5 m/s, run through lsdem.run with the default
    scratch and with 16 rows (the collision overflows them inside ``advance``)."""
    from pathlib import Path

    shape = Path(__file__).resolve().parents[2] / "cases" / "shapes" / "ellipsoid_2.5_2.5_5.toml"
    case = loads_case(PILE.format(shape=shape))

    def run(name):
        folder = tmp_path / name
        run = Run.start(case, folder, threads=1, command_line=["test"])
        assert run.execute() == "completed"
        return folder, capfd.readouterr().err

    ample_dir, ample_err = run("ample")
    monkeypatch.setattr(simulation, "PENETRATION_CAPACITY", SMALL)
    small_dir, small_err = run("small")
    assert "contact scratch grown" not in ample_err
    said = [line for line in small_err.splitlines() if "contact scratch grown to" in line]
    print("\n" + "\n".join(said))
    assert said and "no contact was dropped" in said[0]
    record = json.loads((small_dir / "provenance.json").read_text())["contact_scratch"]
    assert len(record["growths"]) == len(said) and record["growths"][0]["rows_before"] == SMALL
    assert record["growths"][0]["first_step"] > 0  # met in a call of advance, not at the first forces
    assert record["rows"] == record["growths"][-1]["rows"] > SMALL
    assert json.loads((ample_dir / "provenance.json").read_text())["contact_scratch"] == {"rows": 512,
                                                                                          "growths": []}
    a, b = read_trajectory(ample_dir / "trajectory.h5"), read_trajectory(small_dir / "trajectory.h5")
    assert len(a["frames/time"]) >= 5 and a["contacts/i"].size > 0
    frames = [key for key in a if key.startswith(("frames/", "contacts/"))]
    assert "frames/position" in frames and "contacts/normal_force" in frames
    for key in frames:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
