"""The sphere fast path (lsdem.kernels.spheres) against the general law (forces.respond).

The fast path writes the analytic contact and the Table 1 law of exact spheres on scalars so
that it can be inlined in the force pass; it must give the bits of forces.respond fed the same
analytic contact (its point midway in the overlap, its elastic force and torque), with and
without a history to inherit, sticking and sliding, against every kind of wall.
"""

import numpy as np
import pytest

from lsdem.kernels import contacts as slots, forces, narrowphase, spheres, walls as wallkernels
from lsdem.kernels.bundles import Bodies, PairContacts, ParticleTable, WallContacts, World
from lsdem.simulation import MaterialLaw, Walls

E, NU = 1e7, 0.3
MP = narrowphase.MAX_PATCHES
DT = 2e-5


def _material(rolling=0.002):
    return MaterialLaw(E, NU, 0.3, rolling, 0.3, 0.3).vector()


def _unit_quaternions(rng, count):
    q = rng.normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def _bodies(rng, count=2, radius=2e-3):
    """Random states of ``count`` spheres near the origin (radii within 30 % of ``radius``)."""
    r = radius * rng.uniform(0.7, 1.3, count)
    mass = 2500.0 * 4.0 / 3.0 * np.pi * r ** 3
    inertia = np.repeat((0.4 * mass * r ** 2)[:, None], 3, axis=1)
    return dict(x=np.zeros((count, 3)), v=rng.normal(0.0, 0.2, (count, 3)), q=_unit_quaternions(rng, count),
                omega=rng.normal(0.0, 30.0, (count, 3)), mass=mass, inertia=inertia, radius=r)


def _general_pair(b, old_count, old_geometry, old_spring, material):
    """forces.respond on the analytic contact of bodies 0 (node holder) and 1, as step's general
    path did it for exact spheres: (count, geometry, spring, force on 0, torque on 0, on 1)."""
    x, r = b["x"], b["radius"]
    d = x[0] - x[1]
    dist = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    delta = r[0] + r[1] - dist
    geometry = old_geometry.copy()
    spring = old_spring.copy()
    out = np.zeros((3, 3))
    if delta <= 0.0:
        return 0, geometry, spring, out[0], out[1], out[2]
    c_delta = np.zeros(MP)
    c_normal, c_point, c_force, c_torque = (np.zeros((MP, 3)) for _ in range(4))
    c_delta[0] = delta
    c_normal[0] = d / dist
    c_point[0] = x[1] + (r[1] - 0.5 * delta) * c_normal[0]
    r_star = r[0] * r[1] / (r[0] + r[1])
    narrowphase.hertz_point_contact(delta, material[forces.E_STAR], r_star, 0, x[0], c_normal, c_point, c_force,
                                    c_torque)
    m_star = b["mass"][0] * b["mass"][1] / (b["mass"][0] + b["mass"][1])
    least = b["inertia"].min(axis=1)
    spin = least[0] * least[1] / (least[0] + least[1])
    forces.respond(1, (c_delta, c_normal, c_point, c_force, c_torque), (x[0], b["v"][0], b["omega"][0], r[0]),
                   (x[1], b["v"][1], b["omega"][1], r[1]), False, b["q"][1], (old_count, geometry, spring),
                   (np.zeros((MP, 3)), np.zeros((MP, 3)), np.zeros(MP, bool)),
                   (0.5 * min(r[0], r[1]), r_star, m_star, spin), material, DT, out)
    return 1, geometry, spring, out[0], out[1], out[2]


def _kernel_bundles(b, material, walls=np.zeros((0, 8)), omega_drum=0.0):
    """(world, bodies, particles) of kernels.bundles for the bodies ``b``."""
    n = len(b["mass"])
    world = World(DT, np.zeros(3), omega_drum, material, walls)
    bodies = Bodies(b["x"], b["v"], b["q"], np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), b["omega"])
    particles = ParticleTable(np.zeros(n, np.int64), b["mass"], b["inertia"], b["radius"], b["radius"])
    return world, bodies, particles


