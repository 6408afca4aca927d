"""Two-sphere and sphere-wall head-on impacts: lsdem, LIGGGHTS and YADE against the ODE of
Table 1's law (clipped normal force) for the mapped parameters, within 2 % in restitution
and contact duration.

The cases (cases/reference/impact_*.toml, and a drum case built here) are R = 2 mm,
Table 2 material without friction, 1 m/s, dt = 1e-6 s, a frame every step; each engine
runs through the whole harness (deck -> run -> parse -> run folder), and the measures are
taken from the run folders by the same code (reference.impact). The ODE is
reference.mapping.impact_ode (also the reference of lsdem's own impact tests,
tests/lsdem/test_impact.py), checked here against what it does not share: a two-body ODE
written from Table 1 as printed, and the closed-form duration of an undamped Hertz impact.

A sphere hitting YADE's facet drum where two triangles meet is caught by both: YADE then
applies two Hertz contacts (twice the stiffness; damping ratio sqrt(2) C_n); a test pins
that artefact down with the ODE at sqrt(2) C_n, since it matters for the drum comparison.
"""

import math

import numpy as np
import pytest

from refharness import CASES, require_engines, run_engine, run_lsdem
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


def two_body_impact(youngs_modulus, poisson_ratio, radii, masses, c_n, v0, clip=True):
    """Table 1's normal law between two bodies on a line, written from the printed equations:
    body i at x_i moving at +v0, body j at x_j at rest, overlap d = R_i + R_j - (x_j - x_i),
    E* = E / (2 (1 - nu^2)), R* = R_i R_j / (R_i + R_j), m* = m_i m_j / (m_i + m_j),
    F_n = 4/3 E* sqrt(R*) d^1.5 + C_n sqrt(8 m* E* sqrt(R* d)) d' (>= 0 when ``clip``), pushing
    i back and j forward. Integrated by scipy's default RK45 from a gap of R_i / 100, with one
    event for the first touch and one (terminal) for the separation. Returns (restitution,
    contact duration s, largest overlap m)."""
    from scipy.integrate import solve_ivp

    (r_i, r_j), (m_i, m_j) = radii, masses
    e_star = youngs_modulus / (2.0 * (1.0 - poisson_ratio ** 2))
    r_star, m_star = r_i * r_j / (r_i + r_j), m_i * m_j / (m_i + m_j)
    gap = r_i / 100

    def overlap(y):
        return r_i + r_j - (y[1] - y[0])

    def rhs(t, y):
        d = overlap(y)
        force = 0.0
        if d > 0:
            rate = y[2] - y[3]
            force = (4.0 / 3.0 * e_star * math.sqrt(r_star) * d ** 1.5
                     + c_n * math.sqrt(8.0 * m_star * e_star * math.sqrt(r_star * d)) * rate)
            force = max(force, 0.0) if clip else force
        return [y[2], y[3], -force / m_i, force / m_j]

    def touch(t, y):
        return overlap(y)

    touch.direction = 1

    def release(t, y):
        return overlap(y)

    release.direction = -1
    release.terminal = True
    start = [0.0, r_i + r_j + gap, v0, 0.0]
    horizon = gap / v0 + 1.0
    sol = solve_ivp(rhs, (0.0, horizon), start, events=(touch, release), rtol=1e-10, atol=1e-16,
                    max_step=1e-6 * horizon, dense_output=True)
    (t_touch,), (t_release,) = sol.t_events
    v_after = sol.y_events[1][0]
    times = np.linspace(t_touch, t_release, 4001)
    deepest = float(np.max(overlap(sol.sol(times))))
    return (v_after[3] - v_after[2]) / v0, t_release - t_touch, deepest


