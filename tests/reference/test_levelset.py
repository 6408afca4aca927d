"""Level-set spheres in YADE (``--engine yade --model levelset``) against lsdem's level-set
sphere and the Table 1 ODE.

The impact case (cases/reference/levelset_wall.toml): a 4 mm sphere, Table 2 material without
friction, head-on on the plane y = 0 at 1 m/s, no gravity, dt = 1e-6 s, a frame every step.
lsdem runs it on its level-set path (the shape is an ellipsoid spec with equal semi-axes,
cases/reference/levelset_sphere_2mm.toml; 1000 nodes, 30 cells per diameter); YADE runs a
``levelSetBody`` sphere with the same node count and grid spacing on a ``Wall``. Both go
through the harness (deck -> run -> parse) and are measured by reference.impact.

Tolerances: restitution and contact time within 1 % of the ODE (e = 0.4231, t_c = 5.354e-4 s)
in both engines, so within 2 % of each other.

* lsdem: its level-set contact is the fitted law (lsdem/kernels/narrowphase.py): a patch's
  overlap is that of the surfaces (a weighted fit of the nodes' depths on the tricubic grid),
  not the deepest node's, so the contact starts and ends with the true overlap. Its own impact
  tests (tests/lsdem/test_impact.py) hold level-set spheres on a wall to 1 % in e and t_c in
  six poses at 500-2000 nodes (measured within 0.25 %); this test holds the harness's run to
  the same 1 %. The duration is counted in whole steps, 0.19 % of t_c.
* YADE: its ``Ig2_Wall_LevelSet_ScGeom`` contact is one point, the deepest node against the
  plane, with that node's distance from the centre as the contact radius. For a sphere that
  does not turn (a head-on, frictionless hit) the deepest node is one node throughout, and a
  node off the contact axis only shifts the overlap by a constant: the impact in the shifted
  overlap is the same ODE, so e and t_c do not change; what is left is the radius of that node
  (the grid's zero set) entering R*, and the pose. In this pose and four random ones (measured
  2026-12, Rotation.random seeds 11/22/33/44) YADE stays within 1 %: e -0.74..+0.44 %, t_c
  -0.08..+0.85 %, so 1 % holds it here as it holds lsdem (lsdem in the same five poses: e
  -0.08..-0.07 %, t_c -0.08..+0.10 %).

Measured here (1000 nodes): lsdem e = 0.4228 (-0.08 %), t_c = 5.350e-4 s (-0.08 %);
YADE e = 0.4207 (-0.57 %), t_c = 5.350e-4 s (-0.08 %).

Non-spherical templates (cases/reference/levelset_ellipsoid_floor.toml): one prolate ellipsoid
(2.5 x 2.5 x 5 mm, 200 nodes) whose YADE body is built from lsdem's own grid (distField) and
nodes (surfNodes). The deck's script reports what YADE built (dumps/shapes.json): lsdem's
nodes and grid exactly, YADE's distance() = lsdem's trilinear phi, lsdem's mass, inertia and
orientation. Dropped tilted onto a floor it lands when lsdem's lowest node reaches the floor
(which tells a wrong body frame apart) and rests on its side at ~2.5 mm in both engines.
Spun off its principal axes in free space (cases/reference/levelset_ellipsoid_spin.toml) it
precesses alike in both (YADE's angular momentum set from lsdem's inertia and spin).

Slow: a settling bed of 12 level-set spheres in a box of five ``Wall``s
(cases/reference/levelset_bed.toml), and one of 12 ellipsoids
(cases/reference/levelset_bed_ellipsoids.toml): final bed height and coordination number per
engine; lsdem lists exactly the spheres' touching pairs, YADE misses some between its nodes,
so the spheres' coordination numbers are compared by touching pairs, beyond lsdem's own scatter.
"""

import math
from pathlib import Path

import pytest

from refharness import CASES, run_engine, run_lsdem
from reference import mapping
from reference.engines import write_deck
from reference.errors import ReferenceError
from reference.impact import measure_impact

R, RHO, E, NU = 2e-3, 2500.0, 1e7, 0.3
E_STAR = E / (2 * (1 - NU ** 2))
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3
CASE = CASES / "levelset_wall.toml"

_measured = {}


def measured(engine, tmp_path_factory):
    if engine not in _measured:
        out = tmp_path_factory.mktemp(f"levelset_wall_{engine}")
        if engine == "lsdem":
            run = run_lsdem(CASE, out / "run")
        else:
            run = run_engine(CASE, "yade", out, model="levelset")[1]
        _measured[engine] = measure_impact(run)
    return _measured[engine]