def _fast_pair(b, old_count, old_geometry, old_spring, material):
    pairs = np.array([[0, 1]], dtype=np.int64)
    count = np.array([old_count], dtype=np.int64)
    geometry, spring = old_geometry[None].copy(), old_spring[None].copy()
    pair_force, pair_torque = np.zeros((1, 3)), np.zeros((1, 2, 3))
    no_cache = (np.zeros((0, slots.POSE)), np.zeros((0, narrowphase.CACHE_NODES), np.int16), np.zeros(0, np.int64))
    incidence = (np.array([0, 1, 2]), np.array([0, 0]), np.array([0, 1]))
    contacts = PairContacts(pairs, count, geometry, spring, *no_cache, *incidence, pair_force, pair_torque,
                            np.zeros((2, 3)))
    spheres.sphere_pair(0, *_kernel_bundles(b, material), contacts)
    return int(count[0]), geometry[0], spring[0], pair_force[0], pair_torque[0, 0], pair_torque[0, 1]


def _history(rng, b, anchor_scale):
    """One old slot with a random spring, its anchor a random offset of ``anchor_scale`` radii from
    where the new contact's anchor will be (found by a first call without history)."""
    material = _material()
    _, geometry, _, _, _, _ = _fast_pair(b, 0, np.zeros((MP, forces.GEOMETRY)), np.zeros((MP, 3)), material)
    geometry = geometry.copy()
    offset = rng.normal(size=3)
    geometry[0, slots.ANCHOR:slots.ANCHOR + 3] += anchor_scale * b["radius"].min() * offset / np.linalg.norm(offset)
    spring = np.zeros((MP, 3))
    spring[0] = rng.normal(0.0, 2e-6, 3)
    return geometry, spring


@pytest.mark.parametrize("anchor_scale", [None, 0.2, 0.7])  # no history, history inherited, too far
@pytest.mark.parametrize("seed", range(12))
def test_sphere_pair_is_the_general_law_bit_for_bit(seed, anchor_scale):
    rng = np.random.default_rng(seed)
    b = _bodies(rng)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    # overlaps from none to 2 % of the radii, so that some contacts slide and some stick
    b["x"][1] = b["x"][0] - direction * (b["radius"].sum() - rng.uniform(-0.002, 0.02) * b["radius"].min())
    b["x"] += rng.uniform(-0.05, 0.05, 3)
    if anchor_scale is None:
        old_count, geometry, spring = 0, np.zeros((MP, forces.GEOMETRY)), np.zeros((MP, 3))
    else:
        old_count = 1
        geometry, spring = _history(rng, b, anchor_scale)
    material = _material(rolling=[0.0, 0.002][seed % 2])
    general = _general_pair(b, old_count, geometry, spring, material)
    fast = _fast_pair(b, old_count, geometry, spring, material)
    assert fast[0] == general[0]
    if general[0] == 0:
        assert np.all(fast[3] == 0.0) and np.all(fast[4] == 0.0) and np.all(fast[5] == 0.0)
        return
    for name, f, g in zip(("slot", "spring", "force", "torque on i", "torque on j"), fast[1:], general[1:]):
        rows = slice(None) if name.startswith(("force", "torque")) else 0
        assert np.array_equal(f[rows][:slots.HOLDER] if name == "slot" else f[rows],
                              g[rows][:slots.HOLDER] if name == "slot" else g[rows]), name
    assert fast[1][0, slots.HOLDER] == 0.0  # the first member holds the nodes


def test_history_is_inherited_only_within_the_matching_distance():
    """The three branches above really differ: a near anchor keeps the old spring's length, a far
    one starts it from zero (the test could not fail if both gave the same spring)."""
    rng = np.random.default_rng(3)
    b = _bodies(rng)
    b["x"][1] = b["x"][0] - np.array([1.0, 0.0, 0.0]) * (b["radius"].sum() - 0.001 * b["radius"].min())
    b["omega"][:] = 0.0
    b["v"][:] = 0.0
    material = _material()
    near = _fast_pair(b, 1, *_history(np.random.default_rng(1), b, 0.2), material)
    far = _fast_pair(b, 1, *_history(np.random.default_rng(1), b, 0.7), material)
    fresh = _fast_pair(b, 0, np.zeros((MP, forces.GEOMETRY)), np.zeros((MP, 3)), material)
    assert np.array_equal(far[2], fresh[2]) and np.all(fresh[2][0] == 0.0)
    assert np.linalg.norm(near[2][0]) > 1e-7


