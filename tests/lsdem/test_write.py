"""Run-folder writers: trajectory.h5, the ParaView companion, thermo.csv, checkpoints, provenance."""

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
import pyvista as pv
import trimesh
from hypothesis import HealthCheck, given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from lsdem import provenance
from lsdem.contacts import ContactStore
from lsdem.state import Clock, Particles, State, rotate
from lsdem.write import (CheckpointError, ParaviewWriter, ThermoWriter, TrajectoryError, TrajectoryWriter,
                         frame_contacts, latest_checkpoint, list_checkpoints, load_checkpoint, load_latest, read_pvd,
                         read_trajectory, save_checkpoint, template_record)

REPO_ROOT = Path(__file__).resolve().parents[2]


def _icosphere(level, radius):
    mesh = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _templates():
    v0, f0 = _icosphere(1, 1e-3)
    v1, f1 = _icosphere(2, 1.5e-3)
    v1 = v1 * [1.0, 0.7, 0.5]  # an ellipsoid, so that the rotation shows
    return [("sphere", "a" * 64, v0, f0, "templates/sphere.h5"), ("ellipsoid", "b" * 64, v1, f1)]


def _unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _particles(n, rng, templates=(0, 1)):
    template = np.asarray([templates[k % len(templates)] for k in range(n)], dtype=np.int64)
    return Particles(template=template, species=(np.arange(n) % 2).astype(np.int64),
                     mass=rng.uniform(1e-5, 2e-5, n), inertia=rng.uniform(1e-12, 3e-12, (n, 3)),
                     radius=rng.uniform(1e-3, 1.5e-3, n), bounding_radius=rng.uniform(1.5e-3, 2e-3, n))


def _state(n, rng):
    return State(position=rng.normal(size=(n, 3)) * 0.01, velocity=rng.normal(size=(n, 3)),
                 quaternion=_unit_quaternions(rng, n), angular_momentum=rng.normal(size=(n, 3)) * 1e-10,
                 force=rng.normal(size=(n, 3)), torque=rng.normal(size=(n, 3)))


