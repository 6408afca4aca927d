"""Impacts against the Table 1 law integrated as an ODE (reference.mapping.impact_ode, itself checked
against a two-body ODE and the closed-form Hertz duration in tests/reference/test_impact.py).

Two spheres, R = 2 mm, rho = 2500, E = 1e7, nu = 0.3, head-on at 1 m/s without
gravity, dt = 1e-6 s; the exact-sphere fast path (``sphere(R)``) and the
level-set path (``Ellipsoid(R, R, R)``: node-to-grid contacts). The
restitution is the ratio of the relative normal velocities along the initial
line of centres; the contact duration is the time some contact exists.

ODE reference (clipped normal force): e = 0.42311, t_c = 4.6613e-4 s for the
pair (R* = R/2, m* = m/2) and t_c = 5.3544e-4 s for a wall (R* = R, m* = m).

The level-set path uses the fitted law (lsdem.kernels.narrowphase): a patch's overlap is the
apex of a weighted quadratic fit of its nodes' depths (plus the grid's trilinear bias), the
force minus the gradient of the Hertz potential of that overlap. Level-set spheres are held
within 1 % of the ODE in restitution and duration, 500 and 2000 nodes within 2 % of each other,
and rolling within 1 % of the exact sphere's rolling-friction deceleration (the bound is
explained above the rolling tests).

The bodies are one or two particles: numba runs them on one thread (parallel regions
cost more than they save here; with OpenMP's passive waiting a step of a single
particle took ~270 us on 2 threads against ~10 us on one).
"""

import numba
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lsdem.simulation import MaterialLaw, Simulation, Walls
from lsdem.state import State
from reference.mapping import impact_ode
from shtools import shape as S
from tinycases import particles_of
from shtools import template as T

R = 2e-3
RHO = 2500.0
E = 1e7
NU = 0.3
E_STAR = E / (2 * (1 - NU ** 2))
DT = 1e-6
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
POSES = {
    "aligned": np.tile(IDENTITY, (2, 1)),
    **{f"turned-{c}": Rotation.random(2, random_state=seed).as_quat(scalar_first=True)
       for c, seed in zip("abcde", (101, 202, 303, 404, 505))},
}
NODES = (500, 1000, 2000)


@pytest.fixture(scope="module", autouse=True)
def _one_thread(single_thread):
    """These tests simulate a few bodies: one thread (tests/lsdem/conftest.py)."""


@pytest.fixture(scope="module")
def templates():
    out = {"exact": T.build_template(S.sphere(R))}
    for n in NODES:
        out[n] = T.build_template(S.Ellipsoid(R, R, R), node_count=n)
    return out


@pytest.fixture(scope="module")
def ode():
    m = RHO * 4.0 / 3.0 * np.pi * R ** 3
    return {
        ("pair", 0.3): impact_ode(E_STAR, R / 2, m / 2, 0.3, 1.0),
        ("pair", 0.0): impact_ode(E_STAR, R / 2, m / 2, 0.0, 1.0),
        ("wall", 0.3): impact_ode(E_STAR, R, m, 0.3, 1.0),
    }


def _particles(template, n):
    return particles_of(template, n, RHO)


def _watch(sim, limit=20000):
    """Step until the contact that starts has ended; returns (duration, largest overlap)."""
    first = last = None
    deepest = 0.0
    for k in range(1, limit):
        sim.advance(1)
        c = sim.contacts()
        if len(c["i"]):
            first = k if first is None else first
            last = k
            deepest = max(deepest, c["overlap"].max())
        elif first is not None:
            return (last - first + 1) * sim.dt, deepest
    raise AssertionError("the collision did not end")


