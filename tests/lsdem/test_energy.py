"""Conservation laws of the full time loop, and determinism.

* Energy: with damping, friction and rolling friction off, kinetic + gravitational
  + elastic energy is conserved within the issue's 0.5 % over ~1000 collisions in a
  closed box of six planes (drift relative to the initial kinetic energy). The
  elastic energy is 8/15 E* sqrt(R*) delta^2.5 of every contact's overlap (the
  analytic one of exact spheres, the fitted one of level-set contacts: the law is
  Hertz on it, lsdem.kernels.narrowphase).
  The gases run on one numba thread: a few dozen bodies gain nothing from two.
* Momentum: an isolated pair with every dissipative term on keeps its total
  linear momentum and its angular momentum about the origin.
* Determinism: the same state gives the same bits, on 1 or 2 numba threads.
"""

import numba
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import naive

from lsdem.simulation import MaterialLaw, Simulation, Walls
from lsdem.state import Particles, State, rotate
from shtools import shape as S
from shtools import template as T

R = 2e-3
RHO = 2500.0
E = 1e7
NU = 0.3
E_STAR = E / (2 * (1 - NU ** 2))
G = 9.81


@pytest.fixture(scope="module", autouse=True)
def _one_thread(single_thread):
    """These tests simulate a few bodies: one thread (tests/lsdem/conftest.py)."""


@pytest.fixture(scope="module")
def templates():
    return [T.build_template(S.sphere(R)),
            T.build_template(S.Ellipsoid(0.8 * R, R, 1.25 * R), node_count=300)]


def box(half):
    walls = Walls()
    for axis in range(3):
        for side in (-1.0, 1.0):
            point = np.zeros(3)
            point[axis] = side * half
            normal = np.zeros(3)
            normal[axis] = -side
            walls = walls.with_plane(point, normal, -10 - len(walls.ids))
    return walls


def gas(templates, kinds, size, seed, material, dt, speed=0.4, spin=20.0):
    """Particles of template indices ``kinds`` on a jittered lattice in a closed box of edge
    ``size`` (m), random velocities (~speed m/s per component) and spins."""
    rng = np.random.default_rng(seed)
    kinds = np.asarray(kinds, dtype=np.int64)
    n = len(kinds)
    bound = max(t.bounding_radius for t in templates)
    per_side = int(np.ceil(n ** (1 / 3)))
    spacing = (size - 2 * bound) / per_side
    lattice = np.array([[i, j, k] for i in range(per_side) for j in range(per_side) for k in range(per_side)])[:n]
    position = lattice * spacing + bound + 0.5 * spacing - 0.5 * size
    position += rng.uniform(-0.01, 0.01, position.shape) * spacing
    mass = np.array([RHO * templates[k].volume for k in kinds])
    inertia = np.array([RHO * templates[k].principal_moments for k in kinds])
    particles = Particles(kinds, np.arange(n) % 2, mass, inertia,
                          np.array([templates[k].equivalent_radius for k in kinds]),
                          np.array([templates[k].bounding_radius for k in kinds]))
    q = Rotation.random(n, random_state=seed).as_quat(scalar_first=True)
    state = State(position, rng.normal(size=(n, 3)) * speed, q, rng.normal(size=(n, 3)) * inertia * spin,
                  np.zeros((n, 3)), np.zeros((n, 3)))
    return Simulation(templates, particles, state, material, walls=box(0.5 * size), gravity=(0, -G, 0), dt=dt)


def elastic_energy(sim):
    """Elastic energy of every current contact, 8/15 E* sqrt(R*) delta^2.5: the Hertz potential
    of the overlap each contact reports (the exact spheres' analytic one, the fitted one of a
    level-set contact); a wall has R* = R_i."""
    p = sim.particles
    c = sim.contacts()
    r_i = p.radius[c["i"]]
    r_j = p.radius[np.maximum(c["j"], 0)]
    r_star = np.where(c["j"] >= 0, r_i * r_j / (r_i + r_j), r_i)
    return float(np.sum(8.0 / 15.0 * E_STAR * np.sqrt(r_star) * c["overlap"] ** 2.5)), c