@pytest.fixture(scope="module")
def ode():
    return mapping.impact_ode(E_STAR, R, MASS, 0.3, 1.0)


def _report(engine, got, ode):
    e, t_c, _ = ode
    print(f"\nlevel-set sphere on a wall, {engine:5s}: e = {got['e']:.5f} (ODE {e:.5f}, {got['e'] / e - 1:+.2%}), "
          f"t_c = {got['duration']:.4e} s (ODE {t_c:.4e}, {got['duration'] / t_c - 1:+.2%})")


def test_yade_deck_is_a_level_set_deck(tmp_path):
    record = write_deck(CASE, "yade", "levelset", tmp_path / "deck")
    assert record["model"] == "levelset"
    assert record["levelset"] == {"nodes": 1000, "cells_per_diameter": 30, "nodes_path": 2,
                                  "lsdem_exact_spheres": False}
    script = (tmp_path / "deck" / "script.py").read_text()
    assert "NODES = 1000" in script and "CELLS_PER_DIAMETER = 30" in script
    assert "levelSetBody(\"sphere\"" in script and "verletDist=0" in script
    assert "Ig2_Wall_LevelSet_ScGeom" in script
    # the sphere decks' Wall material (YADE's R* = r/2 at a Wall, as for spheres)
    ew, nuw = mapping.yade_wall_material(E, NU, mapping.WALL_RADIUS_FACTOR)
    values = record["mapping"]["values"]
    assert values["wall_young"] == pytest.approx(ew) and values["wall_poisson"] == pytest.approx(nuw)


def test_yade_level_set_wall_impact_matches_the_ode(tmp_path_factory, yade_installed, ode):
    got = measured("yade", tmp_path_factory)
    _report("yade", got, ode)
    assert got["e"] == pytest.approx(ode[0], rel=0.01)
    assert got["duration"] == pytest.approx(ode[1], rel=0.01)


def test_lsdem_level_set_wall_impact_matches_the_ode(tmp_path_factory, ode):
    got = measured("lsdem", tmp_path_factory)
    _report("lsdem", got, ode)
    assert got["e"] == pytest.approx(ode[0], rel=0.01)
    assert got["duration"] == pytest.approx(ode[1], rel=0.01)


def test_yade_and_lsdem_level_set_spheres_agree(tmp_path_factory, yade_installed):
    """Each within 1 % of the ODE, so within 2 % of each other."""
    ours, theirs = measured("lsdem", tmp_path_factory), measured("yade", tmp_path_factory)
    assert theirs["e"] == pytest.approx(ours["e"], rel=0.02)
    assert theirs["duration"] == pytest.approx(ours["duration"], rel=0.02)


# ---------------------------------------------------------------------------------------------
# a non-spherical template: lsdem's grid and nodes as a YADE LevelSet (one ellipsoid on a floor)
# ---------------------------------------------------------------------------------------------

FLOOR = CASES / "levelset_ellipsoid_floor.toml"
B, C = 2.5e-3, 5e-3  # the ellipsoid's short and long semi-axes (m); lsdem's body x is the long axis
G = 9.81


def rotation(q):
    """The body -> world rotation matrix of a unit quaternion (w, x, y, z)."""
    import numpy as np

    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def packing_of(case_path):
    from lsdem.case import load_case
    from reference.packing import initial_packing

    return initial_packing(load_case(case_path))


@pytest.fixture(scope="module")
def floor_runs(tmp_path_factory, yade_installed):
    """The ellipsoid-on-a-floor case through YADE (deck -> run -> parse) and through lsdem."""
    import time

    out = tmp_path_factory.mktemp("levelset_ellipsoid_floor")
    began = time.perf_counter()
    deck, yade_run = run_engine(FLOOR, "yade", out / "yade", model="levelset")
    middle = time.perf_counter()
    lsdem_run = run_lsdem(FLOOR, out / "lsdem")
    print(f"\nellipsoid on a floor: YADE deck + run + parse {middle - began:.1f} s, lsdem "
          f"{time.perf_counter() - middle:.1f} s")
    return {"deck": deck, "yade": yade_run, "lsdem": lsdem_run, "packing": packing_of(FLOOR)}