def _general_wall(b, row, omega_drum, old_count, old_geometry, old_spring, material):
    x, r = b["x"][0], b["radius"][0]
    centre, c0, c1, c2 = wallkernels.wall_phi(row, x[0], x[1], x[2])
    geometry = old_geometry.copy()
    spring = old_spring.copy()
    out = np.zeros((3, 3))
    c_delta = np.zeros(MP)
    c_normal, c_point, c_force, c_torque = (np.zeros((MP, 3)) for _ in range(4))
    count = wallkernels._sphere_contact(centre, c0, c1, c2, r, x, material[forces.E_STAR], c_delta, c_normal, c_point,
                                        c_force, c_torque)
    if count == 0:
        return 0, geometry, spring, out[0], out[1]
    w_axis = np.array([0.0, 0.0, omega_drum if wallkernels.wall_turns(row) else 0.0])
    forces.respond(count, (c_delta, c_normal, c_point, c_force, c_torque), (x, b["v"][0], b["omega"][0], r),
                   (x, b["v"][0], w_axis, np.inf), True, b["q"][0], (old_count, geometry, spring),
                   (np.zeros((MP, 3)), np.zeros((MP, 3)), np.zeros(MP, bool)),
                   (0.5 * r, r, b["mass"][0], b["inertia"][0].min()), material, DT, out)
    return count, geometry, spring, out[0], out[1]


def _fast_wall(b, rows, w, omega_drum, old_count, old_geometry, old_spring, material):
    count = np.zeros((1, len(rows)), dtype=np.int64)
    count[0, w] = old_count
    geometry = np.zeros((1, len(rows), MP, forces.GEOMETRY))
    spring = np.zeros((1, len(rows), MP, 3))
    geometry[0, w], spring[0, w] = old_geometry, old_spring
    caches = (np.zeros((1, len(rows), slots.POSE)), np.zeros((1, len(rows), narrowphase.CACHE_NODES), np.int16),
              np.zeros((1, len(rows)), np.int64))
    f = spheres.sphere_wall(0, w, *_kernel_bundles(b, material, rows, omega_drum),
                            WallContacts(count, geometry, spring, *caches))
    return int(count[0, w]), geometry[0, w], spring[0, w], np.array(f[0]), np.array(f[1])


@pytest.mark.parametrize("history", [False, True])
@pytest.mark.parametrize("seed", range(8))
def test_sphere_wall_is_the_general_law_bit_for_bit(seed, history):
    """The drum's cylinder, its turning end plates and a static plane."""
    rng = np.random.default_rng(100 + seed)
    walls = Walls.drum(0.05, 0.03).with_plane([0.0, -0.02, 0.0], [0.0, 1.0, 0.0], -4)
    rows = walls.rows
    b = _bodies(rng, count=1)
    r = b["radius"][0]
    omega_drum = 3.14
    for w in range(len(rows)):
        # place the sphere just inside wall w, overlapping it by up to 2 % of its radius
        depth = rng.uniform(-0.002, 0.02) * r
        if int(rows[w, 0]) == wallkernels.CYLINDER:
            angle = rng.uniform(0.0, 2.0 * np.pi)
            rho = rows[w, 7] - r + depth
            b["x"][0] = [rho * np.cos(angle), rho * np.sin(angle), rng.uniform(-0.01, 0.01)]
        else:
            normal = rows[w, 4:7]
            b["x"][0] = rows[w, 1:4] + (r - depth) * normal + rng.uniform(-0.01, 0.01, 3) * (1.0 - np.abs(normal))
        old_count, geometry, spring = 0, np.zeros((MP, forces.GEOMETRY)), np.zeros((MP, 3))
        if history:
            _, geometry, _, _, _ = _fast_wall(b, rows, w, omega_drum, 0, geometry, spring, _material())
            geometry = geometry.copy()
            geometry[0, slots.ANCHOR:slots.ANCHOR + 3] += 0.1 * r * rng.normal(size=3)
            spring[0] = rng.normal(0.0, 2e-6, 3)
            old_count = 1
        material = _material(rolling=[0.0, 0.002][seed % 2])
        general = _general_wall(b, rows[w], omega_drum, old_count, geometry, spring, material)
        fast = _fast_wall(b, rows, w, omega_drum, old_count, geometry, spring, material)
        assert fast[0] == general[0], w
        if general[0] == 0:
            assert np.all(fast[3] == 0.0) and np.all(fast[4] == 0.0)
            continue
        assert np.array_equal(fast[1][0, :slots.HOLDER], general[1][0, :slots.HOLDER]), w
        for f, g in zip(fast[2:], general[2:]):
            assert np.array_equal(f, g), w