def total_energy(sim):
    """Kinetic + m g y + the elastic energy of the current contacts."""
    p, s = sim.particles, sim.state
    translational, rotational = sim.kinetic_energy()
    potential = float(np.sum(p.mass * G * s.position[:, 1]))
    elastic, c = elastic_energy(sim)
    return translational + rotational + potential + elastic, c


def energy_run(sim, seconds, chunk=25):
    """Advance, sampling the energy every ``chunk`` steps (much shorter than a collision).

    Returns (energy errors relative to the initial kinetic energy, contact starts). The
    kinetic energy is the stricter scale: the potential's zero is arbitrary.
    """
    e0, c = total_energy(sim)
    scale = sum(sim.kinetic_energy())
    active = set(zip(c["i"].tolist(), c["j"].tolist()))
    starts = 0
    errors = []
    for _ in range(int(round(seconds / (sim.dt * chunk)))):
        sim.advance(chunk)
        e, c = total_energy(sim)
        errors.append((e - e0) / scale)
        now = set(zip(c["i"].tolist(), c["j"].tolist()))
        starts += len(now - active)
        active = now
    return np.array(errors), starts


FRICTIONLESS = MaterialLaw(E, NU, 0.0, 0.0, 0.0, 0.0)


def test_energy_conserved_exact_spheres(templates):
    sim = gas(templates, [0] * 40, 0.03, seed=3, material=FRICTIONLESS, dt=3e-6)
    errors, starts = energy_run(sim, 0.3)
    drift = np.max(np.abs(errors))
    print(f"\n40 exact spheres, dt 3e-6, 0.3 s: {starts} collisions, max |dE|/KE0 = {drift:.2e}, "
          f"final {errors[-1]:+.2e}, overflow {sim.overflow}")
    assert starts > 900
    assert drift < 5e-3
    assert sim.overflow == 0


def test_energy_conserved_with_a_few_level_set_bodies(templates):
    sim = gas(templates, [1] * 4 + [0] * 36, 0.03, seed=3, material=FRICTIONLESS, dt=2e-6)
    errors, starts = energy_run(sim, 0.3)
    drift = np.max(np.abs(errors))
    print(f"\n4 level-set ellipsoids + 36 spheres, dt 2e-6, 0.3 s: {starts} collisions, "
          f"max |dE|/KE0 = {drift:.2e}, final {errors[-1]:+.2e}")
    assert starts > 900
    assert drift < 5e-3


def test_energy_conserved_level_set_bodies_only(templates):
    """12 level-set ellipsoids (300 nodes) in a 20 mm box, ~1000 collisions, all of them
    node-to-grid or node-to-plane."""
    sim = gas(templates, [1] * 12, 0.02, seed=3, material=FRICTIONLESS, dt=2e-6)
    errors, starts = energy_run(sim, 0.75)
    drift = np.max(np.abs(errors))
    print(f"\n12 level-set ellipsoids, dt 2e-6, 0.75 s: {starts} collisions, max |dE|/KE0 = {drift:.2e}, "
          f"final {errors[-1]:+.2e}, overflow {sim.overflow}")
    assert starts > 900
    assert drift < 5e-3
    assert sim.overflow == 0


@pytest.mark.slow
def test_energy_conserved_level_set_bodies_only_small_step(templates):
    """The same gas at half the step, ~1000 collisions."""
    sim = gas(templates, [1] * 12, 0.02, seed=3, material=FRICTIONLESS, dt=1e-6)
    errors, starts = energy_run(sim, 0.7, chunk=50)
    drift = np.max(np.abs(errors))
    print(f"\n12 level-set ellipsoids, dt 1e-6, 0.7 s: {starts} collisions, max |dE|/KE0 = {drift:.2e}, "
          f"final {errors[-1]:+.2e}")
    assert starts > 800
    assert drift < 5e-3


