"""The linear law (``[material] law = "linear"``) in the solver, against its own impact ODE.

Two spheres, R = 2 mm, rho = 2500, head-on at 1 m/s without gravity, and one sphere on a
plane; k_n derived as YADE's FrictPhys does (E R for two equal spheres and at a wall,
E = 1e7 Pa), k_s / k_n = 0.25. The ODE is lsdem.laws.linear_impact (itself checked against
the closed forms in tests/lsdem/test_linear_law.py). The exact-sphere path (``sphere(R)``) and
the level-set path (``Ellipsoid(R, R, R)``: node-to-grid contacts whose fitted equivalent
overlap the law turns into k_n delta) are held to 0.5 % in restitution and duration.
dt = 5e-7 s resolves the contact (~1.4e-4 s for the pair) in ~290 steps: the half-step velocity
the dashpot sees then costs < 0.3 % of restitution at these damping ratios (first order in dt,
tests/lsdem/test_linear_law.py), and the duration, counted in whole steps, is within a step
(0.35 %). Measured: within 0.2 % on both paths at 500-2000 nodes.
"""

import numpy as np
import pytest

from lsdem.laws import LinearLaw, linear_impact
from lsdem.simulation import Simulation, Walls
from lsdem.state import State
from shtools import shape as S
from tinycases import particles_of
from shtools import template as T

R = 2e-3
RHO = 2500.0
E = 1e7
DT = 5e-7
MASS = RHO * 4.0 / 3.0 * np.pi * R ** 3
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module", autouse=True)
def _one_thread(single_thread):
    """A few bodies: one thread (tests/lsdem/conftest.py)."""


@pytest.fixture(scope="module")
def templates():
    return {"exact": T.build_template(S.sphere(R)), 1000: T.build_template(S.Ellipsoid(R, R, R), node_count=1000)}


def _law(zeta, friction=0.0):
    return LinearLaw(youngs_modulus=E, stiffness_ratio=0.25, damping_ratio=zeta, friction=friction,
                     rolling_friction=0.0)


def _particles(template, n):
    return particles_of(template, n, RHO)


def _watch(sim, limit=40000):
    """Step until the contact that starts has ended; returns the duration (s)."""
    first = last = None
    for k in range(1, limit):
        sim.advance(1)
        if len(sim.contacts()["i"]):
            first = k if first is None else first
            last = k
        elif first is not None:
            return (last - first + 1) * sim.dt
    raise AssertionError("the collision did not end")


