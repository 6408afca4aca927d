"""Level-set spheres in YADE (``--engine yade --model levelset``) against lsdem's level-set
sphere and the Table 1 ODE.

The impact case (cases/reference/levelset_wall.toml): a 4 mm sphere, Table 2 material without
friction, head-on on the plane y = 0 at 1 m/s, no gravity, dt = 1e-6 s, a frame every step.
lsdem runs it on its level-set path (the shape is an ellipsoid spec with equal semi-axes,
cases/reference/levelset_sphere_2mm.toml; 1000 nodes, 30 cells per diameter); YADE runs a
``levelSetBody`` sphere with the same node count and grid spacing on a ``Wall``. Both go
through the harness (deck -> run -> parse) and are measured by reference.impact.

Tolerances, from the discretisation (tests/lsdem/test_impact.py gives the causes):

* restitution within 2 % of the ODE (0.4231) in both engines: lsdem's patch force is a node
  quadrature of the Hertz pressure over a few nodes, measured within +0.2..+1.2 % at 1000
  nodes for pairs; YADE's contact is one point (the deepest node) on a trilinear grid.
* contact time: YADE within 2 % of the ODE (5.354e-4 s; one contact point, no quadrature).
  lsdem's contact exists only while some node penetrates: the node nearest the axis sits up
  to h / sqrt(3) off it (h = 0.24 mm at 1000 nodes on R = 2 mm), where the surfaces are up
  to (h / sqrt(3))^2 / (2 R) = 4.8 um apart at a wall, plus the grid's 1.6 um inward bias:
  up to ~6.4 um lost at each end, i.e. ~6 steps at the 1 m/s approach and ~15 at the
  0.42 m/s separation, -4 % of the ODE's 535 steps. lsdem's t_c is held to -5 %..+1 %,
  and YADE's and lsdem's t_c to 5 % of each other.

Measured here (1000 nodes): lsdem e = 0.4257 (+0.6 %), t_c = 5.21e-4 s (-2.7 %);
YADE e = 0.4207 (-0.6 %), t_c = 5.35e-4 s (-0.1 %).

Slow: a settling bed of 12 level-set spheres in a box of five ``Wall``s
(cases/reference/levelset_bed.toml): final bed height and coordination number per engine.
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


def test_yade_level_set_deck_refuses_non_spheres_and_drums(tmp_path):
    shape = CASES.parent / "shapes" / "ellipsoid_2.5_2.5_5.toml"
    text = CASE.read_text().replace('shape = "levelset_sphere_2mm.toml"', f'shape = "{shape}"')
    text = text.replace("nodes = 1000", "nodes = 100").replace("cells_per_diameter = 30", "cells_per_diameter = 8")
    (tmp_path / "ellipsoid.toml").write_text(text)
    with pytest.raises(ReferenceError, match="is not a sphere"):
        write_deck(tmp_path / "ellipsoid.toml", "yade", "levelset", tmp_path / "deck_ellipsoid")
    drum = CASE.read_text().replace("seed = 1", "seed = 1\n[drum]\nradius = 0.05\nlength = 0.02\nrpm = 0.0")
    drum = drum.replace("[[walls]]\ntype = \"plane\"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\n", "")
    drum = drum.replace('shape = "levelset_sphere_2mm.toml"', f'shape = "{CASES / "levelset_sphere_2mm.toml"}"')
    (tmp_path / "drum.toml").write_text(drum)
    with pytest.raises(ReferenceError, match="drums are not written"):
        write_deck(tmp_path / "drum.toml", "yade", "levelset", tmp_path / "deck_drum")


def test_yade_level_set_wall_impact_matches_the_ode(tmp_path_factory, engines_installed, ode):
    got = measured("yade", tmp_path_factory)
    _report("yade", got, ode)
    assert got["e"] == pytest.approx(ode[0], rel=0.02)
    assert got["duration"] == pytest.approx(ode[1], rel=0.02)


def test_lsdem_level_set_wall_impact_matches_the_ode(tmp_path_factory, ode):
    got = measured("lsdem", tmp_path_factory)
    _report("lsdem", got, ode)
    assert got["e"] == pytest.approx(ode[0], rel=0.02)
    assert -0.05 <= got["duration"] / ode[1] - 1 <= 0.01


def test_yade_and_lsdem_level_set_spheres_agree(tmp_path_factory, engines_installed):
    ours, theirs = measured("lsdem", tmp_path_factory), measured("yade", tmp_path_factory)
    assert theirs["e"] == pytest.approx(ours["e"], rel=0.02)
    assert theirs["duration"] == pytest.approx(ours["duration"], rel=0.05)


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
            "wall_contacts": len(walls), "kinetic": float(0.5 * np.sum(mass * np.sum(v * v, axis=1)) / len(y))}


@pytest.mark.slow
def test_level_set_bed_settles_alike_in_yade_and_lsdem(tmp_path, engines_installed):
    """12 level-set spheres (200 nodes, 20 cells per diameter) dropped into a 2.5 d x 2.5 d box.

    The box fits a 2 x 2 floor layer, so both engines must put 4 spheres on the floor (centre
    within 5 % of r: overlap under the bed's weight); the 8 above find their seats by a chaotic
    path, so the mean centre height is held to 0.1 d (one sphere seated a diameter lower moves it
    by d / 12) and the coordination number to 0.5 (3 of ~12 contacts). Both must be settled
    (kinetic energy below lsdem's default settle_energy, 1e-9 J per particle).
    Measured: mean height lsdem 5.25 mm, YADE 5.28 mm; Z 2.00 vs 1.83 (12 vs 11 pairs).
    """
    ours = bed_measures(run_lsdem(BED, tmp_path / "lsdem"))
    theirs = bed_measures(run_engine(BED, "yade", tmp_path / "yade", model="levelset")[1])
    for name, got in (("lsdem", ours), ("yade", theirs)):
        print(f"\nbed {name:5s}: mean centre height {got['mean_height'] * 1e3:.3f} mm, coordination "
              f"{got['coordination']:.3f}, wall contacts {got['wall_contacts']}, KE {got['kinetic']:.3g} J/particle")
        assert got["kinetic"] < 1e-9
        assert sum(abs(h - BED_D / 2) < 0.05 * BED_D / 2 for h in got["heights"]) == 4
    assert theirs["mean_height"] == pytest.approx(ours["mean_height"], abs=0.1 * BED_D)
    assert theirs["coordination"] == pytest.approx(ours["coordination"], abs=0.5)