def test_yade_ellipsoid_deck_carries_lsdem_grid_and_nodes(tmp_path):
    """A non-spherical template is written as lsdem's own grid and nodes (levelset_templates.npz),
    a sphere template still as YADE's levelSetBody sphere."""
    import numpy as np

    record = write_deck(FLOOR, "yade", "levelset", tmp_path / "deck")
    template = packing_of(FLOOR).templates[0]
    (entry,) = record["levelset_templates"]
    assert entry["body"] == "grid" and entry["nodes"] == len(template.nodes) == 200
    assert entry["grid_shape"] == list(template.grid.shape)
    # lsdem's principal frame: the smallest moment about x, the long axis, along body x
    assert np.argmin(template.principal_moments) == 0
    assert np.abs(template.nodes[:, 0]).max() == pytest.approx(C, rel=1e-3)
    assert np.abs(template.nodes[:, 1:]).max() == pytest.approx(B, rel=1e-3)
    with np.load(tmp_path / "deck" / "levelset_templates.npz") as data:
        assert data["template"].tolist() == [0]
        assert np.array_equal(data["t0_values"], template.grid.values)
        assert np.array_equal(data["t0_origin"], template.grid.origin)
        assert float(data["t0_spacing"]) == template.grid.spacing
        assert np.array_equal(data["t0_nodes"], template.nodes)
    script = (tmp_path / "deck" / "script.py").read_text()
    assert "LevelSet(lsGrid=RegularGrid(**grid), distField=field, surfNodes=nodes" in script
    assert "KINDS = ['grid']" in script and "body.aspherical = True" in script
    spheres = write_deck(CASE, "yade", "levelset", tmp_path / "deck_sphere")
    assert [t["body"] for t in spheres["levelset_templates"]] == ["sphere"]
    assert "KINDS = ['sphere']" in (tmp_path / "deck_sphere" / "script.py").read_text()


def test_yade_level_set_check_names_what_cannot_be_written():
    """Grids and node sets YADE's LevelSet cannot take are refused in one line naming the template."""
    from types import SimpleNamespace

    import numpy as np

    from reference.yade.levelset import check

    template = packing_of(FLOOR).templates[0]
    case = SimpleNamespace(drum=None)

    def refused(**changes):
        fields = {"name": "bad", "is_sphere": False, "vertices": template.vertices, "nodes": template.nodes,
                  "equivalent_radius": template.equivalent_radius,
                  "grid": template.grid}
        fields.update(changes)
        with pytest.raises(ReferenceError) as error:
            check(case, SimpleNamespace(templates=[template, SimpleNamespace(**fields)]))
        message = str(error.value)
        assert "\n" not in message and "template 1 (bad)" in message
        return message

    assert "at least 4" in refused(nodes=template.nodes[:3])
    assert "outside the grid" in refused(nodes=template.nodes * 2.0)
    grid = template.grid
    shifted = SimpleNamespace(values=grid.values, origin=grid.origin + 0.9 * (grid.upper - grid.origin),
                              spacing=grid.spacing, shape=grid.shape, interpolate=None)
    assert "outside the grid" in refused(grid=shifted)
    check(case, SimpleNamespace(templates=[template]))  # lsdem's own ellipsoid passes