def _contacts(m, n, rng):
    normal = rng.normal(size=(m, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    j = rng.integers(-3, n, m)
    if m:
        j[0] = -10  # a flat wall keeps its id
    return {"i": rng.integers(0, n, m), "j": j, "normal_force": rng.uniform(0, 1, m), "normal": normal}


def _write_run(path, particles, states, contact_lists, templates=None):
    with TrajectoryWriter(path, particles, templates or _templates(), frames_expected=len(states)) as writer:
        for f, (state, contacts) in enumerate(zip(states, contact_lists)):
            writer.append(0.01 * f, state, particles.inertia, 0.1 * f, contacts)
    return path


# ---------------------------------------------------------------- trajectory


def test_trajectory_round_trip_shapes_dtypes_and_values(tmp_path, rng):
    n = 7
    particles = _particles(n, rng)
    states = [_state(n, rng) for _ in range(4)]
    counts = [0, 5, 0, 40]
    contacts = [None if m == 0 and f == 0 else _contacts(m, n, rng) for f, m in enumerate(counts)]
    path = _write_run(tmp_path / "trajectory.h5", particles, states, contacts)

    data = read_trajectory(path)
    assert data["attrs"] == {"format": "lsdem-trajectory", "version": 1, "engine": "lsdem"}
    assert data["frames_complete"] == 4
    expected = {"particles/species": ((n,), np.int64), "particles/template": ((n,), np.int64),
                "particles/radius": ((n,), np.float64), "particles/mass": ((n,), np.float64),
                "frames/time": ((4,), np.float64), "frames/position": ((4, n, 3), np.float64),
                "frames/quaternion": ((4, n, 4), np.float64), "frames/velocity": ((4, n, 3), np.float64),
                "frames/angular_velocity": ((4, n, 3), np.float64), "frames/drum_angle": ((4,), np.float64),
                "contacts/frame_offset": ((5,), np.int64), "contacts/i": ((45,), np.int64),
                "contacts/j": ((45,), np.int64), "contacts/normal_force": ((45,), np.float64),
                "contacts/normal": ((45, 3), np.float64)}
    for key, (shape, dtype) in expected.items():
        assert data[key].shape == shape, key
        assert data[key].dtype == dtype, key
    np.testing.assert_array_equal(data["particles/species"], particles.species)
    np.testing.assert_array_equal(data["particles/mass"], particles.mass)
    np.testing.assert_array_equal(data["particles/radius"], particles.radius)
    np.testing.assert_array_equal(data["frames/time"], 0.01 * np.arange(4))
    np.testing.assert_array_equal(data["frames/drum_angle"], 0.1 * np.arange(4))
    for f, state in enumerate(states):
        np.testing.assert_array_equal(data["frames/position"][f], state.position)
        np.testing.assert_array_equal(data["frames/quaternion"][f], state.quaternion)
        np.testing.assert_array_equal(data["frames/velocity"][f], state.velocity)
        np.testing.assert_array_equal(data["frames/angular_velocity"][f], state.angular_velocity(particles.inertia))
    # CSR offsets with frames of zero and many contacts
    np.testing.assert_array_equal(data["contacts/frame_offset"], [0, 0, 5, 5, 45])
    for f, m in enumerate(counts):
        got = frame_contacts(data, f)
        assert len(got["i"]) == m
        if m:
            np.testing.assert_array_equal(got["i"], contacts[f]["i"])
            np.testing.assert_array_equal(got["normal_force"], contacts[f]["normal_force"])
            np.testing.assert_array_equal(got["normal"], contacts[f]["normal"])
            j = contacts[f]["j"]
            np.testing.assert_array_equal(got["j"], np.where(np.isin(j, [-1, -2, -3]), -1, j))
            assert got["j"][0] == -10 and not np.isin(got["j"], [-2, -3]).any()
    templates = data["templates"]
    assert [t["name"] for t in templates] == ["sphere", "ellipsoid"]
    assert [t["file"] for t in templates] == ["templates/sphere.h5", ""]
    assert templates[1]["content_hash"] == "b" * 64
    np.testing.assert_array_equal(templates[0]["vertices"], _templates()[0][2])
    assert templates[1]["faces"].dtype == np.int64 and templates[1]["faces"].shape == (320, 3)


def test_reading_a_selection_of_frames_repacks_the_contacts(tmp_path, rng):
    n = 5
    particles = _particles(n, rng)
    counts = [3, 0, 7, 2]
    contacts = [_contacts(m, n, rng) for m in counts]
    path = _write_run(tmp_path / "t.h5", particles, [_state(n, rng) for _ in counts], contacts)
    full = read_trajectory(path)
    for selection, index in ((slice(1, 3), [1, 2]), ([3, 0, -2], [3, 0, 2]), (slice(None, None, -1), [3, 2, 1, 0])):
        part = read_trajectory(path, frames=selection)
        np.testing.assert_array_equal(part["frames/time"], full["frames/time"][index])
        np.testing.assert_array_equal(part["frames/position"], full["frames/position"][index])
        assert part["contacts/frame_offset"][0] == 0 and len(part["contacts/frame_offset"]) == len(index) + 1
        for k, f in enumerate(index):
            for key, value in frame_contacts(full, f).items():
                np.testing.assert_array_equal(frame_contacts(part, k)[key], value)
    assert "contacts/i" not in read_trajectory(path, contacts=False)


_CRASH_SCRIPT = """
import os, sys
import numpy as np
sys.path.insert(0, {root!r})
from lsdem.state import Particles, State
from lsdem.write.trajectory import TrajectoryWriter, _contact_arrays

rng = np.random.default_rng(1)
n = 4
particles = Particles(np.zeros(n, np.int64), np.arange(n) % 2, np.ones(n), np.ones((n, 3)), np.ones(n), np.ones(n))
v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
writer = TrajectoryWriter({path!r}, particles, [("tri", "0" * 64, v, f)])
def state(k):
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    return State(np.full((n, 3), float(k)), np.zeros((n, 3)), q, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
for k in range(3):
    c = {{"i": np.zeros(k, int), "j": np.ones(k, int), "normal_force": np.ones(k), "normal": np.ones((k, 3))}}
    writer.append(float(k), state(k), particles.inertia, 0.0, c)
# frame 3: data written and flushed, then killed before the counter is raised
s = state(3)
writer._write_frame(3.0, 0.0, {{"position": s.position, "quaternion": s.quaternion, "velocity": s.velocity,
                     "angular_velocity": s.velocity}}, _contact_arrays({{"i": np.zeros(9, int), "j": np.ones(9, int),
                     "normal_force": np.ones(9), "normal": np.ones((9, 3))}}))
os._exit(9)
"""


def test_a_killed_run_leaves_only_complete_frames_and_resumes_cleanly(tmp_path):
    path = tmp_path / "trajectory.h5"
    script = _CRASH_SCRIPT.format(root=str(REPO_ROOT), path=str(path))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 9, done.stderr
    with h5py.File(path, "r") as h5:  # the partial frame is there, but not counted
        assert h5["frames/position"].shape[0] == 4 and h5["frames"].attrs["complete"] == 3
    data = read_trajectory(path)
    assert data["frames_complete"] == 3
    np.testing.assert_array_equal(data["frames/time"], [0.0, 1.0, 2.0])
    assert data["frames/position"].shape == (3, 4, 3)
    np.testing.assert_array_equal(data["contacts/frame_offset"], [0, 0, 1, 3])
    assert len(data["contacts/i"]) == 3

    with pytest.raises(TrajectoryError, match="4 frames"):
        TrajectoryWriter.open_existing(path, 4)
    with TrajectoryWriter.open_existing(path, 3) as writer:
        q = np.tile([1.0, 0, 0, 0], (4, 1))
        writer.append_frame(3.0, np.full((4, 3), 30.0), q, np.zeros((4, 3)), np.zeros((4, 3)), 0.5,
                            {"i": [1], "j": [-2], "normal_force": [2.0], "normal": [[0, 0, 1.0]]})
    data = read_trajectory(path)
    np.testing.assert_array_equal(data["frames/time"], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(data["frames/position"][3], 30.0)
    np.testing.assert_array_equal(data["contacts/frame_offset"], [0, 0, 1, 3, 4])
    np.testing.assert_array_equal(data["contacts/j"][-1:], [-1])


_KILL_SCRIPT = """
import sys
import numpy as np
sys.path.insert(0, {root!r})
from lsdem.state import Particles
from lsdem.write.trajectory import TrajectoryWriter

n = 3000
rng = np.random.default_rng(0)
particles = Particles(np.zeros(n, np.int64), np.arange(n) % 2, np.ones(n), np.ones((n, 3)), np.ones(n), np.ones(n))
v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
writer = TrajectoryWriter({path!r}, particles, [("tri", "0" * 64, v, f)])
q = np.tile([1.0, 0, 0, 0], (n, 1))
k = 0
while True:
    m = int(rng.integers(0, 5000))
    c = {{"i": np.zeros(m, int), "j": np.ones(m, int), "normal_force": np.full(m, float(k)), "normal": np.ones((m, 3))}}
    writer.append_frame(float(k), np.full((n, 3), float(k)), q, rng.normal(size=(n, 3)), np.zeros((n, 3)), 0.0, c)
    k += 1
    print(k, flush=True)
"""


def test_sigkill_during_writing_leaves_a_consistent_file(tmp_path):
    path = tmp_path / "trajectory.h5"
    script = _KILL_SCRIPT.format(root=str(REPO_ROOT), path=str(path))
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        for line in process.stdout:
            if int(line) >= 12:
                break
    finally:
        process.kill()  # SIGKILL, somewhere inside a later frame
        process.wait()
    data = read_trajectory(path)
    frames = data["frames_complete"]
    assert frames >= 12
    np.testing.assert_array_equal(data["frames/time"], np.arange(frames))
    assert np.all(data["frames/position"] == np.arange(frames)[:, None, None])
    offsets = data["contacts/frame_offset"]
    assert offsets[-1] == len(data["contacts/normal_force"])
    for f in range(frames):
        assert np.all(data["contacts/normal_force"][offsets[f]:offsets[f + 1]] == f)
    with TrajectoryWriter.open_existing(path, frames - 2) as writer:
        assert writer.frames == frames - 2
    assert read_trajectory(path)["frames_complete"] == frames - 2


def test_unbumped_counter_in_process(tmp_path, rng):
    n = 3
    particles = _particles(n, rng)
    path = tmp_path / "t.h5"
    writer = TrajectoryWriter(path, particles, _templates())
    writer.append(0.0, _state(n, rng), particles.inertia, 0.0)
    writer._commit = lambda: None  # frame data reaches the file, the counter does not move
    writer.append(1.0, _state(n, rng), particles.inertia, 0.0, _contacts(4, n, rng))
    writer.close()
    data = read_trajectory(path)
    assert data["frames_complete"] == 1 and data["frames/position"].shape == (1, n, 3)
    np.testing.assert_array_equal(data["contacts/frame_offset"], [0, 0])


def test_truncation_on_resume_then_appending_has_no_gaps_or_duplicates(tmp_path, rng):
    n = 6
    particles = _particles(n, rng)
    states = [_state(n, rng) for _ in range(6)]
    contacts = [_contacts(m, n, rng) for m in (2, 0, 4, 1, 3, 5)]
    path = _write_run(tmp_path / "t.h5", particles, states, contacts)
    with TrajectoryWriter.open_existing(path, 3) as writer:
        assert writer.frames == 3
        for f in range(3, 6):  # the resumed run recomputes the same frames
            writer.append(0.01 * f, states[f], particles.inertia, 0.1 * f, contacts[f])
    resumed = read_trajectory(path)
    original = read_trajectory(_write_run(tmp_path / "ref.h5", particles, states, contacts))
    for key, value in original.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(resumed[key], value, err_msg=key)
    with TrajectoryWriter.open_existing(path, 0):
        pass
    empty = read_trajectory(path)
    assert empty["frames/position"].shape == (0, n, 3) and list(empty["contacts/frame_offset"]) == [0]


def test_trajectory_writer_rejects_bad_input(tmp_path, rng):
    n = 3
    particles = _particles(n, rng)
    with TrajectoryWriter(tmp_path / "t.h5", particles, _templates()) as writer:
        with pytest.raises(ValueError, match="position"):
            writer.append_frame(0, np.zeros((2, 3)), np.zeros((n, 4)), np.zeros((n, 3)), np.zeros((n, 3)), 0)
        with pytest.raises(ValueError, match="normal_force"):
            writer.append(0, _state(n, rng), particles.inertia, 0, {"i": [0], "j": [1], "normal": [[1, 0, 0]]})
        assert writer.frames == 0
    with pytest.raises(ValueError, match="template indices"):
        TrajectoryWriter(tmp_path / "u.h5", particles, _templates()[:1])


def test_reading_something_else_names_the_file(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(ValueError, match="notes.h5"):
        read_trajectory(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5.create_dataset("x", data=[1])
    with pytest.raises(ValueError, match=r"other\.h5.*not a trajectory"):
        read_trajectory(other)
    with pytest.raises(ValueError, match="other.h5"):
        TrajectoryWriter.open_existing(other, 0)
    with pytest.raises(FileNotFoundError, match="missing.h5"):
        read_trajectory(tmp_path / "missing.h5")


def test_template_record_is_a_coarse_body_frame_mesh():
    from shtools.shape import Ellipsoid
    from shtools.template import build_template

    template = build_template(Ellipsoid(1e-3, 0.8e-3, 0.5e-3), mesh_level=2, distance_mesh_level=2,
                              cells_per_diameter=8, node_count=50)
    name, content_hash, vertices, faces, file = template_record(template, "ell.h5", level=1)
    assert (name, content_hash, file) == (template.name, template.content_hash, "ell.h5")
    assert vertices.shape == (42, 3) and faces.shape == (80, 3)
    # in the principal frame the extents are ordered like the semi-axes
    np.testing.assert_allclose(np.sort(np.abs(vertices).max(axis=0)), [0.5e-3, 0.8e-3, 1e-3], rtol=1e-6)


# ---------------------------------------------------------------- ParaView


def test_paraview_frames_and_collection(tmp_path, rng):
    n = 5
    particles = _particles(n, rng)
    templates = _templates()
    writer = ParaviewWriter(tmp_path, templates)
    states = [_state(n, rng) for _ in range(3)]
    for f, state in enumerate(states):
        writer.append(0.5 * f, state, template=particles.template, species=particles.species)

    root = ET.parse(tmp_path / "trajectory.pvd").getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    listed = [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]
    assert listed == [(0.5 * f, f"paraview/frame_{f:06d}.vtp") for f in range(3)]
    assert sorted(p.name for p in (tmp_path / "paraview").iterdir()) == [f"frame_{f:06d}.vtp" for f in range(3)]

    nv = np.array([len(t[2]) for t in templates])[particles.template]
    nf = np.array([len(t[3]) for t in templates])[particles.template]
    mesh = pv.read(tmp_path / "paraview" / "frame_000002.vtp")
    assert mesh.n_points == nv.sum() and mesh.n_cells == nf.sum()
    np.testing.assert_array_equal(mesh.cell_data["species"], np.repeat(particles.species, nf))
    np.testing.assert_allclose(mesh.cell_data["speed"], np.repeat(np.linalg.norm(states[2].velocity, axis=1), nf))
    start = np.concatenate([[0], np.cumsum(nv)])
    p = 3
    vertices = templates[particles.template[p]][2]
    expected = rotate(np.tile(states[2].quaternion[p], (len(vertices), 1)), vertices) + states[2].position[p]
    np.testing.assert_allclose(mesh.points[start[p]:start[p + 1]], expected, rtol=0, atol=1e-6)  # VTK stores float32

    writer.truncate(1)
    assert [e[0] for e in read_pvd(tmp_path / "trajectory.pvd")] == [0]
    assert sorted(p.name for p in (tmp_path / "paraview").iterdir()) == ["frame_000000.vtp"]
    resumed = ParaviewWriter.open_existing(tmp_path, templates, keep_frames=1)
    resumed.append(0.5, states[1], template=particles.template, species=particles.species)
    entries = read_pvd(tmp_path / "trajectory.pvd")
    assert [(e[0], e[1]) for e in entries] == [(0, 0.0), (1, 0.5)]
    leftovers = [p.name for p in tmp_path.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]
    assert leftovers == []


def test_paraview_single_template_has_n_times_v_points(tmp_path, rng):
    n = 9
    v, f = _icosphere(1, 1e-3)
    particles = _particles(n, rng, templates=(0,))
    state = _state(n, rng)
    with ParaviewWriter(tmp_path, [(v, f)]) as writer:
        path = writer.append(0.0, state.position, state.quaternion, state.velocity,
                             template=particles.template, species=particles.species)
    mesh = pv.read(path)
    assert mesh.n_points == n * len(v) and mesh.n_cells == n * len(f)
    assert set(mesh.cell_data.keys()) >= {"species", "speed"}
    # a fresh writer starts over
    ParaviewWriter(tmp_path, [(v, f)])
    assert read_pvd(tmp_path / "trajectory.pvd") == [] and not list((tmp_path / "paraview").iterdir())


# ---------------------------------------------------------------- thermo


def _row(step):
    return {"step": step, "time": step * 1e-6, "kinetic_translational": 0.1 / (step + 1),
            "kinetic_rotational": 1e-3 * step, "contacts": 3 * step, "wall_contacts": step,
            "max_overlap_ratio": 0.01, "steps_per_second": 1234.5}


def test_thermo_append_truncate_and_reopen(tmp_path):
    path = tmp_path / "thermo.csv"
    with ThermoWriter(path) as writer:
        for step in range(0, 500, 100):
            writer.write(_row(step))
        table = pd.read_csv(path)  # flushed row by row: readable while open
        assert list(table.columns) == ["step", "time", "kinetic_translational", "kinetic_rotational", "contacts",
                                       "wall_contacts", "max_overlap_ratio", "steps_per_second"]
        assert list(table["step"]) == [0, 100, 200, 300, 400]
        writer.truncate(after_step=200)
        writer.write(**_row(300))
        with pytest.raises(ValueError, match="unknown"):
            writer.write(_row(400), extra=1)
    table = pd.read_csv(path)
    assert list(table["step"]) == [0, 100, 200, 300]
    assert table["time"].tolist() == [s * 1e-6 for s in (0, 100, 200, 300)]  # exact round trip
    assert path.read_text().count("step,") == 1

    with open(path, "a") as handle:  # a killed run's half-written row
        handle.write("400,0.0004,0.1")
    with ThermoWriter(path) as writer:
        writer.write(_row(400))
    assert list(pd.read_csv(path)["step"]) == [0, 100, 200, 300, 400]
    with pytest.raises(ValueError, match="header"):
        ThermoWriter(path, columns=("step", "time"))


# ---------------------------------------------------------------- checkpoints


def _store_arrays(rng, pairs, particles=5, walls=3, patches=4):
    """The arrays a checkpoint keeps of a contact store (ContactStore.SAVED), random: ``pairs``
    pairs of ``particles`` particles, ``walls`` walls, ``patches`` slots each."""
    def floats(*shape):
        return rng.normal(size=shape)

    return {"pairs": np.sort(rng.integers(0, particles, (pairs, 2)), axis=1),
            "pair_count": rng.integers(0, patches + 1, pairs), "pair_geometry": floats(pairs, patches, 9),
            "pair_spring": floats(pairs, patches, 3), "pair_force": floats(pairs, 3),
            "pair_torque": floats(pairs, 2, 3), "reference": floats(particles, 3),
            "wall_count": rng.integers(0, patches + 1, (particles, walls)),
            "wall_geometry": floats(particles, walls, patches, 9), "wall_spring": floats(particles, walls, patches, 3)}


def _clock(step, seed=3):
    generator = np.random.default_rng(seed)
    generator.random(5)
    return Clock(step=step, time=step * 1.2345678901234567e-6, drum_angle=0.1 * step + 1e-17, frames=step // 7,
                 rotating=bool(step % 2), rng_state=generator.bit_generator.state)


_floats = hnp.arrays(np.float64, st.tuples(st.integers(1, 12), st.just(3)),
                     elements=st.floats(allow_nan=True, allow_infinity=True, width=64))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(position=_floats, data=st.data())
def test_checkpoint_round_trip_is_bit_exact(tmp_path_factory, position, data):
    run = tmp_path_factory.mktemp("run")
    n = len(position)
    arrays = [position] + [data.draw(hnp.arrays(np.float64, (n, 3), elements=st.floats(width=64)))
                           for _ in range(4)]
    quaternion = data.draw(hnp.arrays(np.float64, (n, 4), elements=st.floats(-1, 1)))
    state = State(arrays[0], arrays[1], quaternion, arrays[2], arrays[3], arrays[4])
    pairs = data.draw(st.integers(0, 20))
    rng = np.random.default_rng(pairs)
    contacts = _store_arrays(rng, pairs, particles=n)
    clock = _clock(data.draw(st.integers(0, 10**9)))
    extra = {"seed": 12345678901234567890, "drum_rpm": 0.1 + 0.2, "note": "x", "verlet_reference": arrays[1][::-1].copy(),
             "flag": np.float64(0.7)}
    path = save_checkpoint(run, clock, state, contacts, extra)
    assert path.name == f"step_{clock.step:010d}.h5"
    clock2, state2, contacts2, extra2 = load_checkpoint(path)
    assert clock2 == clock
    for key in ("position", "velocity", "quaternion", "angular_momentum", "force", "torque"):
        a, b = getattr(state, key), getattr(state2, key)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), key
    assert sorted(contacts2) == sorted(ContactStore.SAVED)
    for key in ContactStore.SAVED:
        a, b = contacts[key], contacts2[key]
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), key
    assert extra2["seed"] == extra["seed"] and extra2["drum_rpm"] == extra["drum_rpm"] and extra2["note"] == "x"
    assert extra2["verlet_reference"].tobytes() == extra["verlet_reference"].tobytes()
    assert extra2["flag"] == 0.7
    # the RNG continues where it left off
    resumed = np.random.default_rng()
    resumed.bit_generator.state = clock2.rng_state
    original = np.random.default_rng(3)
    original.random(5)
    np.testing.assert_array_equal(resumed.random(4), original.random(4))
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temp files


def _small(rng, n=4):
    return _state(n, rng), _store_arrays(rng, 6, particles=n)


def test_checkpoints_keep_the_last_k(tmp_path, rng):
    state, contacts = _small(rng)
    for step in range(0, 600, 100):
        save_checkpoint(tmp_path, _clock(step), state, contacts, {}, keep=3)
    assert [s for s, _ in list_checkpoints(tmp_path)] == [300, 400, 500]
    assert latest_checkpoint(tmp_path).name == "step_0000000500.h5"
    # resuming from 400 and checkpointing again drops the abandoned step 500
    save_checkpoint(tmp_path, _clock(450), state, contacts, {}, keep=3)
    assert [s for s, _ in list_checkpoints(tmp_path)] == [300, 400, 450]
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "step_0000000300.h5", "step_0000000400.h5", "step_0000000450.h5"]
    assert latest_checkpoint(tmp_path / "nowhere") is None


def test_a_corrupt_latest_checkpoint_falls_back_to_the_previous(tmp_path, rng):
    state, contacts = _small(rng)
    for step in (10, 20, 30):
        save_checkpoint(tmp_path, _clock(step), state, contacts, {"k": step})
    folder = tmp_path / "checkpoints"
    # flip one byte inside the stored positions of step 30
    newest = folder / "step_0000000030.h5"
    with h5py.File(newest, "r") as h5:
        offset = h5["state/position"].id.get_offset()
    with open(newest, "r+b") as handle:
        handle.seek(offset + 5)
        byte = handle.read(1)
        handle.seek(offset + 5)
        handle.write(bytes([byte[0] ^ 0xFF]))
    with pytest.raises(CheckpointError, match=r"step_0000000030\.h5.*sha256"):
        load_checkpoint(newest)
    assert latest_checkpoint(tmp_path).name == "step_0000000020.h5"
    # a truncated file (killed during a copy) is skipped too, and so are temp files
    middle = folder / "step_0000000020.h5"
    middle.write_bytes(middle.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="step_0000000020"):
        load_checkpoint(middle)
    (folder / ".step_0000000040.h5.abc.tmp").write_bytes(b"partial")
    found = latest_checkpoint(tmp_path)
    assert found.name == "step_0000000010.h5"
    assert load_checkpoint(found)[3] == {"k": 10}
    path, clock, *_ = load_latest(tmp_path)
    assert path == found and clock.step == 10
    # the next save removes the stale temp file
    save_checkpoint(tmp_path, _clock(40), state, contacts, {})
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]


def test_load_checkpoint_rejects_foreign_files(tmp_path):
    other = tmp_path / "x.h5"
    with h5py.File(other, "w") as h5:
        h5["a"] = 1
    with pytest.raises(CheckpointError, match="x.h5"):
        load_checkpoint(other)


def test_a_checkpoint_of_the_older_format_is_refused_by_name(tmp_path, rng, monkeypatch):
    """Format 1 kept the contacts among the extra arrays beside an empty ContactHistory; this
    build keeps the contact store in its own group and cannot resume such a file: loading it
    says which file, and that its format is older."""
    from lsdem.write import checkpoint

    state, contacts = _small(rng)
    monkeypatch.setattr(checkpoint, "VERSION", 1)
    path = save_checkpoint(tmp_path, _clock(10), state, contacts, {})
    monkeypatch.setattr(checkpoint, "VERSION", 2)
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and "format version 1 is older than this build's 2" in message
    assert latest_checkpoint(tmp_path) is None  # not a checkpoint this build can resume


# ---------------------------------------------------------------- provenance


def test_provenance_record(tmp_path):
    record = provenance.collect(["lsdem", "run", "case.toml"], threads=4, extra={"case": "demo"})
    with provenance.phase(record, "fill"):
        pass
    with provenance.phase(record, "fill"):
        pass
    with provenance.phase(record, "rotate"):
        sum(range(1000))
    provenance.finish(record)
    path = provenance.write(tmp_path, record)
    back = json.loads(path.read_text())
    assert set(back["versions"]) >= {"python", "numpy", "numba", "h5py", "lsdem"}
    assert back["command_line"] == ["lsdem", "run", "case.toml"] and back["threads"] == 4
    assert back["host"] and back["case"] == "demo" and back["status"] == "completed"
    assert set(back["phases"]) == {"fill", "rotate"} and all(v >= 0 for v in back["phases"].values())
    assert back["start_time"] <= back["end_time"] and back["wall_seconds"] >= 0
    assert [p.name for p in tmp_path.iterdir()] == ["provenance.json"]
    with pytest.raises(ValueError, match="threads"):
        provenance.collect([], 1, extra={"threads": 2})