# ---------------------------------------------------------------------------------------------
# momentum of an isolated pair
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pair_templates():
    return [T.build_template(S.Ellipsoid(1.6e-3, 2e-3, 2.5e-3), node_count=400),
            T.build_template(S.Ellipsoid(1.2e-3, 1.5e-3, 1.8e-3), node_count=400)]


def momenta(sim):
    m = sim.particles.mass[:, None]
    s = sim.state
    linear = np.sum(m * s.velocity, axis=0)
    angular = np.sum(np.cross(s.position, m * s.velocity), axis=0) + np.sum(rotate(s.quaternion, s.angular_momentum),
                                                                             axis=0)
    return linear, angular


def pair_collision(pair_templates, kinds, rolling_friction):
    kinds = np.asarray(kinds)
    mass = np.array([RHO * pair_templates[k].volume for k in kinds])
    inertia = np.array([RHO * pair_templates[k].principal_moments for k in kinds])
    particles = Particles(kinds, np.array([0, 1]), mass, inertia,
                          np.array([pair_templates[k].equivalent_radius for k in kinds]),
                          np.array([pair_templates[k].bounding_radius for k in kinds]))
    q = Rotation.random(2, random_state=5).as_quat(scalar_first=True)
    x = np.array([[-2.2e-3, 0.3e-3, 0.1e-3], [2.2e-3, -0.4e-3, 0.2e-3]]) + [1e-3, 2e-3, -5e-4]
    v = np.array([[0.6, 0.1, -0.05], [-0.5, 0.05, 0.1]])
    L = inertia * np.array([[30.0, -50.0, 20.0], [-40.0, 10.0, 60.0]])
    state = State(x, v, q, L, np.zeros((2, 3)), np.zeros((2, 3)))
    sim = Simulation(pair_templates, particles, state, MaterialLaw(E, NU, 0.3, rolling_friction, 0.3, 0.3), dt=1e-6)
    before = momenta(sim)
    seen = 0
    for _ in range(60):
        sim.advance(25)
        seen = max(seen, len(sim.contacts()["i"]))
    return before, momenta(sim), seen, sim


@pytest.mark.parametrize("kinds, rolling_friction", [([0, 0], 0.0), ([0, 0], 0.01), ([0, 1], 0.0)])
def test_isolated_pair_conserves_momentum(pair_templates, kinds, rolling_friction):
    (p0, j0), (p1, j1), seen, sim = pair_collision(pair_templates, kinds, rolling_friction)
    spin = np.linalg.norm(np.sum(rotate(sim.state.quaternion, sim.state.angular_momentum), axis=0))
    print(f"\npair {kinds}, mu_r {rolling_friction}: |dP|/|P| = {np.linalg.norm(p1 - p0) / np.linalg.norm(p0):.1e}, "
          f"|dJ|/|J| = {np.linalg.norm(j1 - j0) / np.linalg.norm(j0):.1e} (spin part of J {spin:.2e})")
    assert seen >= 1
    # the collision really exchanged momentum and spin
    assert np.linalg.norm(sim.state.velocity[0] - [0.6, 0.1, -0.05]) > 0.1
    assert np.linalg.norm(p1 - p0) < 1e-12 * np.linalg.norm(p0)
    assert np.linalg.norm(j1 - j0) < 1e-11 * np.linalg.norm(j0)


