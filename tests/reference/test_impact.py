"""Two-sphere and sphere-wall head-on impacts: lsdem, LIGGGHTS and YADE against the ODE of
Table 1's law (clipped normal force) for the mapped parameters, within 2 % in restitution
and contact duration.

The cases (cases/reference/impact_*.toml, and a drum case built here) are R = 2 mm,
Table 2 material without friction, 1 m/s, dt = 1e-6 s, a frame every step; each engine
runs through the whole harness (deck -> run -> parse -> run folder), and the measures are
taken from the run folders by the same code (reference.impact). The ODE is
reference.mapping.impact_ode, checked here against tests/naive.hertz_impact (what the
solver's own impact tests use).

A sphere hitting YADE's facet drum where two triangles meet is caught by both: YADE then
applies two Hertz contacts (twice the stiffness; damping ratio sqrt(2) C_n); a test pins
that artefact down with the ODE at sqrt(2) C_n, since it matters for the drum comparison.
"""

import math

import numpy as np
import pytest

import naive
from refharness import CASES, run_engine, run_lsdem
from reference import geometry, mapping
from reference.impact import measure_impact

R, RHO, E, NU = 2e-3, 2500.0, 1e7, 0.3
E_STAR = E / (2 * (1 - NU ** 2))
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3
DRUM_R, DRUM_L = 0.05, 0.02


def drum_case(tmp, where):
    """A one-sphere case hitting the drum cylinder at the centroid of a mesh triangle
    (``where="face"``) or at the midpoint of a shared diagonal edge (``"edge"``)."""
    n = geometry.segments_for(DRUM_R, R)
    v, f = geometry.drum_mesh(DRUM_R, DRUM_L, n)
    centre = v[f].mean(axis=1)
    normal = geometry.face_normals(v, f)
    side = np.abs(np.abs(centre[:, 2]) - DRUM_L / 2) > 1e-9
    angle = np.arctan2(centre[:, 1], centre[:, 0])
    k = int(np.argmin(np.where(side, np.abs(angle + np.pi / 2) + np.abs(centre[:, 2]), np.inf)))
    if where == "face":
        point, direction = centre[k], normal[k]
    else:  # the diagonal of triangle k's quad: the edge it shares with its twin
        tri = f[k]
        edges = [(tri[a], tri[b]) for a, b in ((0, 1), (1, 2), (2, 0))]
        diagonal = max(edges, key=lambda e: np.linalg.norm(v[e[0]] - v[e[1]]))
        point = 0.5 * (v[diagonal[0]] + v[diagonal[1]])
        direction = normal[k]
    start = [float(x) for x in point + direction * (R + 2e-5)]
    direction = [float(x) for x in direction]
    text = f"""# a 4 mm sphere hits the drum cylinder at a mesh triangle's {where} (1 m/s, frictionless, no gravity)
seed = 1
[drum]
radius = {DRUM_R}
length = {DRUM_L}
rpm = 0.0
[[particles]]
shape = "sphere"
equivalent_diameter = {2 * R}
positions = [[{start[0]!r}, {start[1]!r}, {start[2]!r}]]
velocities = [[{-direction[0]!r}, {-direction[1]!r}, {-direction[2]!r}]]
[material]
friction = 0.0
rolling_friction = 0.0
[time]
dt = 1e-6
gravity = [0.0, 0.0, 0.0]
settle = 0.0
duration = 0.0008
[output]
frame_interval = 1e-6
checkpoint_interval = 0.0
"""
    path = tmp / f"impact_drum_{where}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("impact_cases")
    return {"pair": CASES / "impact_pair.toml", "wall": CASES / "impact_wall.toml",
            "drum": drum_case(tmp, "face"), "drum_edge": drum_case(tmp, "edge")}


_measured = {}


def measured(cases, name, engine, tmp_path_factory):
    key = (name, engine)
    if key not in _measured:
        out = tmp_path_factory.mktemp(f"{name}_{engine}")
        run = run_lsdem(cases[name], out / "run") if engine == "lsdem" else run_engine(cases[name], engine, out)[1]
        _measured[key] = measure_impact(run)
    return _measured[key]


def ode(name, c_n=0.3):
    r_star, m_star = (R / 2, MASS / 2) if name == "pair" else (R, MASS)
    return mapping.impact_ode(E_STAR, r_star, m_star, c_n, 1.0)


