"""Rotation: the quaternion kernels against scipy, and the torque-free asymmetric top
(energy, world angular momentum, the intermediate-axis flip and its elliptic period).

The top is one particle: numba runs it on one thread (with OpenMP's passive waiting the
parallel regions of a step cost far more than the work)."""

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

import naive
from lsdem.kernels import quaternion
from lsdem.simulation import MaterialLaw, Simulation
from lsdem.state import Particles, State, rotate
from shtools import shape as S
from shtools import template as T

RHO = 2500.0


# ---------------------------------------------------------------------------------------------
# quaternion kernels
# ---------------------------------------------------------------------------------------------

def test_rotate_and_inverse_match_scipy(rng):
    qs = Rotation.random(50, random_state=7)
    for r, q in zip(qs, qs.as_quat(scalar_first=True)):
        v = rng.normal(size=3)
        assert quaternion.rotate(q, *v) == pytest.approx(r.apply(v), abs=1e-14)
        assert quaternion.rotate_inverse(q, *v) == pytest.approx(r.inv().apply(v), abs=1e-14)
        back = quaternion.rotate_inverse(q, *quaternion.rotate(q, *v))
        assert back == pytest.approx(v, abs=1e-14)


def test_multiply_matches_scipy_composition():
    a, b = Rotation.random(2, random_state=3)
    product = quaternion.multiply(a.as_quat(scalar_first=True), b.as_quat(scalar_first=True))
    want = (a * b).as_quat(scalar_first=True)
    assert product == pytest.approx(want * np.sign(want[0] * product[0]), abs=1e-14)


def test_state_rotate_matches_kernel(rng):
    q = Rotation.random(10, random_state=5).as_quat(scalar_first=True)
    v = rng.normal(size=(10, 3))
    want = np.array([quaternion.rotate(q[k], *v[k]) for k in range(10)])
    assert rotate(q, v) == pytest.approx(want, abs=1e-14)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_free_rotation_about_a_principal_axis_is_exact(axis):
    """Spin about one principal axis: one step turns the body by omega h about that axis."""
    inertia = np.array([1.0, 2.0, 3.0])
    L = np.zeros(3)
    L[axis] = 0.7 * inertia[axis]   # omega = 0.7 rad/s
    q0 = Rotation.random(random_state=11)
    q = q0.as_quat(scalar_first=True)
    quaternion.free_rotation(q, L, inertia, 0.3)
    e = np.zeros(3)
    e[axis] = 1.0
    want = (q0 * Rotation.from_rotvec(0.21 * e)).as_quat(scalar_first=True)  # body-axis turn
    assert q == pytest.approx(want * np.sign(want[0] * q[0]), abs=1e-14)
    assert L[axis] == pytest.approx(0.7 * inertia[axis], rel=1e-15)


def test_free_rotation_of_an_isotropic_body_is_the_exact_turn_about_L(rng):
    """Three equal moments: omega = L / I is constant, and one step of h turns the body by
    omega h about it (scipy's composition), with L unchanged in the body frame."""
    inertia = np.full(3, 2.0)
    L = rng.normal(size=3)
    q0 = Rotation.random(random_state=4)
    q = q0.as_quat(scalar_first=True)
    body = L.copy()
    quaternion.free_rotation(q, body, inertia, 0.3)
    want = (q0 * Rotation.from_rotvec(0.3 * L / inertia)).as_quat(scalar_first=True)
    assert q == pytest.approx(want * np.sign(want[0] * q[0]), abs=1e-14)
    np.testing.assert_array_equal(body, L)
    q = q0.as_quat(scalar_first=True)
    quaternion.free_rotation(q, np.zeros(3), inertia, 0.3)  # no spin: no turn
    assert q == pytest.approx(q0.as_quat(scalar_first=True), abs=1e-15)


def test_free_rotation_step_keeps_world_angular_momentum(rng):
    inertia = np.array([1.0, 2.5, 4.0])
    q = Rotation.random(random_state=2).as_quat(scalar_first=True)
    L = rng.normal(size=3)
    world = Rotation.from_quat(q, scalar_first=True).apply(L)
    for _ in range(100):
        quaternion.free_rotation(q, L, inertia, 0.05)
    assert Rotation.from_quat(q, scalar_first=True).apply(L) == pytest.approx(world, abs=1e-13)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)


# ---------------------------------------------------------------------------------------------
# the torque-free asymmetric top in the full time loop
# ---------------------------------------------------------------------------------------------

DT = 5e-5
OMEGA = 50.0     # rad/s about the intermediate axis
TILT = 0.1       # perturbation along the other two axes, relative
PERIODS = 5