def test_rolling_friction_follows_table_1_for_unequal_bodies():
    """Table 1 gives each body its own rolling torque, mu_r R_i |F_n| against the relative
    spin. For R_i != R_j the two do not cancel (the paper's law, kept as specified; the
    paper's studies use one particle size, where the couple balances exactly)."""
    from lsdem.kernels import forces, narrowphase as nph

    mp = nph.MAX_PATCHES
    material = MaterialLaw(E, NU, 0.3, 0.01, 0.0, 0.0).vector()
    delta = np.array([1e-5] + [0.0] * (mp - 1))
    normal = np.zeros((mp, 3)); normal[0] = (1.0, 0.0, 0.0)
    point = np.zeros((mp, 3))
    r_n, r_g = 1e-3, 3e-3
    w_n, w_g = np.array([0.0, 0.0, 5.0]), np.array([0.0, 0.0, -1.0])
    x_n, x_g = np.array([r_n, 0.0, 0.0]), np.array([-r_g, 0.0, 0.0])
    out = np.zeros((3, 3))
    geometry, spring = np.zeros((mp, forces.GEOMETRY)), np.zeros((mp, 3))
    r_star = r_n * r_g / (r_n + r_g)
    force = np.zeros((mp, 3))
    force[0] = 4.0 / 3.0 * E_STAR * np.sqrt(r_star) * delta[0] ** 1.5 * normal[0]  # the elastic force on n
    torque = np.zeros((mp, 3))  # about x_n: the point is on the line of centres
    forces.respond(1, (delta, normal, point, force, torque), (x_n, np.zeros(3), w_n, r_n), (x_g, np.zeros(3), w_g, r_g),
                   False, np.array([1.0, 0, 0, 0]), (0, geometry, spring),
                   (np.zeros((mp, 3)), np.zeros((mp, 3)), np.zeros(mp, bool)), (1e-4, r_star, 1e-6, 1e-6), material,
                   1e-9, out)
    fn = geometry[0, 1]
    assert fn == pytest.approx(force[0, 0], rel=1e-12) and fn > 0  # undamped: the elastic force
    # the normal force has no lever arm (the point is on the line of centres); the spins slip
    # at the point, so friction adds its torque (Table 1 by tests/naive.py), then rolling
    r_pn, r_pg = point[0] - x_n, point[0] - x_g
    slip = np.cross(w_n, r_pn) - np.cross(w_g, r_pg)
    f_t, _, _ = naive.table1_tangential(fn, delta[0], np.zeros(3), slip, normal[0], 1e-9, NU, 1e-6, 0.3, 0.0)
    np.testing.assert_allclose(out[1], np.cross(r_pn, f_t) + [0.0, 0.0, -0.01 * r_n * fn], rtol=1e-12)
    np.testing.assert_allclose(out[2], np.cross(r_pg, -f_t) + [0.0, 0.0, +0.01 * r_g * fn], rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# determinism
# ---------------------------------------------------------------------------------------------

def _deterministic_run(templates, threads):
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        sim = gas(templates, [1, 0] * 8, 0.02, seed=11, material=MaterialLaw(E, NU, 0.3, 0.002, 0.3, 0.3), dt=2e-6)
        sim.advance(3000)
        return sim
    finally:
        numba.set_num_threads(previous)


@pytest.fixture(scope="module")
def determinism_runs(templates):
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    return {"a": _deterministic_run(templates, threads), "b": _deterministic_run(templates, threads),
            "one": _deterministic_run(templates, 1), "threads": threads}


def _same_bits(x, y):
    s, t = x.state, y.state
    for name in ("position", "velocity", "quaternion", "angular_momentum", "force", "torque"):
        assert np.array_equal(getattr(s, name), getattr(t, name)), name
    a, b = x.contact_store, y.contact_store
    assert np.array_equal(a.pair_spring, b.pair_spring) and np.array_equal(a.wall_spring, b.wall_spring)


def test_calls_of_any_length_give_the_same_bits(templates):
    """Within a call, a step's kick and drift run in the particle pass of the step before
    (step._evaluate_forces' chain); a call starts and ends them on its own. The same 2000 steps
    in one call and in calls of 1 to 7 steps must give the same bits."""
    law = MaterialLaw(E, NU, 0.3, 0.002, 0.3, 0.3)
    whole = gas(templates, [1, 0] * 8, 0.02, seed=11, material=law, dt=2e-6)
    pieces = gas(templates, [1, 0] * 8, 0.02, seed=11, material=law, dt=2e-6)
    whole.advance(2000)
    done, chunk = 0, 0
    while done < 2000:
        n = min(1 + chunk % 7, 2000 - done)
        pieces.advance(n)
        done, chunk = done + n, chunk + 1
    assert whole.rebuilds > 0 and len(whole.contacts()["i"]) + int(whole.contact_store.pair_spring.any()) > 0
    _same_bits(whole, pieces)
    assert whole.drum_angle == pieces.drum_angle


def test_same_state_gives_the_same_bits(determinism_runs):
    run = determinism_runs["a"]
    assert len(run.contacts()["i"]) > 0 or run.rebuilds > 0  # something happened
    _same_bits(run, determinism_runs["b"])


def test_one_and_two_threads_give_the_same_bits(determinism_runs):
    if determinism_runs["threads"] < 2:
        pytest.fail("numba has a single thread here (NUMBA_NUM_THREADS=1): cannot compare 1 vs 2 threads")
    _same_bits(determinism_runs["a"], determinism_runs["one"])


@pytest.mark.parametrize("lanes", [1, 2, 3, 8])
def test_lane_split_covers_every_row_once_and_balances_cost(lanes):
    """Stage 5 gives each lane a contiguous block of rows cut by cost: the blocks must cover
    every row exactly once, in order, whatever the row count, and no lane may carry more than
    its share of the cost by more than the one costliest row (the best any contiguous cut can do)."""
    from lsdem.kernels import step

    rng = np.random.default_rng(lanes)
    for rows in list(range(0, 4 * lanes + 2)) + [1000, 3207]:
        for cost in (np.ones(rows), rng.choice([1.0, 4.0, 1000.0, 3000.0], size=rows), np.arange(rows, 0.0, -1.0)):
            bounds = np.empty(lanes + 1, dtype=np.int64)
            step.lane_split.py_func(cost, bounds)
            assert bounds[0] == 0 and bounds[-1] == rows and np.all(np.diff(bounds) >= 0), (rows, bounds)
            if rows:
                load = np.array([cost[bounds[l]:bounds[l + 1]].sum() for l in range(lanes)])
                assert load.max() <= cost.sum() / lanes + cost.max() + 1e-9, (rows, load)


def test_lane_split_follows_the_cost_of_contacts():
    """A pair list whose costly (level-set, touching) pairs all sit at its start: the pair blocks
    of two lanes are cut there, not at the middle of the list."""
    from lsdem.kernels import step

    pairs = np.array([[i, i + 1] for i in range(99)], dtype=np.int64)
    x = np.zeros((100, 3))
    x[:, 0] = np.arange(100) * 1.0
    bound = np.full(100, 0.6)  # neighbours in reach
    x[20:, 0] += np.arange(80) * 10.0  # from particle 20 on, everyone is apart
    template = np.zeros(100, dtype=np.int64)
    t_sphere = np.array([False])
    p_count = np.zeros(99, dtype=np.int64)
    cost = np.empty(99)
    step.pair_costs.py_func(pairs, x, bound, template, t_sphere, p_count, cost)
    assert np.all(cost[:19] == step.SPLIT_COST_LEVELSET) and np.all(cost[20:] == 1.0)
    bounds = np.empty(3, dtype=np.int64)
    step.lane_split.py_func(cost, bounds)
    assert 5 <= bounds[1] <= 12, bounds


def test_node_caches_only_where_a_level_set_body_is(templates):
    """Pairs of exact spheres never use the per-pair node caches: a gas of spheres keeps none
    (also across rebuilds of the pair list), one with an ellipsoid among them keeps a row per pair."""
    law = MaterialLaw(E, NU, 0.3, 0.002, 0.3, 0.3)
    spheres = gas(templates[:1], [0] * 8, 0.02, seed=3, material=law, dt=2e-6, speed=2.0)
    mixed = gas(templates, [0] * 7 + [1], 0.02, seed=3, material=law, dt=2e-6, speed=2.0)
    for sim in (spheres, mixed):
        sim.advance(2000)
        assert sim.rebuilds > 0
    assert all(len(a) == 0 for a in spheres.contact_store.pair_cache)
    pairs = len(mixed.contact_store.pairs)
    assert all(len(a) == pairs for a in mixed.contact_store.pair_cache) and pairs > 0