def collide_pair(template, damping, pose="aligned", speed=1.0, friction=0.0):
    """Head-on collision along x at relative speed ``speed``; returns a dict of measures."""
    gap = 1e-5
    x = np.array([[-R - gap, 0, 0], [R + gap, 0, 0]])
    v = np.array([[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
    state = State(x, v, POSES[pose].copy(), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    sim = Simulation([template], _particles(template, 2), state,
                     MaterialLaw(E, NU, friction, 0.0, damping, 0.0), gravity=(0, 0, 0), dt=DT)
    duration, deepest = _watch(sim)
    rel = state.velocity[1] - state.velocity[0]
    translational, rotational = sim.kinetic_energy()
    return dict(e=rel[0] / speed, duration=duration, overlap=deepest,
                transverse=np.hypot(rel[1], rel[2]) / speed,
                spin_share=rotational / (translational + rotational), sim=sim)


def collide_wall(template, damping, pose="aligned", speed=1.0):
    """Normal impact on the plane y = 0 (the particle takes the first orientation of ``pose``)."""
    gap = 1e-5
    state = State(np.array([[0.0, R + gap, 0.0]]), np.array([[0.0, -speed, 0.0]]), POSES[pose][:1].copy(),
                  np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    sim = Simulation([template], _particles(template, 1), state, MaterialLaw(E, NU, 0.0, 0.0, damping, 0.0),
                     walls=Walls().with_plane((0, 0, 0), (0, 1, 0), -10), gravity=(0, 0, 0), dt=DT)
    duration, deepest = _watch(sim)
    v = state.velocity[0]
    translational, rotational = sim.kinetic_energy()
    return dict(e=v[1] / speed, duration=duration, overlap=deepest, transverse=np.hypot(v[0], v[2]) / speed,
                spin_share=rotational / (translational + rotational), sim=sim)


_cache = {}


def cached(kind, key, run):
    """Share collision runs between the tests of this module (each is a few seconds)."""
    if (kind, key) not in _cache:
        _cache[(kind, key)] = run()
    return _cache[(kind, key)]


def pair(templates, nodes, damping, pose="aligned"):
    return cached("pair", (nodes, damping, pose), lambda: collide_pair(templates[nodes], damping, pose))


def wall(templates, nodes, damping, pose="aligned"):
    return cached("wall", (nodes, damping, pose), lambda: collide_wall(templates[nodes], damping, pose))


def sweep(templates, nodes, damping, kind="pair"):
    """The collision in every pose of POSES: {pose: result}."""
    run = pair if kind == "pair" else wall
    return {pose: run(templates, nodes, damping, pose) for pose in POSES}


def _table(label, rows, want):
    """Print one line per pose: e and t_c against the ODE."""
    print(f"\n{label} (ODE e = {want[0]:.4f}, t_c = {want[1]:.4e} s):")
    for pose, got in rows.items():
        print(f"  {pose:9s} e = {got['e']:.4f} ({got['e'] / want[0] - 1:+.2%}), t_c = {got['duration']:.4e} s "
              f"({got['duration'] / want[1] - 1:+.2%}), transverse/normal {got['transverse']:.1e}, "
              f"rotational share of KE {got['spin_share']:.1e}")


def _spread(values):
    values = np.asarray(list(values))
    return f"{values.min():+.2%}..{values.max():+.2%}"


def _report(label, got, want):
    print(f"\n{label}: e = {got['e']:.4f} (ODE {want[0]:.4f}, {got['e'] / want[0] - 1:+.2%}), "
          f"t_c = {got['duration']:.4e} s (ODE {want[1]:.4e}, {got['duration'] / want[1] - 1:+.2%}), "
          f"transverse/normal {got['transverse']:.3f}, rotational share of KE after {got['spin_share']:.3f}")


def test_ode_reference_values(ode):
    """The brief's numbers: e = 0.4231, t_c = 4.661e-4 s; C_n = 0 is elastic."""
    e, duration, _ = ode[("pair", 0.3)]
    assert e == pytest.approx(0.4231, abs=1e-4) and duration == pytest.approx(4.661e-4, rel=1e-3)
    assert ode[("pair", 0.0)][0] == pytest.approx(1.0, abs=1e-9)
    # Hertz closed form: delta_max = (5 m* v^2 / (4 k))^(2/5), t_c = 2.9432 delta_max / v, k = 4/3 E* sqrt(R*)
    m = RHO * 4.0 / 3.0 * np.pi * R ** 3
    k = 4.0 / 3.0 * E_STAR * np.sqrt(R / 2)
    deepest = (5.0 * (m / 2) * 1.0 / (4.0 * k)) ** 0.4
    assert ode[("pair", 0.0)][2] == pytest.approx(deepest, rel=1e-6)
    assert ode[("pair", 0.0)][1] == pytest.approx(2.9432 * deepest / 1.0, rel=1e-4)
    # the restitution of the damped law does not depend on R*, m* (only on C_n)
    assert ode[("wall", 0.3)][0] == pytest.approx(e, rel=1e-8)


@pytest.mark.parametrize("radius, speed", [(2e-3, 1.0), (2e-3, 2.3), (1e-2, 1.4)])
def test_the_health_checks_wall_overlap_is_the_hertz_odes(radius, speed):
    """lsdem.drum.hertz_wall_overlap_ratio (the run's overlap limit is built on it) against the
    undamped ODE of a sphere hitting a wall (R* = R, m* = m): the same for every radius."""
    from lsdem import drum

    m = RHO * 4.0 / 3.0 * np.pi * radius ** 3
    deepest = impact_ode(E_STAR, radius, m, 0.0, speed)[2]
    assert drum.hertz_wall_overlap_ratio(RHO, E, NU, speed) == pytest.approx(deepest / radius, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# the exact-sphere fast path
# ---------------------------------------------------------------------------------------------

def test_exact_spheres_match_the_ode(templates, ode):
    got, want = pair(templates, "exact", 0.3), ode[("pair", 0.3)]
    _report("exact spheres C_n = 0.3", got, want)
    assert got["e"] == pytest.approx(want[0], rel=5e-3)
    assert got["duration"] == pytest.approx(want[1], rel=1e-2)
    assert got["overlap"] == pytest.approx(want[2], rel=5e-3)
    assert got["transverse"] < 1e-12 and got["spin_share"] < 1e-12


def test_exact_spheres_without_damping_are_elastic(templates, ode):
    got, want = pair(templates, "exact", 0.0), ode[("pair", 0.0)]
    _report("exact spheres C_n = 0", got, want)
    assert got["e"] == pytest.approx(1.0, abs=5e-3)
    assert got["duration"] == pytest.approx(want[1], rel=1e-2)


def test_exact_sphere_bounces_off_a_plane_wall(templates, ode):
    got, want = wall(templates, "exact", 0.3), ode[("wall", 0.3)]
    _report("exact sphere on a wall", got, want)
    assert got["e"] == pytest.approx(want[0], rel=5e-3)
    assert got["duration"] == pytest.approx(want[1], rel=1e-2)
    assert got["overlap"] == pytest.approx(want[2], rel=5e-3)


# ---------------------------------------------------------------------------------------------
# the level-set path
# ---------------------------------------------------------------------------------------------

# The fitted overlap is the surfaces' (within ~1 um at 30 cells per diameter, see
# test_narrowphase.py), so the contact starts and ends with the true overlap and the patch follows
# Hertz at every orientation: the level-set spheres meet the ODE like the exact ones do.
@pytest.mark.parametrize("nodes", NODES)
def test_level_set_restitution_matches_the_ode(templates, ode, nodes):
    """Within 1 % of the ODE in every one of six orientations of the two bodies."""
    rows, want = sweep(templates, nodes, 0.3), ode[("pair", 0.3)]
    _table(f"level-set spheres, {nodes} nodes, C_n = 0.3", rows, want)
    for pose, got in rows.items():
        assert got["e"] == pytest.approx(want[0], rel=1e-2), pose


@pytest.mark.parametrize("nodes", NODES)
def test_level_set_duration_matches_the_ode(templates, ode, nodes):
    """Within 1 % of the ODE in every one of six orientations."""
    rows, want = sweep(templates, nodes, 0.3), ode[("pair", 0.3)]
    _table(f"level-set spheres, {nodes} nodes, C_n = 0.3", rows, want)
    for pose, got in rows.items():
        assert got["duration"] == pytest.approx(want[1], rel=1e-2), pose


def test_level_set_results_converge_with_node_count(templates):
    """500 and 2000 nodes agree within 2 % in e and t_c, pose by pose."""
    low, high = sweep(templates, 500, 0.3), sweep(templates, 2000, 0.3)
    print("\n" + "\n".join(f"{pose:9s} e {low[pose]['e']:.4f} (500) / {high[pose]['e']:.4f} (2000) "
                            f"{low[pose]['e'] / high[pose]['e'] - 1:+.2%}; t_c {low[pose]['duration']:.4e} / "
                            f"{high[pose]['duration']:.4e} s {low[pose]['duration'] / high[pose]['duration'] - 1:+.2%}"
                            for pose in POSES))
    for pose in POSES:
        assert low[pose]["e"] == pytest.approx(high[pose]["e"], rel=2e-2), pose
        assert low[pose]["duration"] == pytest.approx(high[pose]["duration"], rel=2e-2), pose


def test_level_set_spheres_without_damping_are_elastic(templates, ode):
    """The fitted law's force is minus the gradient of a potential (up to the terms it leaves
    out, lsdem.kernels.narrowphase): an undamped, frictionless impact gives back the kinetic
    energy in every pose."""
    rows, want = sweep(templates, 1000, 0.0), ode[("pair", 0.0)]
    _table("level-set spheres C_n = 0, 1000 nodes", rows, want)
    m = RHO * templates[1000].volume
    for pose, got in rows.items():
        translational, rotational = got["sim"].kinetic_energy()
        assert (translational + rotational) / (0.25 * m) == pytest.approx(1.0, abs=1e-4), pose
        assert got["e"] == pytest.approx(1.0, abs=5e-3), pose


@pytest.mark.parametrize("kind", ["pair", "wall"])
def test_frictionless_head_on_impact_of_level_set_spheres_makes_no_spin(templates, kind):
    """Without friction every contact force of a sphere passes through its centre: a head-on
    impact must leave the spheres without spin (below 1e-3 of the kinetic energy), in every
    pose. The torque is the sum over the nodes, so only the tilt of the force and the
    asymmetry of the node set about the contact axis are left."""
    rows = sweep(templates, 1000, 0.0, kind)
    share = [g["spin_share"] for g in rows.values()]
    print(f"\n{kind}, 1000 nodes, C_n = 0: rotational share of KE after {min(share):.1e}..{max(share):.1e}")
    for pose, got in rows.items():
        assert got["spin_share"] < 1e-3, pose


@pytest.mark.parametrize("kind", ["pair", "wall"])
def test_frictionless_head_on_impact_of_level_set_spheres_is_not_deflected(templates, kind):
    """No sideways velocity after a frictionless head-on impact (below 1 % of the normal
    velocity) in every pose. A wall's gradient is the exact plane normal: none at all; a pair's
    force follows the tricubic gradient of the grid."""
    rows = sweep(templates, 1000, 0.0, kind)
    transverse = [g["transverse"] for g in rows.values()]
    print(f"\n{kind}, 1000 nodes, C_n = 0: transverse/normal velocity {min(transverse):.1e}..{max(transverse):.1e}")
    for pose, got in rows.items():
        assert got["transverse"] < 1e-2, pose


@pytest.mark.parametrize("nodes", NODES)
def test_level_set_sphere_restitution_off_a_plane_wall(templates, ode, nodes):
    """On a plane the level set is exact (no grid bias): e within 1 % of the ODE in every pose."""
    rows, want = sweep(templates, nodes, 0.3, "wall"), ode[("wall", 0.3)]
    _table(f"level-set sphere on a wall, {nodes} nodes", rows, want)
    for pose, got in rows.items():
        assert got["e"] == pytest.approx(want[0], rel=1e-2), pose


@pytest.mark.parametrize("nodes", NODES)
def test_level_set_sphere_contact_duration_on_a_plane_wall(templates, ode, nodes):
    """t_c within 1 % of the ODE in every pose."""
    rows, want = sweep(templates, nodes, 0.3, "wall"), ode[("wall", 0.3)]
    _table(f"level-set sphere on a wall, {nodes} nodes", rows, want)
    for pose, got in rows.items():
        assert got["duration"] == pytest.approx(want[1], rel=1e-2), pose


# ---------------------------------------------------------------------------------------------
# rolling friction
# ---------------------------------------------------------------------------------------------

def static_overlap(template):
    """The Hertz overlap (m) of the body resting on the plane under its weight: m g = 4/3 E* sqrt(R) d^1.5."""
    return (RHO * template.volume * 9.81 / (4.0 / 3.0 * E_STAR * np.sqrt(R))) ** (2.0 / 3.0)


def roll(template, rolling_friction, seconds=0.1, dt=2e-6, speed=0.1):
    """Roll without slipping along +x on the plane y = 0 under gravity; returns (times, v_x, omega_z)."""
    m = RHO * template.volume
    inertia = RHO * template.principal_moments
    state = State(np.array([[0.0, R - static_overlap(template), 0.0]]), np.array([[speed, 0.0, 0.0]]),
                  IDENTITY[None].copy(), np.array([[0.0, 0.0, -inertia[2] * speed / R]]), np.zeros((1, 3)),
                  np.zeros((1, 3)))
    sim = Simulation([template], _particles(template, 1), state,
                     MaterialLaw(E, NU, 0.3, rolling_friction, 0.3, 0.3),
                     walls=Walls().with_plane((0, 0, 0), (0, 1, 0), -10), gravity=(0, -9.81, 0), dt=dt)
    chunk = 500
    times, vx, wz = [], [], []
    for k in range(int(seconds / (chunk * dt))):
        sim.advance(chunk)
        times.append((k + 1) * chunk * dt)
        vx.append(state.velocity[0, 0])
        wz.append(sim.angular_velocity()[0, 2])
    return np.array(times), np.array(vx), np.array(wz)


def deceleration(t, vx):
    """The slope of v_x(t) after the first 10 ms (the start settles the contact) and its standard
    error from the fit (m/s^2)."""
    settled = t > 0.01
    (slope, _), cov = np.polyfit(t[settled], vx[settled], 1, cov=True)
    return slope, float(np.sqrt(cov[0, 0]))


def rolling_prediction(template, rolling_friction):
    """Deceleration (m/s^2) by the rolling-friction torque M_r = mu_r R |F_n| (Table 1; laws.py and
    forces.py: R the particle's radius at a wall), |F_n| = m g on average (no vertical motion).

    Rolling without slipping along +x (omega_z = -v / r), F_t the friction force along x, both
    friction and the contact's no-slip point at the apex, the middle of the overlap: r = R - d / 2
    below the centre, d the static Hertz overlap. m dv/dt = F_t and I domega_z/dt = r F_t + M_r
    (M_r opposes omega_z < 0); with dv/dt = -r domega_z/dt this gives
    dv/dt = -M_r r / (I + m r^2) = -mu_r g m R r / (I + m r^2), i.e. -mu_r g / 1.4 for a solid
    sphere up to the lever r / R (1 - 4.6e-4 here, which moves dv/dt by +2e-4).
    """
    m = RHO * template.volume
    inertia = RHO * template.principal_moments[2]
    lever = R - 0.5 * static_overlap(template)
    return -rolling_friction * 9.81 * m * R * lever / (inertia + m * lever ** 2)


@pytest.mark.parametrize("rolling_friction", [0.002, 0.01])
def test_exact_sphere_decelerates_by_rolling_friction(templates, rolling_friction):
    """The exact sphere has no discretisation, and the kick-drift-kick step integrates a constant
    deceleration exactly: only rounding is left (measured 2e-10). The bound, 1e-5, is 20 x below
    the apex lever's share (2e-4), so a contact taken at R instead of R - d / 2 fails it."""
    template = templates["exact"]
    t, vx, wz = roll(template, rolling_friction)
    a, _ = deceleration(t, vx)
    want = rolling_prediction(template, rolling_friction)
    print(f"\nexact sphere mu_r = {rolling_friction}: a = {a:.7f} m/s^2, predicted {want:.7f} "
          f"({a / want - 1:+.1e}); final slip v + omega R = {vx[-1] + wz[-1] * R:.1e} m/s")
    assert a == pytest.approx(want, rel=1e-5)
    assert np.all(np.abs(vx + wz * R) < 1e-3)  # rolls, does not slide
    assert want == pytest.approx(-rolling_friction * 9.81 / 1.4, rel=1e-3)  # solid sphere: I = 2/5 m R^2


# A node polytope of spacing h rolling on a plane lifts its centre by ~h^2 / (8 R) per node and
# can lose that much energy each time: a rolling resistance of up to h / (8 R) (0.014 at 1000
# nodes on R = 2 mm, 7 x the paper's mu_r = 0.002). The fitted law follows the surfaces and
# spreads the force as -grad of a potential (lsdem/kernels/narrowphase.py), so the nodes should
# leave a level-set sphere rolling like the exact one. The bound is the 1 % to which the project
# holds level-set spheres against the exact law (restitution and contact time of the impacts
# above), of the rolling-friction deceleration at mu_r = 0.002, plus three standard errors of
# the fit. Measured (2026-12, v = 0.1 m/s): with mu_r = 0 the nodes alone give -0.47 % / +0.19 %
# / -0.02 % of it at 500 / 1000 / 2000 nodes; with mu_r = 0.002 the deceleration is within
# +0.30 % / -0.23 % / +0.02 % of the prediction, with mu_r = 0.01 within -0.07 % / -0.08 % / -0.002 %.
LEVEL_SET_ROLLING_TOLERANCE = 0.01


@pytest.mark.parametrize("nodes", NODES)
def test_level_set_sphere_rolls_freely_without_rolling_friction(templates, nodes):
    template = templates[nodes]
    t, vx, _ = roll(template, 0.0)
    a, error = deceleration(t, vx)
    scale = abs(rolling_prediction(template, 0.002))
    print(f"\nlevel-set sphere, {nodes} nodes, mu_r = 0: a = {a:+.2e} m/s^2 ({a / scale:+.2%} of the "
          f"deceleration at mu_r = 0.002), fit error {error:.1e}")
    assert abs(a) <= LEVEL_SET_ROLLING_TOLERANCE * scale + 3 * error


@pytest.mark.parametrize("rolling_friction", [0.002, 0.01])
@pytest.mark.parametrize("nodes", NODES)
def test_level_set_sphere_decelerates_by_rolling_friction(templates, nodes, rolling_friction):
    template = templates[nodes]
    t, vx, wz = roll(template, rolling_friction)
    a, error = deceleration(t, vx)
    want = rolling_prediction(template, rolling_friction)
    scale = abs(rolling_prediction(template, 0.002))
    print(f"\nlevel-set sphere, {nodes} nodes, mu_r = {rolling_friction}: a = {a:.6f} m/s^2, predicted "
          f"{want:.6f} ({a / want - 1:+.3%}), fit error {error:.1e}")
    assert abs(a - want) <= LEVEL_SET_ROLLING_TOLERANCE * scale + 3 * error
    assert np.all(np.abs(vx + wz * R) < 1e-3)  # rolls, does not slide