@pytest.mark.parametrize("c_n", [0.0, 0.3])
@pytest.mark.parametrize("clip", [True, False])
def test_the_impact_ode_is_table_1_between_two_bodies(c_n, clip):
    """impact_ode (one reduced coordinate, DOP853) against two unequal bodies integrated apart
    (RK45): restitution, duration and deepest overlap agree to the integrators' accuracy."""
    radii, masses = (2e-3, 3e-3), (MASS, 2.7 * MASS)
    want = two_body_impact(E, NU, radii, masses, c_n, 1.0, clip=clip)
    r_star, m_star = radii[0] * radii[1] / sum(radii), masses[0] * masses[1] / sum(masses)
    got = mapping.impact_ode(E_STAR, r_star, m_star, c_n, 1.0, clip=clip)
    print(f"\nC_n = {c_n}, clip {clip}: two bodies e = {want[0]:.6f}, t_c = {want[1]:.6e} s, "
          f"deepest {want[2]:.6e} m; impact_ode {got[0]:.6f}, {got[1]:.6e} s, {got[2]:.6e} m")
    assert got[0] == pytest.approx(want[0], rel=1e-6)
    assert got[1] == pytest.approx(want[1], rel=1e-6)
    assert got[2] == pytest.approx(want[2], rel=1e-6)


@pytest.mark.parametrize("r_star, m_star, speed", [(R / 2, MASS / 2, 1.0), (R, MASS, 1.0), (R, MASS, 0.1),
                                                    (1e-2, 3e-3, 2.5)])
def test_the_undamped_impact_ode_is_the_closed_form_hertz_impact(r_star, m_star, speed):
    """Undamped Hertz impact, F = k d^1.5, k = 4/3 E* sqrt(R*) with Table 1's E* = E / (2 (1 -
    nu^2)) (Johnson's effective modulus for two bodies of one material). Energy: 1/2 m* v^2 =
    2/5 k d_max^2.5, so d_max = (5 m* v^2 / (4 k))^(2/5) = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5).
    Time: t_c = 2 int_0^d_max dd / d' with d' = v sqrt(1 - (d / d_max)^2.5), so t_c =
    2 (d_max / v) int_0^1 (1 - x^2.5)^(-1/2) dx = (4/5) B(2/5, 1/2) d_max / v = 2.9432 d_max / v
    = 2.8683 (m*^2 / (R* E*^2 v))^(1/5). (The form 2.943 (m*^2 / (R* E_eff^2 v))^(1/5) holds
    for the modulus E_eff = 16/15 E*, i.e. k = 5/4 E_eff sqrt(R*).) The restitution is 1."""
    from scipy.special import beta

    k = 4.0 / 3.0 * E_STAR * math.sqrt(r_star)
    deepest = (5.0 * m_star * speed ** 2 / (4.0 * k)) ** 0.4
    duration = 0.8 * beta(0.4, 0.5) * deepest / speed
    assert 0.8 * beta(0.4, 0.5) == pytest.approx(2.9432, abs=1e-4)
    assert duration == pytest.approx(2.8683 * (m_star ** 2 / (r_star * E_STAR ** 2 * speed)) ** 0.2, rel=1e-4)
    e, t_c, d_max = mapping.impact_ode(E_STAR, r_star, m_star, 0.0, speed)
    assert e == pytest.approx(1.0, abs=1e-9)
    assert t_c == pytest.approx(duration, rel=1e-8)
    assert d_max == pytest.approx(deepest, rel=1e-7)


def test_table_2_restitution_of_the_clipped_law():
    """C_n = 0.3 (Table 2): the value every impact test compares with."""
    assert mapping.restitution(0.3) == pytest.approx(0.42311, abs=1e-5)
    assert mapping.restitution(0.3) == pytest.approx(two_body_impact(E, NU, (R, R), (MASS, MASS), 0.3, 1.0)[0],
                                                     rel=1e-6)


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
def test_impact_matches_the_ode(cases, tmp_path_factory, name, engine):
    got = measured(cases, name, engine, tmp_path_factory)
    e, t_c, _ = ode(name)
    print(f"\n{name:5s} {engine:8s} e = {got['e']:.5f} (ODE {e:.5f}, {got['e'] / e - 1:+.2%}), t_c = "
          f"{got['duration']:.4e} s (ODE {t_c:.4e}, {got['duration'] / t_c - 1:+.2%})")
    assert got["e"] == pytest.approx(e, rel=0.02)
    assert got["duration"] == pytest.approx(t_c, rel=0.02)


@pytest.mark.parametrize("engine", ["liggghts", "yade"])
@pytest.mark.parametrize("name", ["pair", "wall", "drum"])
def test_engines_agree_with_lsdem(cases, tmp_path_factory, name, engine):
    require_engines(engine)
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
