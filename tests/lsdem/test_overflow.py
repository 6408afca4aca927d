"""No contact is dropped when a contact search finds more nodes than the scratch holds.

A Simulation given 16 rows of contact scratch (``contact_capacity``) on a bed of touching
level-set ellipsoids (600 nodes; a contact has ~15-30 nodes within the band) overflows it; the
call is undone, the scratch grown and the call run again, so the state, the contact slots and
the forces are bit for bit those of the default 512 rows, which never overflow here. A run
through ``lsdem.run`` says so on stderr and in provenance.json, and writes the same frames.

A node cache (kernels.narrowphase.select_nodes, walls.select_wall_nodes) holds int16 node
indices: a body of more than 32768 nodes (the case key allows 81920) keeps no cache whose
candidates reach past index 32767, so its contacts are those of testing every node.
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
    copies = []
    ample._changed_in_place = lambda: copies.append(1) or Simulation._changed_in_place(ample)
    ample.advance(100)
    assert ample.scratch_growths == [] and copies == []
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


MANY_NODES = 34000  # past the 32767 node indices a node cache's int16 holds (33000 .. 33999 are targets)


@pytest.fixture(scope="module")
def many_nodes():
    """An ellipsoid of MANY_NODES nodes and a Simulation of two of them over a floor (building
    its TemplateTable takes most of this test's time)."""
    template = T.build_template(S.Ellipsoid(0.8 * R, R, 1.25 * R), node_count=MANY_NODES, cells_per_diameter=10)
    n = 2
    mass, inertia = RHO * template.volume, RHO * template.principal_moments
    particles = Particles(np.zeros(n, np.int64), np.zeros(n, np.int64), np.full(n, mass), np.tile(inertia, (n, 1)),
                          np.full(n, template.equivalent_radius), np.full(n, template.bounding_radius))
    state = State(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 4 * R]]), np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)),
                  np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    floor = Walls().with_plane((0.0, -2 * R, 0.0), (0.0, 1.0, 0.0), -10)
    sim = Simulation([template], particles, state, MaterialLaw(1e7, 0.3, 0.3, 0.002, 0.3, 0.3), walls=floor,
                     dt=1e-6, skin=2 * R)
    return template, sim


def _uncached(sim, x, q, wall=None):
    """(overlaps, node indices in the band) of body 0 against body 1 (at x[1], q[1]) or against
    ``wall`` by the kernels that test every node (no cache)."""
    from lsdem.kernels import narrowphase, walls as wall_kernels
    from lsdem.kernels.bundles import Grid, Work

    tab, capacity, patches = sim.table, sim.node_limit, narrowphase.MAX_PATCHES
    scratch = (np.full(capacity, -1, np.int64), np.zeros(capacity), np.zeros((capacity, 6)), np.zeros((capacity, 3)),
               np.zeros(capacity, np.int64), np.zeros(capacity, np.int64), np.zeros(capacity, np.int64),
               np.zeros(patches, np.int64), np.zeros(narrowphase.fit_scratch(capacity)), np.zeros(patches),
               np.zeros((patches, 3)), np.zeros((patches, 3)), np.zeros((patches, 3)), np.zeros((patches, 3)))
    e_star = sim.material.effective_modulus
    if wall is None:
        grid = Grid(False, tab.radius[0], tab.lipschitz[0], tab.grid_values, tab.grid_offset[0],
                    *(int(d) for d in tab.grid_dims[0]), tab.grid_origin[0], tab.grid_spacing[0], tab.bounding_radius[0])
        count, _ = narrowphase.levelset_pair(
            tab.nodes, tab.node_normals, (tab.node_offset[0], tab.node_offset[1]), tab.link[0], x[0], q[0], e_star,
            0.5 * tab.radius[0], grid, x[1], q[1], Work(*scratch))
    else:
        count, _ = wall_kernels.wall_contacts(wall, False, tab.radius[0], tab.bounding_radius[0], x[0], q[0], tab.nodes,
                                              tab.node_normals, (tab.node_offset[0], tab.node_offset[1]), tab.link[0],
                                              e_star, Work(*scratch))
    return np.sort(scratch[9][:count]), scratch[0][scratch[0] >= 0] - tab.node_offset[0]


@pytest.mark.parametrize("partner", ["body", "floor"])
def test_node_caches_of_templates_past_int16_drop_no_contact(many_nodes, partner):
    """A node cache holds int16 node indices. Body 0 turned so that one of its nodes past index
    32767 faces the partner (the other body, or the floor), approached to 0.8 cache margins
    (the cache is chosen there) and then through contact within the margin (the cache stands):
    every contact equals that of the kernels that test every node, at every distance."""
    from lsdem.kernels import step as step_kernels

    template, sim = many_nodes
    margin = step_kernels.CACHE_MARGIN * template.equivalent_radius
    floor = sim.walls.rows[0]
    compared = beyond = 0
    for k, target in enumerate(range(33000, MANY_NODES, 200)):
        q = Rotation.random(2, random_state=k).as_quat(scalar_first=True)
        node = sim.table.nodes[sim.table.node_offset[0] + target]  # grouped by direction bin
        if partner == "body":
            direction = Rotation.from_quat(q[0], scalar_first=True).apply(node)
            direction /= np.linalg.norm(direction)
        else:  # turn body 0 so that the node points down
            down = Rotation.align_vectors([[0.0, -1.0, 0.0]], [node])[0]
            q[0] = down.as_quat(scalar_first=True)
            direction = np.array([0.0, -1.0, 0.0])

        def place(distance):
            """Body 0 ``distance`` from body 1 (both well above the floor at y = -2 R), or above the
            floor (body 1 beside it, bounding spheres apart)."""
            if partner == "body":
                return np.array([[0.0, 4 * R, 0.0], [0.0, 4 * R, 0.0] + distance * direction])
            return np.array([[0.0, -2 * R + distance, 0.0], [0.0, 0.0, 4 * R]])

        near, far = 0.5 * R, 3 * R  # bisect for the distance where a node first enters the band
        while far - near > 1e-3 * margin:
            middle = 0.5 * (near + far)
            if len(_uncached(sim, place(middle), q, None if partner == "body" else floor)[1]):
                near = middle
            else:
                far = middle
        touch = far
        # a new pose: no contact history, and caches chosen afresh at the first distance
        sim.state.quaternion[:] = q
        sim.state.position[:] = place(touch + 0.8 * margin)
        sim._build_pairs()  # a fresh contact store: no slots, empty node caches
        assert len(sim.contact_store.pairs) == 1
        past = False
        for distance in np.linspace(touch + 0.8 * margin, touch - 0.15 * margin, 6):
            sim.state.position[:] = place(distance)
            sim.evaluate_forces()
            want, band = _uncached(sim, sim.state.position, q, None if partner == "body" else floor)
            got = sim.contacts()
            got = np.sort(got["overlap"][(got["j"] >= 0) == (partner == "body")])
            np.testing.assert_array_equal(got, want, err_msg=f"node {target}, {(distance - touch) / margin:+.2f} margins")
            compared += len(want)
            past = past or bool(np.any(band > 32767))
        beyond += past
    print(f"\n{partner}: {compared} contacts compared; nodes past index 32767 in the band for {beyond} of the 5 targets")
    assert compared >= 5 and beyond >= 2