def collide_pair(template, law, speed=1.0):
    gap = 1e-5
    x = np.array([[-R - gap, 0, 0], [R + gap, 0, 0]])
    v = np.array([[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
    state = State(x, v, np.tile(IDENTITY, (2, 1)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    sim = Simulation([template], _particles(template, 2), state, law, gravity=(0, 0, 0), dt=DT)
    duration = _watch(sim)
    return (state.velocity[1, 0] - state.velocity[0, 0]) / speed, duration


def collide_wall(template, law, speed=1.0):
    gap = 1e-5
    state = State(np.array([[0.0, R + gap, 0.0]]), np.array([[0.0, -speed, 0.0]]), IDENTITY[None].copy(),
                  np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    sim = Simulation([template], _particles(template, 1), state, law,
                     walls=Walls().with_plane((0, 0, 0), (0, 1, 0), -10), gravity=(0, 0, 0), dt=DT)
    duration = _watch(sim)
    return state.velocity[0, 1] / speed, duration


@pytest.mark.parametrize("body", ["exact", 1000])
@pytest.mark.parametrize("zeta", [0.0, 0.2])
def test_pair_impact_follows_the_linear_ode(templates, body, zeta):
    law = _law(zeta)
    k_n, _ = law.stiffness(R, R)
    assert k_n == pytest.approx(E * R)  # YADE's 2 E Ra Rb / (Ra + Rb) for equal spheres
    e_ode, t_ode = linear_impact(k_n, MASS / 2, zeta, 1.0)
    e, duration = collide_pair(templates[body], law)
    assert e == pytest.approx(e_ode, rel=0.005)
    assert duration == pytest.approx(t_ode, rel=0.005)


@pytest.mark.parametrize("body", ["exact", 1000])
def test_wall_impact_follows_the_linear_ode(templates, body):
    law = _law(0.2)
    k_n, _ = law.stiffness(R)  # a wall: YADE's E R
    e_ode, t_ode = linear_impact(k_n, MASS, 0.2, 1.0)
    e, duration = collide_wall(templates[body], law)
    assert e == pytest.approx(e_ode, rel=0.005)
    assert duration == pytest.approx(t_ode, rel=0.005)


def test_the_linear_law_is_not_hertz(templates):
    """The same impact under Table 1's law lasts differently and rebounds differently: the
    law column of the material vector reaches the kernels (a test that could pass with the
    Hertz branch alone would be none)."""
    from lsdem.simulation import MaterialLaw

    e_lin, t_lin = collide_pair(templates["exact"], _law(0.2))
    e_hertz, t_hertz = collide_pair(templates["exact"], MaterialLaw(E, 0.3, 0.0, 0.0, 0.3, 0.0))
    assert abs(t_lin / t_hertz - 1.0) > 0.1
    assert abs(e_lin - e_hertz) > 0.05


def test_given_stiffness_is_used_as_given(templates):
    law = LinearLaw(youngs_modulus=E, normal_stiffness=5e4, shear_stiffness=1e4, damping_ratio=0.1,
                    rolling_friction=0.0)
    e_ode, t_ode = linear_impact(5e4, MASS / 2, 0.1, 1.0)
    e, duration = collide_pair(templates["exact"], law)
    assert e == pytest.approx(e_ode, rel=0.005)
    assert duration == pytest.approx(t_ode, rel=0.005)


def test_a_linear_law_case_runs_and_keeps_its_energy_books(tmp_path):
    """`lsdem run` on a drum case with law = "linear": the time step is a twentieth of the linear
    contact time, the health checks (whose elastic energy is 1/2 k_n delta^2 under this law)
    pass, and the bed settles into contacts."""
    import subprocess
    import sys
    from pathlib import Path

    import h5py

    from lsdem.case import load_case
    from lsdem.health import elastic_energy, linear_normal_stiffness

    case_file = tmp_path / "drum.toml"
    case_file.write_text("""
seed = 3
[drum]
radius = 0.012
length = 0.012
rpm = 30.0
[material]
law = "linear"
stiffness_ratio = 0.25
damping_ratio = 0.3
[[particles]]
shape = "sphere"
count = 30
equivalent_diameter = 0.004
[time]
dt = "auto"
settle = 0.05
duration = 0.05
[output]
frame_interval = 0.025
""")
    lsdem = Path(sys.executable).parent / "lsdem"
    done = subprocess.run([str(lsdem), "run", str(case_file), "--out", str(tmp_path / "run"), "--threads", "1"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "1/20.0 of the linear-law collision time" in done.stderr
    with h5py.File(tmp_path / "run" / "trajectory.h5") as f:
        offsets = f["contacts/frame_offset"][:]
    assert offsets[-1] - offsets[-2] > 20  # the last frame's bed is in contact

    case = load_case(case_file)
    k = linear_normal_stiffness(case, np.array([R, R]), np.array([R, np.inf]))
    assert k == pytest.approx([E * R, E * R])
    contacts = {"i": np.array([0, 0]), "j": np.array([1, -1]), "overlap": np.array([1e-5, 2e-5])}
    from lsdem.state import Particles as P

    particles = P(template=np.zeros(2, np.int64), species=np.zeros(2, np.int64), mass=np.ones(2),
                  inertia=np.ones((2, 3)), radius=np.full(2, R), bounding_radius=np.full(2, R))
    assert elastic_energy(case, particles, contacts) == pytest.approx(0.5 * E * R * (1e-5 ** 2 + 2e-5 ** 2))