def test_yade_builds_lsdem_ellipsoid(floor_runs):
    """What YADE built (dumps/shapes.json, written by the deck's script after creating the bodies):
    lsdem's nodes, grid and mass properties, and its distance field is lsdem's trilinear phi."""
    import json

    import numpy as np

    packing = floor_runs["packing"]
    template = packing.templates[0]
    shapes = json.loads((floor_runs["deck"] / "dumps" / "shapes.json").read_text())
    got = shapes["0"]
    h = template.grid.spacing
    # surface nodes: lsdem's, same count, same body-frame positions (no ray-traced nodes of YADE's own)
    nodes = np.array(got["surf_nodes"])
    assert nodes.shape == template.nodes.shape
    np.testing.assert_allclose(nodes, template.nodes, rtol=0, atol=1e-15)
    # the grid: lsdem's origin, spacing and point counts
    np.testing.assert_allclose(got["grid_min"], template.grid.origin, rtol=0, atol=1e-15)
    assert got["grid_spacing"] == pytest.approx(h, rel=1e-14)
    assert got["grid_nGP"] == list(template.grid.shape)
    # YADE's distance() at the probe points is lsdem's trilinear phi (inside and outside points)
    probe = np.array(got["probe"])
    phi = template.grid.interpolate(probe)[0]
    assert np.all(np.isfinite(phi)) and phi.min() < 0 < phi.max()
    np.testing.assert_allclose(got["probe_distance"], phi, rtol=0, atol=1e-9 * h)
    # YADE's own voxel measures of the grid (a voxel is inside when its lowest corner is): volume and
    # principal moments in the same axis order within 1 % (the moments differ by 150 % between axes),
    # centre at YADE's half-voxel offset from lsdem's centroid
    volume, moments = got["volume"], np.array(got["geometric_inertia"])
    print(f"\nYADE voxel volume {volume:.6e} m^3 vs lsdem {template.volume:.6e} ({volume / template.volume - 1:+.3%}); "
          f"moments {moments} vs {template.principal_moments} "
          f"({', '.join(f'{d:+.3%}' for d in moments / template.principal_moments - 1)}) m^5")
    assert volume == pytest.approx(template.volume, rel=0.01)
    np.testing.assert_allclose(moments, template.principal_moments, rtol=0.01)
    assert np.linalg.norm(np.array(got["center"]) - 0.5 * h) < 0.1 * h
    # the body carries lsdem's mass, inertia and orientation, and is integrated as aspherical
    assert got["mass"] == pytest.approx(packing.mass[0], rel=1e-12)
    np.testing.assert_allclose(got["inertia"], packing.inertia[0], rtol=1e-12)
    assert got["aspherical"] is True
    assert abs(np.dot(got["orientation"], packing.quaternion[0])) == pytest.approx(1.0, abs=1e-12)
    from lsdem.write.trajectory import read_trajectory

    q0 = read_trajectory(floor_runs["yade"] / "trajectory.h5")["frames/quaternion"][0, 0]
    assert abs(np.dot(q0, packing.quaternion[0])) == pytest.approx(1.0, abs=1e-10)


def floor_measures(run_dir):
    """Time of the first frame whose vertical velocity leaves free fall by > 1 %, and the last frame."""
    import numpy as np

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    t = data["frames/time"]
    v = data["frames/velocity"][:, 0]
    fall = -G * t
    left = np.flatnonzero(np.abs(v[:, 1] - fall) > 0.01 * np.abs(fall))
    q = data["frames/quaternion"][-1, 0]
    return {"impact": float(t[left[0]]) if len(left) else math.inf, "frame": float(t[1] - t[0]),
            "height": float(data["frames/position"][-1, 0, 1]), "speed": float(np.linalg.norm(v[-1])),
            "axis_y": float((rotation(q / np.linalg.norm(q)) @ [1.0, 0.0, 0.0])[1])}


def test_ellipsoid_lands_and_rests_flat_in_yade_and_lsdem(floor_runs):
    """The tilted ellipsoid lands when lsdem's lowest node reaches the floor and comes to rest on its side.

    Landing: free fall until the lowest surface node (lsdem's nodes rotated by lsdem's quaternion)
    reaches y = 0, at t0 = sqrt(2 h0 / g) = 20.3 ms; the first frame whose v_y has left free fall lies
    within two frames (1 ms each) after t0. With the body frame wrong (the conjugate quaternion,
    its components misordered, no rotation, the long axis on z) the lowest node starts higher and
    lands >= 4.8 ms later: the check tells the orientation apart.
    Rest: both engines rest their contact on the nodes, so the centre sits on a facet of the node
    polytope: between b - s and b (b = 2.5 mm), s = (h_n / sqrt(3))^2 / (2 b) the sagitta of a node
    triangle (h_n the node spacing) across the 2.5 mm cross-section radius (~2 %), less the Hertz
    overlap under its weight (~4 um) and the grid's bias: [b - s - 10 um, b + 1 um]. Flat: the
    long axis within h_n / rho of horizontal, rho = c^2 / b = 10 mm the radius of curvature along it
    (one node facet). Both at rest (speed below 1 mm/s) after 3 s. Lying on its side the spheroid
    rocks along its length (on the radius rho) and rolls about its circular cross-section; without
    slip only rolling friction stops that, at a ~ mu_r r g / (1.4 b) ~ 0.018 m/s^2 (r = 3.15 mm the
    volume-equivalent radius the law uses): lsdem, from ~0.03 m/s at 0.6 s, rests near 2.2 s. YADE's
    contact on the deepest node stops it at once (the node polytope's own rolling resistance).
    Measured: landing 21.2 ms in both (t0 20.3 ms); rest height YADE 2.467 mm, lsdem 2.471 mm; long
    axis -0.035 vs -0.012 (sine of its tilt); final speed 2.0e-5 and 3.4e-6 m/s.
    """
    import numpy as np

    packing = floor_runs["packing"]
    template = packing.templates[0]
    dt = packing.dt
    lowest = (template.nodes @ rotation(packing.quaternion[0]).T)[:, 1].min()
    t0 = math.sqrt(2.0 * (packing.position[0, 1] + lowest) / G)
    spacing = math.sqrt(2.0 * template.surface_area / (math.sqrt(3.0) * len(template.nodes)))
    sagitta = (spacing / math.sqrt(3.0)) ** 2 / (2.0 * B)
    tilt = spacing / (C * C / B)
    got = {name: floor_measures(floor_runs[name]) for name in ("yade", "lsdem")}
    for name, m in got.items():
        print(f"\nellipsoid on a floor, {name:5s}: landing {m['impact'] * 1e3:.2f} ms (t0 {t0 * 1e3:.2f} ms), rest "
              f"height {m['height'] * 1e3:.4f} mm ({m['height'] / B - 1:+.2%} of b; band -{(sagitta + 1e-5) / B:.2%}"
              f"..+0.04%), long axis y {m['axis_y']:+.4f} (bound {tilt:.3f}), speed {m['speed']:.2e} m/s")
        assert t0 - dt <= m["impact"] <= t0 + 2 * m["frame"] + dt
        assert m["speed"] < 1e-3
        assert B - sagitta - 1e-5 <= m["height"] <= B + 1e-6
        assert abs(m["axis_y"]) <= tilt
    assert got["yade"]["height"] == pytest.approx(got["lsdem"]["height"], abs=sagitta)