def test_the_mapping_ode_is_the_solver_tests_ode():
    for r_star, m_star in ((R / 2, MASS / 2), (R, MASS)):
        for clip in (True, False):
            ours = mapping.impact_ode(E_STAR, r_star, m_star, 0.3, 1.0, clip=clip)
            theirs = naive.hertz_impact(E_STAR, r_star, m_star, 0.3, 1.0, clip=clip)
            assert ours == pytest.approx(theirs, rel=1e-9)
    assert mapping.restitution(0.3) == pytest.approx(0.42311, abs=1e-5)


@pytest.mark.parametrize("c_n", [0.05, 0.3, 0.6])
def test_liggghts_restitution_is_the_unclipped_ode_restitution(c_n):
    """LIGGGHTS' e <-> damping formula (sqrt(5/6) beta) is exactly the restitution of the
    unclipped Table 1 law (Hertz with d^1/4 damping), whatever C_n; clipping raises it."""
    e = mapping.liggghts_restitution(c_n)
    assert e == pytest.approx(mapping.restitution(c_n, clip=False), rel=1e-6)
    assert mapping.damping_from_liggghts_restitution(e) == pytest.approx(c_n, rel=1e-12)
    assert mapping.restitution(c_n, clip=True) > e


@pytest.mark.parametrize("factor", [mapping.FACET_RADIUS_FACTOR, mapping.WALL_RADIUS_FACTOR])
def test_yade_wall_material_restores_lsdem_wall_stiffness(factor):
    ew, nuw = mapping.yade_wall_material(E, NU, factor)
    e_y = E * ew / ((1 - NU ** 2) * ew + (1 - nuw ** 2) * E)
    g = E / (2 * (1 + NU))
    k_so = 4 * 0.5 * (g + ew / (2 * (1 + nuw))) * math.sqrt(factor * R) / (2 - 0.5 * (NU + nuw))
    assert 4 / 3 * e_y * math.sqrt(factor * R) == pytest.approx(4 / 3 * E_STAR * math.sqrt(R), rel=1e-9)
    assert k_so == pytest.approx(4 * g * math.sqrt(R) / (2 - NU), rel=1e-9)  # = 8 G* sqrt(R)


@pytest.mark.parametrize("engine", ["lsdem", "liggghts", "yade"])
@pytest.mark.parametrize("name", ["pair", "wall", "drum"])
def test_impact_matches_the_ode(cases, tmp_path_factory, engines_installed, name, engine):
    got = measured(cases, name, engine, tmp_path_factory)
    e, t_c, _ = ode(name)
    print(f"\n{name:5s} {engine:8s} e = {got['e']:.5f} (ODE {e:.5f}, {got['e'] / e - 1:+.2%}), t_c = "
          f"{got['duration']:.4e} s (ODE {t_c:.4e}, {got['duration'] / t_c - 1:+.2%})")
    assert got["e"] == pytest.approx(e, rel=0.02)
    assert got["duration"] == pytest.approx(t_c, rel=0.02)


@pytest.mark.parametrize("engine", ["liggghts", "yade"])
@pytest.mark.parametrize("name", ["pair", "wall", "drum"])
def test_engines_agree_with_lsdem(cases, tmp_path_factory, engines_installed, name, engine):
    ours, theirs = measured(cases, name, "lsdem", tmp_path_factory), measured(cases, name, engine, tmp_path_factory)
    assert theirs["e"] == pytest.approx(ours["e"], rel=0.02)
    assert theirs["duration"] == pytest.approx(ours["duration"], rel=0.02)


def test_yade_facet_edge_counts_the_contact_twice(cases, tmp_path_factory, engines_installed):
    """At the shared edge of two coplanar-ish facets YADE makes one Hertz contact per facet:
    the impact then follows the ODE with twice the stiffness and damping ratio sqrt(2) C_n
    (e = 0.319 instead of 0.423), while LIGGGHTS (which merges edge contacts) and lsdem
    (analytic cylinder) do not."""
    yade = measured(cases, "drum_edge", "yade", tmp_path_factory)
    liggghts = measured(cases, "drum_edge", "liggghts", tmp_path_factory)
    twice = mapping.impact_ode(2 * E_STAR, R, MASS, 0.3 * math.sqrt(2), 1.0)
    once = ode("wall")
    print(f"\nedge hit: YADE e = {yade['e']:.4f}, t_c = {yade['duration']:.3e} s; two-contact ODE e = {twice[0]:.4f}, "
          f"t_c = {twice[1]:.3e} s; LIGGGHTS e = {liggghts['e']:.4f}")
    assert yade["e"] == pytest.approx(twice[0], rel=0.02)
    assert yade["duration"] == pytest.approx(twice[1], rel=0.02)
    assert liggghts["e"] == pytest.approx(once[0], rel=0.02)