@pytest.fixture(scope="module")
def top():
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _top()
    finally:
        numba.set_num_threads(previous)


def _top():
    template = T.build_template(S.Ellipsoid(1e-3, 1.5e-3, 2.5e-3), node_count=100, cells_per_diameter=8)
    inertia = RHO * template.principal_moments
    assert inertia[0] < inertia[1] < inertia[2]
    L = inertia[1] * OMEGA * np.array([TILT, 1.0, TILT])
    period = naive.free_top_flip_period(inertia, L)
    particles = Particles(np.zeros(1, np.int64), np.zeros(1, np.int64), np.array([RHO * template.volume]),
                          inertia[None], np.array([template.equivalent_radius]),
                          np.array([template.bounding_radius]))
    q0 = np.array([[0.9, 0.1, -0.3, 0.2]])
    q0 /= np.linalg.norm(q0)
    state = State(np.zeros((1, 3)), np.zeros((1, 3)), q0, L[None].copy(), np.zeros((1, 3)), np.zeros((1, 3)))
    sim = Simulation([template], particles, state, MaterialLaw(1e7, 0.3, 0.3, 0.002, 0.3, 0.3), dt=DT)
    energy0 = sum(sim.kinetic_energy())
    world0 = rotate(state.quaternion, state.angular_momentum)[0].copy()
    chunk = 20
    times, middle, energy, world = [], [], [], []
    for k in range(int(PERIODS * period / (DT * chunk)) + 1):
        sim.advance(chunk)
        times.append((k + 1) * chunk * DT)
        middle.append(state.angular_momentum[0, 1])
        energy.append(sum(sim.kinetic_energy()))
        world.append(rotate(state.quaternion, state.angular_momentum)[0])
    return dict(inertia=inertia, L0=L, period=period, energy0=energy0, world0=world0, times=np.array(times),
                middle=np.array(middle), energy=np.array(energy), world=np.array(world), sim=sim)


def test_free_top_conserves_kinetic_energy(top):
    drift = np.max(np.abs(top["energy"] - top["energy0"])) / top["energy0"]
    print(f"\nasymmetric top over {PERIODS} flip periods ({len(top['times']) * 20} steps): "
          f"max |dE|/E = {drift:.2e}")
    assert drift < 1e-6


def test_free_top_conserves_world_angular_momentum(top):
    drift = np.max(np.linalg.norm(top["world"] - top["world0"], axis=1)) / np.linalg.norm(top["world0"])
    print(f"\nmax |dL_world|/|L| = {drift:.2e}")
    assert drift < 1e-6


def test_free_top_stays_in_place(top):
    s = top["sim"].state
    assert np.all(s.position == 0.0) and np.all(s.velocity == 0.0)


def _crossings(t, y):
    i = np.nonzero(np.sign(y[1:]) != np.sign(y[:-1]))[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def test_intermediate_axis_flip_period_is_the_elliptic_period(top):
    """The body-frame middle component of L reverses twice per period T = 4 K(k) / lambda."""
    crossings = _crossings(top["times"], top["middle"])
    assert len(crossings) >= 2 * PERIODS - 1
    periods = crossings[2:] - crossings[:-2]
    half = np.diff(crossings)
    print(f"\nflip period measured {periods.mean():.6f} s (spread {np.ptp(periods):.1e}), "
          f"elliptic {top['period']:.6f} s, relative error {periods.mean() / top['period'] - 1:.1e}")
    assert periods == pytest.approx(np.full(len(periods), top["period"]), rel=1e-4)
    assert half == pytest.approx(np.full(len(half), top["period"] / 2), rel=1e-3)  # sn is odd: equal halves
    # between flips the middle component swings to about the full momentum and back
    assert np.max(top["middle"]) > 0.9 * top["L0"][1] and np.min(top["middle"]) < -0.9 * top["L0"][1]


def test_elliptic_period_matches_euler_equations():
    """The reference itself: Euler's equations integrated by scipy give the same period."""
    inertia = np.array([1.0, 2.0, 3.5])
    L = np.array([0.05, 2.0, 0.1])

    def euler(t, l):
        return np.cross(l, l / inertia)

    sol = solve_ivp(euler, (0, 200), L, rtol=1e-11, atol=1e-13, dense_output=True, max_step=0.05)
    t = np.linspace(0, 200, 400001)
    crossings = _crossings(t, sol.sol(t)[1])
    periods = crossings[2:] - crossings[:-2]
    assert periods.mean() == pytest.approx(naive.free_top_flip_period(inertia, L), rel=1e-6)