SPIN = CASES / "levelset_ellipsoid_spin.toml"


def spin_measures(run_dir):
    """Frames of a free rotation: times, quaternions, angular velocities (world), and the largest
    relative drift of the world angular momentum and of the rotational energy."""
    import numpy as np

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    inertia = data["particles/inertia"][0]
    q, w = data["frames/quaternion"][:, 0], data["frames/angular_velocity"][:, 0]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    momentum, energy = [], []
    for qq, ww in zip(q, w):
        r = rotation(qq)
        body = r.T @ ww
        momentum.append(r @ (inertia * body))
        energy.append(0.5 * body @ (inertia * body))
    momentum, energy = np.array(momentum), np.array(energy)
    return {"time": data["frames/time"], "q": q, "w": w,
            "momentum_drift": float(np.abs(momentum - momentum[0]).max() / np.linalg.norm(momentum[0])),
            "energy_drift": float(np.abs(energy / energy[0] - 1).max())}


def test_ellipsoid_free_rotation_alike_in_yade_and_lsdem(tmp_path, yade_installed):
    """A spinning ellipsoid off its principal axes precesses alike in both engines.

    YADE integrates an aspherical body's rotation from its angular momentum (world frame) with the
    principal moments in its local frame; the deck sets the momentum from lsdem's angular velocity
    and inertia, so with the right body frame both engines follow the same torque-free motion
    (a wrong quaternion convention or a missing momentum changes it at once). Tolerances: lsdem
    conserves momentum and energy to 1e-6; YADE's aspherical leapfrog drifts by ~(omega dt)-order
    amounts, held to 1e-3 (measured 2.3e-4, 5.9e-4); the orientations agree within 0.01 rad over the
    ~10 rad turned (YADE's energy drift times the angle) and the angular velocities within 1 %.
    """
    import numpy as np

    theirs = spin_measures(run_engine(SPIN, "yade", tmp_path / "yade", model="levelset")[1])
    ours = spin_measures(run_lsdem(SPIN, tmp_path / "lsdem"))
    n = min(len(theirs["time"]), len(ours["time"]))
    np.testing.assert_allclose(theirs["time"][:n], ours["time"][:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(theirs["w"][0], ours["w"][0], rtol=1e-12)
    angle = 2.0 * np.arccos(np.clip(np.abs(np.sum(theirs["q"][:n] * ours["q"][:n], axis=1)), 0.0, 1.0))
    spin = np.linalg.norm(theirs["w"][:n] - ours["w"][:n], axis=1) / np.linalg.norm(ours["w"][:n], axis=1)
    print(f"\nfree rotation over {ours['time'][n - 1]:.2f} s: orientation difference up to {angle.max():.2e} rad, "
          f"angular velocity up to {spin.max():.2e}; drift of L / E: YADE {theirs['momentum_drift']:.1e} / "
          f"{theirs['energy_drift']:.1e}, lsdem {ours['momentum_drift']:.1e} / {ours['energy_drift']:.1e}")
    assert ours["momentum_drift"] < 1e-6 and ours["energy_drift"] < 1e-6
    assert theirs["momentum_drift"] < 1e-3 and theirs["energy_drift"] < 1e-3
    assert angle.max() < 0.01
    assert spin.max() < 0.01
    # the body really turns: the orientation changes by more than a radian over the run
    assert 2.0 * np.arccos(min(1.0, abs(float(np.dot(ours["q"][0], ours["q"][n - 1]))))) > 1.0


# ---------------------------------------------------------------------------------------------
# a small settling bed (slow)
# ---------------------------------------------------------------------------------------------

BED = CASES / "levelset_bed.toml"
BED_D = 4e-3


def bed_measures(run_dir):
    """Last frame of a bed run: mean centre height (m), heights (m), coordination number
    (2 x distinct touching particle pairs / N), distinct wall contacts, kinetic energy per particle (J)."""
    import numpy as np

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    y = data["frames/position"][-1][:, 1]
    v = data["frames/velocity"][-1]
    mass = data["particles/mass"]
    offsets = data["contacts/frame_offset"]
    last = slice(int(offsets[-2]), int(offsets[-1]))
    i, j, force = data["contacts/i"][last], data["contacts/j"][last], data["contacts/normal_force"][last]
    pairs = {(min(a, b), max(a, b)) for a, b, f in zip(i.tolist(), j.tolist(), force.tolist()) if b >= 0 and f > 0}
    walls = {(a, b) for a, b, f in zip(i.tolist(), j.tolist(), force.tolist()) if b < 0 and f > 0}
    return {"mean_height": float(y.mean()), "heights": np.sort(y), "coordination": 2.0 * len(pairs) / len(y),
            "pairs": pairs, "wall_contacts": len(walls),
            "kinetic": float(0.5 * np.sum(mass * np.sum(v * v, axis=1)) / len(y))}


def touching_pairs(run_dir, slack=0.0):
    """Sphere pairs of the last frame whose centres are closer than their radii' sum (+ slack, m),
    with that overlap (m): the geometric truth for level-set spheres, whatever contacts an engine
    lists."""
    import numpy as np

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    x, r = data["frames/position"][-1], data["particles/radius"]
    overlap = r[:, None] + r[None, :] - np.linalg.norm(x[:, None] - x[None, :], axis=2)
    return {(a, b): float(overlap[a, b]) for a in range(len(x)) for b in range(a + 1, len(x)) if overlap[a, b] > -slack}


def geometric_coordination(measures):
    """2 x touching pairs (centres closer than the radii's sum) / N: the same count in every engine."""
    return 2.0 * sum(v > 0.0 for v in measures["touching"].values()) / len(measures["heights"])


BED_TWINS = (0.99, 0.98)  # lsdem's twins of the bed: its time step 1 % and 2 % shorter


@pytest.fixture(scope="module")
def sphere_bed(tmp_path_factory, yade_installed):
    import json

    out = tmp_path_factory.mktemp("levelset_bed")
    ours, theirs = run_lsdem(BED, out / "lsdem"), run_engine(BED, "yade", out / "yade", model="levelset")[1]
    dt = json.loads((ours / "provenance.json").read_text())["dt"]
    twins = [run_lsdem(BED, out / f"lsdem_twin{k}", overrides=(f"time.dt={f * dt!r}",))
             for k, f in enumerate(BED_TWINS, 1)]
    got = {"lsdem": bed_measures(ours), "yade": bed_measures(theirs)}
    got.update({f"twin{k}": bed_measures(t) for k, t in enumerate(twins, 1)})
    for name, folder in [("lsdem", ours), ("yade", theirs)] + [(f"twin{k}", t) for k, t in enumerate(twins, 1)]:
        measures = got[name]
        touching = touching_pairs(folder)
        unlisted = sorted(round(v * 1e6, 1) for k, v in touching.items() if k not in measures["pairs"])
        print(f"\nbed {name:5s}: mean centre height {measures['mean_height'] * 1e3:.3f} mm, coordination "
              f"{measures['coordination']:.3f} ({len(measures['pairs'])} pairs listed, {len(touching)} touching, "
              f"unlisted overlaps {unlisted} um), wall contacts {measures['wall_contacts']}, "
              f"KE {measures['kinetic']:.3g} J/particle")
        measures["touching"], measures["near"] = touching, touching_pairs(folder, slack=1e-6)
    return got


@pytest.mark.slow
def test_level_set_bed_settles_alike_in_yade_and_lsdem(sphere_bed):
    """12 level-set spheres (200 nodes, 20 cells per diameter) dropped into a 2.5 d x 2.5 d box.

    The box fits a 2 x 2 floor layer, so both engines must put 4 spheres on the floor (centre
    within 5 % of r: overlap under the bed's weight); the 8 above find their seats by a chaotic
    path, so the mean centre height is held to 0.1 d (one sphere seated a diameter lower moves it
    by d / 12). Both must be settled (kinetic energy below lsdem's default settle_energy, 1e-9 J
    per particle). lsdem's contacts are the touching pairs, no more and no fewer: a pair is
    listed exactly when the spheres' centres are closer than 2 r, down to the bed's lightest
    contacts (~1.6 um), up to the grid's error of the sphere (1 um either way).
    Measured (lsdem at 488560e): mean height lsdem 5.151 mm, YADE 5.285 mm; lsdem lists 16 pairs,
    all 16 touching ones (overlaps 1.6..53 um).
    """
    ours, theirs = sphere_bed["lsdem"], sphere_bed["yade"]
    for got in (ours, theirs):
        assert got["kinetic"] < 1e-9
        assert sum(abs(h - BED_D / 2) < 0.05 * BED_D / 2 for h in got["heights"]) == 4
    assert theirs["mean_height"] == pytest.approx(ours["mean_height"], abs=0.1 * BED_D)
    assert {k for k, v in ours["touching"].items() if v > 1e-6} <= ours["pairs"] <= set(ours["near"])
    assert len(ours["pairs"]) >= 10


@pytest.mark.slow
def test_level_set_bed_coordination_alike_in_yade_and_lsdem(sphere_bed):
    """The coordination number of the touching pairs (centres closer than 2 r, counted alike for
    both engines) within 0.5 (3 of ~12 contacts), beyond the scatter of lsdem's seating.

    The 8 upper spheres seat by a chaotic path, so one pair of runs decides 0.5 by chance: the
    difference is judged beyond the scatter of lsdem against its twins (time steps 1 % and 2 %
    shorter; reference.compare.systematic_difference). The pairs each engine lists are not what
    is compared: YADE's contact at the deepest node misses overlaps between its nodes (below the
    ~30 um between 200 nodes; measured at 488560e and again 2026-12: 2 of its 13 touching pairs
    unlisted, 10.5 and 16.3 um), so its listed coordination (1.83) falls below lsdem's (2.33-2.67,
    seating by seating), while lsdem lists every touching pair (the test above). A pair YADE
    lists must touch, though.
    """
    from itertools import combinations

    from reference.compare import systematic_difference

    ours = [sphere_bed[k] for k in sphere_bed if k != "yade"]
    yade = geometric_coordination(sphere_bed["yade"])
    values = [geometric_coordination(m) for m in ours]
    beyond = systematic_difference([yade - v for v in values], [a - b for a, b in combinations(values, 2)])
    print(f"\ntouching-pair coordination: YADE {yade:.3f}, lsdem and twins {', '.join(f'{v:.3f}' for v in values)}; "
          f"beyond the scatter {beyond:.3f}")
    assert beyond <= 0.5
    assert sphere_bed["yade"]["pairs"] <= set(sphere_bed["yade"]["near"])


# ---------------------------------------------------------------------------------------------
# a small settling bed of ellipsoids (slow)
# ---------------------------------------------------------------------------------------------

ELLIPSOID_BED = CASES / "levelset_bed_ellipsoids.toml"
ELLIPSOID_D = 2.0 * (2.5 * 2.5 * 5.0) ** (1.0 / 3.0) * 1e-3  # equivalent diameter, 6.30 mm
WINDOW = 10  # frames (0.1 s) at the end of the bed run over which its contact network is taken


def network_measures(run_dir, window=WINDOW):
    """bed_measures plus the contact network over the last ``window`` frames: coordination
    number of the union of pairs carrying a normal force in any of them (``coordination_union``),
    the mean per-frame coordination number (``coordination_mean``), per-frame values, and the
    largest centre excursion over the window (m)."""
    import numpy as np

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    offsets = data["contacts/frame_offset"]
    n = data["frames/position"].shape[1]
    union, per_frame = set(), []
    for f in range(len(offsets) - 1 - window, len(offsets) - 1):
        rows = slice(int(offsets[f]), int(offsets[f + 1]))
        pairs = {(min(a, b), max(a, b)) for a, b, force in zip(data["contacts/i"][rows].tolist(),
                                                               data["contacts/j"][rows].tolist(),
                                                               data["contacts/normal_force"][rows].tolist())
                 if b >= 0 and force > 0}
        union |= pairs
        per_frame.append(2.0 * len(pairs) / n)
    tail = data["frames/position"][-window - 1:]
    return {**bed_measures(run_dir), "coordination_union": 2.0 * len(union) / n,
            "coordination_mean": float(np.mean(per_frame)), "per_frame": per_frame,
            "excursion": float(np.abs(tail - tail[-1]).max())}


@pytest.fixture(scope="module")
def ellipsoid_bed(tmp_path_factory, yade_installed):
    import time

    out = tmp_path_factory.mktemp("levelset_bed_ellipsoids")
    began = time.perf_counter()
    theirs = network_measures(run_engine(ELLIPSOID_BED, "yade", out / "yade", model="levelset")[1])
    middle = time.perf_counter()
    ours = network_measures(run_lsdem(ELLIPSOID_BED, out / "lsdem"))
    print(f"\nellipsoid bed: YADE deck + run + parse {middle - began:.1f} s, lsdem {time.perf_counter() - middle:.1f} s")
    for name, got in (("lsdem", ours), ("yade", theirs)):
        print(f"ellipsoid bed {name:5s}: mean centre height {got['mean_height'] * 1e3:.3f} mm, coordination "
              f"{got['coordination']:.2f} (last frame), {got['coordination_union']:.2f} (union over the last "
              f"{WINDOW} frames), {got['coordination_mean']:.2f} (mean per frame: "
              f"{' '.join(f'{z:.2f}' for z in got['per_frame'])}), wall contacts {got['wall_contacts']}, "
              f"KE {got['kinetic']:.3g} J/particle, centre excursion {got['excursion'] * 1e6:.1f} um over the window")
    return {"lsdem": ours, "yade": theirs}


@pytest.mark.slow
def test_level_set_ellipsoid_bed_settles_alike_in_yade_and_lsdem(ellipsoid_bed):
    """12 ellipsoids (2.5 x 2.5 x 5 mm, 200 nodes, 20 cells per d = 6.30 mm) dropped into a 22 mm square box.

    YADE's bodies are lsdem's grids and nodes (the deck's grid path). Both engines make one-sided
    node-to-grid contacts (the lower index's nodes in the other's grid, ties of equal bodies);
    YADE puts Hertz at the deepest node, lsdem at the apex of the fitted overlap (narrowphase).
    Seating is chaotic: the mean centre height is held to 0.1 d (a particle re-seated by one layer,
    the 5 mm short diameter, moves it by 0.42 mm = 0.066 d), the coordination number to 0.5 (3 of
    ~16 pairs). The network is the union of pairs that carried a force in the last 10 frames (0.1 s),
    which must be one network: no centre moves more than 0.1 mm over it (a re-seating moves one by
    > 1 mm), and both beds are settled (kinetic energy below lsdem's settle_energy, 1e-9 J per
    particle). Both engines' contacts are steady (the mean per-frame Z within 10 % of the union's).
    Measured (lsdem at 488560e): mean height lsdem 3.401 mm, YADE 3.426 mm; Z (union) 2.50 vs 2.50,
    per frame 2.33-2.50 (lsdem) and 2.50 (YADE). With the law on the penetrating nodes only (before
    the fitted law) lsdem's contacts opened and closed from frame to frame: per-frame Z 1.17-1.67,
    union 2.67, residual speeds 0.1-0.4 mm/s.
    """
    ours, theirs = ellipsoid_bed["lsdem"], ellipsoid_bed["yade"]
    for got in (ours, theirs):
        assert got["kinetic"] < 1e-9
        assert got["excursion"] < 1e-4
    for got in (ours, theirs):
        assert got["coordination_mean"] >= 0.9 * got["coordination_union"]
    assert theirs["mean_height"] == pytest.approx(ours["mean_height"], abs=0.1 * ELLIPSOID_D)
    assert theirs["coordination_union"] == pytest.approx(ours["coordination_union"], abs=0.5)


@pytest.mark.slow
def test_level_set_ellipsoid_bed_contacts_hold_in_lsdem_as_in_yade(ellipsoid_bed):
    """The brief's final-frame coordination number (measured 2.33 lsdem, 2.50 YADE)."""
    ours, theirs = ellipsoid_bed["lsdem"], ellipsoid_bed["yade"]
    assert theirs["coordination"] == pytest.approx(ours["coordination"], abs=0.5)
