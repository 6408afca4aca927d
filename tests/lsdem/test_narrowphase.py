"""Node-to-level-set contacts (lsdem.kernels.narrowphase, lsdem.kernels.walls) against the
pure-Python fitted law of tests/naive.py, the law's physics (the gradient of a potential,
the true overlap of spheres, orientation independence), concave pairs with several
contacts, and the normal mismatch between the two choices of node holder.

The nodes the kernel recorded (phi below the band) are read back from its scratch arrays
(filled in node order, the first m slots) and compared with the naive search node by node;
the contacts (overlap, normal, point, elastic force and torque per patch) are compared with
``naive.fitted_contacts`` (whose derivatives are central differences) to ~1e-6.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import naive
from lsdem.kernels import levelset as ls_kernel
from lsdem.kernels import contacts as contact_kernels, narrowphase, quaternion
from lsdem.kernels import step as step_kernels, walls as wall_kernels
from lsdem.kernels.bundles import Grid, NodeCache, NodeSet, Work
from lsdem.kernels.contacts import ANCHOR
from lsdem.simulation import MaterialLaw, Simulation
from lsdem.state import Particles, State
from lsdem.templates import TemplateTable
from shtools import io as shio
from shtools import shape as S
from shtools import template as T

REPO_ROOT = Path(__file__).resolve().parents[2]
R = 2e-3
CAPACITY = 512
E_STAR = 1e7 / (2 * (1 - 0.3 ** 2))
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
SH_FILE = "cases/shapes/degree/N05_S0.85.anm"
MP = narrowphase.MAX_PATCHES


def _lumpy():
    """A small convex-ish SH body: A00 for R = 2 mm and a few degree-2/3 terms."""
    c = np.zeros((4, 4), complex)
    c[0, 0] = np.sqrt(4 * np.pi) * R
    c[2, 0] = 0.25 * R
    c[2, 2] = 0.15 * R * (1 + 0.5j)
    c[3, 1] = 0.1 * R * (0.3 - 1j)
    c[3, 3] = 0.08 * R
    return S.SHShape(c, "lumpy")


def _peanut(a=1.5e-3, b=0.7):
    """r = a (1 + b P2(cos theta)): a two-lobed body with a concave waist (b > 0.29)."""
    c = np.zeros((3, 3), complex)
    c[0, 0] = np.sqrt(4 * np.pi) * a
    c[2, 0] = np.sqrt(4 * np.pi / 5) * b * a
    return S.SHShape(c, "peanut")


@pytest.fixture(scope="module")
def table():
    """Templates: 0 the N = 5 file particle, 1 the lumpy SH body, 2 a peanut (long axis = body x),
    3 a level-set sphere (Ellipsoid path) of radius 1.5 mm, 4 the exact sphere of 1.5 mm."""
    templates = [
        T.build_template(shio.read_anm(REPO_ROOT / SH_FILE), node_count=600),
        T.build_template(_lumpy(), node_count=500),
        T.build_template(_peanut(), node_count=800),
        T.build_template(S.Ellipsoid(1.5e-3, 1.5e-3, 1.5e-3), node_count=800),
        T.build_template(S.sphere(1.5e-3)),
    ]
    return templates, TemplateTable.from_templates(templates)


def r_star_of(tab, tn, tg):
    return tab.radius[tn] * tab.radius[tg] / (tab.radius[tn] + tab.radius[tg])


def _scratch():
    return (np.full(CAPACITY, -1, np.int64), np.zeros(CAPACITY), np.zeros((CAPACITY, 6)), np.zeros((CAPACITY, 3)),
            np.zeros(CAPACITY, np.int64), np.zeros(CAPACITY, np.int64), np.zeros(CAPACITY, np.int64),
            np.zeros(MP, np.int64), np.zeros(narrowphase.fit_scratch(CAPACITY)), np.zeros(MP), np.zeros((MP, 3)),
            np.zeros((MP, 3)), np.zeros((MP, 3)), np.zeros((MP, 3)))


def _grid(tab, tg):
    """bundles.Grid of template tg as the grid holder."""
    return Grid(tab.is_sphere[tg], tab.radius[tg], tab.lipschitz[tg], tab.grid_values, tab.grid_offset[tg],
                *(int(d) for d in tab.grid_dims[tg]), tab.grid_origin[tg], tab.grid_spacing[tg],
                tab.bounding_radius[tg])


def _node_set(tab, tn):
    """bundles.NodeSet of template tn's nodes and direction bins."""
    return NodeSet(tab.nodes, tab.node_normals, tab.bins[tn], tab.bins[tn + 1], tab.bin_axis, tab.bin_angle,
                   tab.bin_nodes, tab.bin_centre, tab.bin_radius, tab.link[tn])


def _unpack(count, overflow, scratch, source):
    """source: the table's node_source (the table groups nodes by direction bin; the naive
    twins number them as their template does)."""
    s_index, s_depth, s_grad, s_point, _, s_label, _, _, _, delta, normal, point, force, torque = scratch
    m = int(np.sum(s_index >= 0))
    return dict(count=count, overflow=overflow, nodes=source[s_index[:m]], depth=s_depth[:m].copy(),
                grad=s_grad[:m, :3].copy(), direction=s_grad[:m, 3:].copy(), point=s_point[:m].copy(),
                label=s_label[:m].copy(),
                delta=delta[:count].copy(), contact_normal=normal[:count].copy(), contact_point=point[:count].copy(),
                force=force[:count].copy(), torque=torque[:count].copy())


def kernel_pair(tab, tn, tg, x_n, q_n, x_g, q_g, e_star=E_STAR, r_star=None):
    """Run levelset_pair for node holder template tn and grid holder template tg.

    Returns dict: count, overflow, nodes (indices within tn of penetrating nodes), depth, grad,
    point, label (per penetrating node) and per contact delta, contact_normal, contact_point,
    force, torque (about x_n)."""
    r_star = r_star_of(tab, tn, tg) if r_star is None else r_star
    scratch = _scratch()
    count, overflow = narrowphase.levelset_pair(
        tab.nodes, tab.node_normals, (tab.node_offset[tn], tab.node_offset[tn + 1]), tab.link[tn],
        np.asarray(x_n, float), np.asarray(q_n, float), e_star, r_star, _grid(tab, tg), np.asarray(x_g, float),
        np.asarray(q_g, float), Work(*scratch))
    return _unpack(count, overflow, scratch, tab.node_source)


def kernel_wall(tab, tn, wall, x, q, e_star=E_STAR):
    scratch = _scratch()
    count, overflow = wall_kernels.wall_contacts(
        np.asarray(wall, float), tab.is_sphere[tn], tab.radius[tn], tab.bounding_radius[tn], np.asarray(x, float),
        np.asarray(q, float), tab.nodes, tab.node_normals, (tab.node_offset[tn], tab.node_offset[tn + 1]),
        tab.link[tn], e_star, Work(*scratch))
    return _unpack(count, overflow, scratch, tab.node_source)


def level_set(templates, tg, x_g, q_g):
    """The naive level set of grid holder tg (an exact sphere's analytic one)."""
    t = templates[tg]
    if t.is_sphere:
        return naive.sphere_phi(x_g, t.equivalent_radius)
    return naive.grid_phi(t.grid.values, t.grid.origin, t.grid.spacing, x_g, q_g)


def pair_band(templates, tab, tn, tg, r_star):
    t = templates[tg]
    return naive.fit_band(tab.link[tn], r_star, math.inf if t.is_sphere else 1.5 * t.grid.spacing)


def naive_pair(templates, tab, tn, tg, x_n, q_n, x_g, q_g, e_star=E_STAR, r_star=None):
    """The same search and law in plain Python."""
    r_star = r_star_of(tab, tn, tg) if r_star is None else r_star
    t, g = templates[tn], templates[tg]
    band = pair_band(templates, tab, tn, tg, r_star)
    value = None if g.is_sphere else naive.grid_phi(g.grid.values, g.grid.origin, g.grid.spacing, x_g, q_g,
                                                    interpolate=naive.tricubic)
    hits = naive.banded_nodes(t.nodes, x_n, q_n, level_set(templates, tg, x_g, q_g), band, normals=t.node_normals,
                              value=value)
    return dict(nodes=np.array([h[0] for h in hits], dtype=np.int64), depth=np.array([h[1] for h in hits]),
                grad=np.array([h[2] for h in hits]).reshape(-1, 3),
                direction=np.array([h[3] for h in hits]).reshape(-1, 3),
                point=np.array([h[4] for h in hits]).reshape(-1, 3), hits=hits, band=band,
                contacts=naive.fitted_contacts(hits, t.nodes, tab.link[tn], x_n, e_star, r_star, band))


def random_overlap(rng, tab, tn, tg, target, q_n=None, q_g=None, direction=None):
    """A pose where the node holder tn penetrates the grid holder tg with an equivalent overlap
    of about ``target`` (m): random orientations and approach direction, then bisection on the
    centre distance."""
    q_n = Rotation.random(random_state=rng.integers(2**31)).as_quat(scalar_first=True) if q_n is None else q_n
    q_g = Rotation.random(random_state=rng.integers(2**31)).as_quat(scalar_first=True) if q_g is None else q_g
    if direction is None:
        direction = rng.normal(size=3)
    direction = direction / np.linalg.norm(direction)
    x_g = rng.uniform(-1e-3, 1e-3, 3)  # off the origin, so frames and offsets matter
    near, far = 0.0, tab.bounding_radius[tn] + tab.bounding_radius[tg]
    for _ in range(60):
        mid = 0.5 * (near + far)
        got = kernel_pair(tab, tn, tg, x_g + mid * direction, q_n, x_g, q_g)
        depth = got["delta"].max() if got["count"] else 0.0
        if depth > target:
            near = mid
        else:
            far = mid
    # the overlap jumps where a node crosses a grid cell face (the trilinear gradient does), and
    # bisection homes in on such a jump: back off by a random 0.1-0.3 um to a generic pose
    return x_g + (near + rng.uniform(1e-7, 3e-7)) * direction, q_n, x_g, q_g


def assert_contacts_match(got, contacts):
    """Kernel contacts against naive.fitted_contacts. Contacts are matched by their overlap
    (patches without overlap write no contact, so contact and patch numbers differ). The overlap
    and point agree to round-off; force and torque to 1e-5 of |F| (the naive derivatives are
    central differences of 1e-12 m)."""
    assert got["count"] == len(contacts)
    for want in contacts:
        matches = [c for c in range(got["count"])
                   if got["delta"][c] == pytest.approx(want["delta"], rel=1e-9, abs=1e-15)]
        assert len(matches) == 1, "a naive contact has no kernel contact with the same overlap"
        c = matches[0]
        scale = np.linalg.norm(want["force"])
        assert got["force"][c] == pytest.approx(want["force"], abs=1e-5 * scale)
        assert got["torque"][c] == pytest.approx(want["torque"], abs=1e-5 * scale * R)
        assert got["contact_normal"][c] == pytest.approx(want["normal"], abs=1e-6)
        assert got["contact_point"][c] == pytest.approx(want["point"], abs=1e-6 * R)  # along the normal


# ---------------------------------------------------------------------------------------------
# the trilinear sampling kernel
# ---------------------------------------------------------------------------------------------

def test_sample_matches_numpy_interpolation_and_naive(table, rng):
    templates, tab = table
    grid = templates[1].grid
    points = grid.origin + rng.uniform(0, 1, (300, 3)) * (np.array(grid.shape) - 1) * grid.spacing
    phi, grad = grid.interpolate(points)
    for p, f, g in zip(points, phi, grad):
        ok, f_k, g_k = ls_kernel.sample(tab.grid_values, tab.grid_offset[1], *(int(d) for d in tab.grid_dims[1]),
                                         *tab.grid_origin[1], tab.grid_spacing[1], *p)
        f_n, g_n = naive.trilinear(grid.values, grid.origin, grid.spacing, p)
        assert ok
        assert f_k == pytest.approx(f, abs=1e-15) and f_k == pytest.approx(f_n, abs=1e-15)
        assert g_k == pytest.approx(g, abs=1e-11) and g_k == pytest.approx(g_n, abs=1e-11)
    outside = grid.origin - grid.spacing * 0.01
    assert not ls_kernel.sample(tab.grid_values, tab.grid_offset[1], *(int(d) for d in tab.grid_dims[1]),
                                *tab.grid_origin[1], tab.grid_spacing[1], *outside)[0]


def test_direction_bins_skip_only_nodes_that_cannot_touch(table, rng):
    """The binned pair kernel (what the solver runs) gives bit for bit the contacts of
    the kernel that tests every node, over random poses from touching to just apart."""
    from lsdem.templates import direction_bins

    templates, tab = table
    differing = contacts = 0
    for tn, tg in ((0, 1), (1, 2), (2, 0), (1, 4), (3, 1)):
        node_range = (tab.node_offset[tn], tab.node_offset[tn + 1])
        grid = _grid(tab, tg)
        reach = tab.bounding_radius[tn] + tab.bounding_radius[tg]
        for _ in range(60):
            q_n, q_g = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
            direction = rng.normal(size=3)
            x_n = direction / np.linalg.norm(direction) * rng.uniform(0.3, 1.0) * reach
            outputs = []
            for binned in (False, True):
                scratch = _scratch()
                out = scratch[9:]
                if binned:
                    result = narrowphase.levelset_pair_binned(_node_set(tab, tn), x_n, q_n, 1e7, 1e-3, grid,
                                                              np.zeros(3), q_g, Work(*scratch))
                else:
                    result = narrowphase.levelset_pair(tab.nodes, tab.node_normals, node_range, tab.link[tn], x_n, q_n,
                                                       1e7, 1e-3, grid, np.zeros(3), q_g, Work(*scratch))
                outputs.append((result, [a[:result[0]].copy() for a in out]))
            (r0, o0), (r1, o1) = outputs
            contacts += r0[0] > 0
            differing += r0 != r1 or any(not np.array_equal(a, b) for a, b in zip(o0, o1))
    assert differing == 0
    assert contacts > 50  # the poses did touch
    # every node is in exactly one bin, within its bin's angle of the axis
    order, axis, angle, counts = direction_bins(templates[0].nodes)
    assert sorted(order) == list(range(len(templates[0].nodes))) and counts.sum() == len(order)
    grouped = templates[0].nodes[order]
    start = 0
    for b, n in enumerate(counts):
        d = grouped[start:start + n] / np.linalg.norm(grouped[start:start + n], axis=1, keepdims=True)
        assert np.all(np.arccos(np.clip(d @ axis[b], -1, 1)) <= angle[b, 0])
        start += n


def _cached_pair(tab, tn, tg, x_n, q_n, q_g, cache, margin):
    scratch = _scratch()
    result = narrowphase.levelset_pair_cached(
        _node_set(tab, tn), x_n, q_n, tab.bounding_radius[tn], margin, 1e7, 1e-3, _grid(tab, tg), np.zeros(3), q_g,
        NodeCache(*cache), Work(*scratch))
    return result, [a[:result[0]].copy() for a in scratch[9:]]


def _binned_pair(tab, tn, tg, x_n, q_n, q_g):
    scratch = _scratch()
    result = narrowphase.levelset_pair_binned(_node_set(tab, tn), x_n, q_n, 1e7, 1e-3, _grid(tab, tg), np.zeros(3),
                                              q_g, Work(*scratch))
    return result, [a[:result[0]].copy() for a in scratch[9:]]


@pytest.mark.parametrize("capacity", [narrowphase.CACHE_NODES, 3])
def test_cached_candidates_give_the_full_result_along_a_trajectory(table, rng, capacity):
    """A pair that moves a little each step (and now and then jumps) keeps a cache of the
    nodes that may penetrate; every step it gives bit for bit what testing every facing
    bin gives. With room for only 3 candidates the cache overflows and the kernel falls
    back to the direction cull, still exactly."""
    templates, tab = table
    reused = chosen = overflowed = touching = 0
    for tn, tg in ((0, 1), (1, 2), (2, 0), (1, 4), (3, 1), (2, 2)):
        margin = step_kernels.CACHE_MARGIN * tab.radius[tn]  # the solver's
        cache = (np.full(12, np.nan), np.zeros(capacity, np.int16), np.zeros(1, np.int64))
        reach = tab.bounding_radius[tn] + tab.bounding_radius[tg]
        x_n, q_n, x_g, q_g = random_overlap(rng, tab, tn, tg, 1e-4)
        x_n = x_n - x_g  # the helpers put the grid holder at the origin
        velocity = rng.normal(size=3) * 1e-2 * margin
        spin = rng.normal(size=3) * 1e-2 * margin / tab.bounding_radius[tn]
        for step in range(150):
            if step % 50 == 49:  # a jump: the cache must be chosen again
                x_n = x_n + rng.normal(size=3) * 0.3 * margin
            x_n = x_n + velocity - 2e-3 * x_n * (np.linalg.norm(x_n) > 0.9 * reach)  # stay in reach
            q_n = _turn(q_n, spin / np.linalg.norm(spin), np.linalg.norm(spin))
            before = cache[0].copy()
            got = _cached_pair(tab, tn, tg, x_n, q_n, q_g, cache, margin)
            want = _binned_pair(tab, tn, tg, x_n, q_n, q_g)
            assert got[0] == want[0] and all(np.array_equal(a, b) for a, b in zip(got[1], want[1])), (tn, tg, step)
            touching += want[0][0] > 0
            if np.array_equal(before, cache[0]):
                reused += 1
            else:
                chosen += 1
            overflowed += cache[2][0] < 0
    print(f"\ncache: reused {reused}, chosen {chosen}, overflowed {overflowed}, touching {touching}")
    assert touching > 300 and reused > 3 * chosen and chosen >= 18  # it was used, and renewed at the jumps
    if capacity == 3:
        assert overflowed > 100
    else:  # overlaps of 0.1 mm keep at most ~45 candidates
        assert overflowed == 0


def test_cached_candidates_give_the_same_trajectory_as_no_cache(table):
    """A turning drum of concave peanuts and SH bodies: the run with the pair and wall
    caches kept from step to step (and carried over when the pair list is rebuilt) and the run
    that empties them before every step end bit for bit equal."""
    from lsdem import drum, fill
    from lsdem.simulation import Walls

    templates, tab = table
    use = [templates[0], templates[2]]
    n = 30
    rng = np.random.default_rng(3)
    bound = max(t.bounding_radius for t in use)
    radius, length = 7.0 * bound, 4.5 * bound
    x = fill.lattice_fill(n, bound, radius, length, rng)
    kind = np.arange(n) % 2
    rho = 2500.0
    particles = Particles(template=kind, species=kind, mass=rho * np.array([use[k].volume for k in kind]),
                          inertia=rho * np.array([use[k].principal_moments for k in kind]),
                          radius=np.array([use[k].equivalent_radius for k in kind]),
                          bounding_radius=np.array([use[k].bounding_radius for k in kind]))

    state = State(x, np.zeros((n, 3)), fill.random_orientations(n, np.random.default_rng(4)), np.zeros((n, 3)),
                  np.zeros((n, 3)), np.zeros((n, 3)))
    law = MaterialLaw(1e7, 0.3, 0.3, 0.002, 0.3, 0.3)
    settling = Simulation(use, particles, state, law, Walls.drum(radius, length), gravity=(0.0, -9.81, 0.0), dt=2e-5)
    settling.advance(8000)  # a heap at the bottom
    start = (State(*(getattr(state, name).copy() for name in
                     ("position", "velocity", "quaternion", "angular_momentum", "force", "torque"))),
             {k: v.copy() for k, v in settling.contact_arrays().items()})

    def run(empty_each_step):
        sim = Simulation(use, particles, State(*(a.copy() for a in (
            start[0].position, start[0].velocity, start[0].quaternion, start[0].angular_momentum, start[0].force,
            start[0].torque))), law, Walls.drum(radius, length), gravity=(0.0, -9.81, 0.0), dt=2e-5,
            omega_drum=drum.omega_from_rpm(60.0), initialize=False)
        sim.restore_contacts(start[1])
        for _ in range(300):
            if empty_each_step:
                store = sim.contact_store
                store.pair_cache = contact_kernels.empty_bin_cache(len(store.pairs))
                store.wall_cache = contact_kernels.empty_wall_cache(n, len(sim.walls.rows))
            sim.advance(1)
        return sim

    kept, emptied = run(False), run(True)
    assert kept.rebuilds > 0  # the carried caches are tested too
    for name in ("position", "velocity", "quaternion", "angular_momentum", "force", "torque"):
        assert np.array_equal(getattr(kept.state, name), getattr(emptied.state, name)), name
    contacts = kept.contacts()
    print(f"\n{np.count_nonzero(contacts['j'] >= 0)} particle contacts, {np.count_nonzero(contacts['j'] < 0)} at walls")
    assert np.count_nonzero(contacts["j"] >= 0) >= 20  # particles touching particles, not only the walls


@pytest.mark.parametrize("kind", ["plane", "cylinder"])
def test_cached_wall_candidates_give_the_full_result_along_a_trajectory(table, rng, kind):
    """A body swinging in and out of contact with a wall, turning, keeps a cache of the
    nodes that may touch it; every step gives bit for bit ``wall_contacts``."""
    templates, tab = table
    reused = chosen = touching = 0
    for tn in (0, 1, 2, 3):
        margin = step_kernels.CACHE_MARGIN * tab.radius[tn]  # the solver's
        bound = tab.bounding_radius[tn]
        cache = (np.full(12, np.nan), np.zeros(narrowphase.CACHE_NODES, np.int16), np.zeros(1, np.int64))
        q = Rotation.random(random_state=rng.integers(2**31)).as_quat(scalar_first=True)
        if kind == "plane":
            normal = rng.normal(size=3)
            normal /= np.linalg.norm(normal)
            wall = np.concatenate([[2.0], np.zeros(3), normal, [0.0]])
            toward = -normal
            base = np.zeros(3)
        else:
            drum = 0.02
            wall = np.array([0.0, 0, 0, 0, 0, 0, 0, drum])
            toward = np.array([1.0, 0.0, 0.0])
            base = np.array([drum, 0.0, 1e-3])
        # the body's reach towards the wall; it starts 1.5 margins short of touching and
        # swings in to a 1.5-margin overlap and back out, turning
        extent = np.max(Rotation.from_quat(q, scalar_first=True).apply(np.array(templates[tn].nodes)) @ toward)
        x = base - (extent + 1.5 * margin) * toward
        spin = rng.normal(size=3)
        spin /= np.linalg.norm(spin)
        for step in range(150):
            x = x + 0.1 * margin * np.sin(step / 15.0) * toward
            q = _turn(q, spin, 0.02 * margin / bound)
            before = cache[0].copy()
            scratch = _scratch()
            got = wall_kernels.wall_contacts_cached(
                wall, tab.is_sphere[tn], tab.radius[tn], bound, x, q, _node_set(tab, tn), E_STAR, margin,
                NodeCache(*cache), Work(*scratch))
            got_out = [a[:got[0]].copy() for a in scratch[9:]]
            scratch = _scratch()
            want = wall_kernels.wall_contacts(
                wall, tab.is_sphere[tn], tab.radius[tn], bound, x, q, tab.nodes, tab.node_normals,
                (tab.node_offset[tn], tab.node_offset[tn + 1]), tab.link[tn], E_STAR, Work(*scratch))
            want_out = [a[:want[0]].copy() for a in scratch[9:]]
            assert got == want and all(np.array_equal(a, b) for a, b in zip(got_out, want_out)), (tn, step)
            touching += want[0] > 0
            reused += np.array_equal(before, cache[0])
            chosen += not np.array_equal(before, cache[0])
    print(f"\n{kind}: reused {reused}, chosen {chosen}, touching {touching}")
    assert 100 < touching < 500 and reused > 3 * chosen and chosen >= 12  # in and out of contact


def test_lipschitz_bound_holds_for_the_interpolated_level_set(table, rng):
    """|phi(a) - phi(b)| <= L |a - b| for the kernel's trilinear phi over random pairs of
    nearby points, and L is close to 1 for signed-distance grids (at most sqrt(3))."""
    from lsdem.templates import lipschitz_bound

    templates, tab = table
    for t in (0, 1, 2, 3):
        grid = templates[t].grid
        L = lipschitz_bound(grid.values, grid.spacing)
        assert L == tab.lipschitz[t]
        assert 1.0 <= L <= np.sqrt(3.0) + 1e-9
        extent = (np.array(grid.shape) - 1) * grid.spacing
        worst = 0.0
        for _ in range(3000):
            a = grid.origin + rng.uniform(0.05, 0.95, 3) * extent
            b = a + rng.normal(size=3) * grid.spacing * rng.choice([0.1, 1.0, 4.0])
            args = (tab.grid_values, tab.grid_offset[t], *(int(d) for d in tab.grid_dims[t]), *tab.grid_origin[t],
                    tab.grid_spacing[t])
            ok_a, fa = ls_kernel.sample_phi(*args, *a)
            ok_b, fb = ls_kernel.sample_phi(*args, *b)
            if ok_a and ok_b:
                worst = max(worst, abs(fa - fb) / np.linalg.norm(a - b))
        print(f"template {t}: L = {L:.4f}, largest measured slope {worst:.4f}")
        assert worst <= L * (1 + 1e-9)
        assert worst > 0.9  # the bound is not vacuous: the slope of a distance field is ~1
    assert tab.lipschitz[4] == 1.0  # the exact sphere's analytic level set


def test_bin_centres_and_radii_cover_their_nodes(table):
    _, tab = table
    for b in range(len(tab.bin_radius)):
        members = tab.nodes[tab.bin_nodes[b]:tab.bin_nodes[b + 1]]
        assert np.all(np.linalg.norm(members - tab.bin_centre[b], axis=1) <= tab.bin_radius[b])


# ---------------------------------------------------------------------------------------------
# levelset_pair and wall_contacts against the naive fitted law
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("tn, tg", [(0, 1), (1, 0), (2, 1), (3, 2), (1, 4)])
def test_levelset_pair_matches_naive_fitted_law(table, rng, tn, tg):
    templates, tab = table
    compared = 0
    for target in (2e-5, 8e-5, 2e-4, 5e-4):
        for _ in range(3):
            x_n, q_n, x_g, q_g = random_overlap(rng, tab, tn, tg, target)
            got = kernel_pair(tab, tn, tg, x_n, q_n, x_g, q_g)
            want = naive_pair(templates, tab, tn, tg, x_n, q_n, x_g, q_g)
            assert got["overflow"] == 0 and got["count"] >= 1
            # the same nodes below the band (up to nodes within round-off of its edge)
            mine, theirs = set(got["nodes"].tolist()), set(want["nodes"].tolist())
            phi = level_set(templates, tg, x_g, q_g)
            rn = naive.quaternion_matrix(q_n)
            for k in mine ^ theirs:
                value, _ = phi(x_n + rn @ templates[tn].nodes[k])
                assert value is not None and abs(value - want["band"]) < 1e-15, \
                    f"node {k} found by only one search (phi={value})"
            common = sorted(mine & theirs)
            ik = [got["nodes"].tolist().index(k) for k in common]
            iw = [want["nodes"].tolist().index(k) for k in common]
            assert got["depth"][ik] == pytest.approx(want["depth"][iw], abs=1e-12 * R)
            assert got["grad"][ik] == pytest.approx(want["grad"][iw], abs=1e-11)
            assert got["direction"][ik] == pytest.approx(want["direction"][iw], abs=1e-12)
            assert got["point"][ik] == pytest.approx(want["point"][iw], abs=1e-15)
            if mine == theirs:
                assert_contacts_match(got, want["contacts"])
                compared += 1
    assert compared >= 11


@pytest.mark.parametrize("kind", ["plane", "cylinder"])
def test_wall_contacts_match_naive_fitted_law(table, rng, kind):
    """A level-set body (lumpy SH, LS sphere) against a static plane and the drum cylinder:
    R* is the particle's radius (a wall is flat)."""
    templates, tab = table
    for tn in (1, 3):
        t = templates[tn]
        for target in (1e-5, 5e-5, 2e-4):
            q = Rotation.random(random_state=rng.integers(2**31)).as_quat(scalar_first=True)
            if kind == "plane":
                normal = rng.normal(size=3)
                normal /= np.linalg.norm(normal)
                origin = rng.uniform(-1e-3, 1e-3, 3)
                wall = np.concatenate([[2.0], origin, normal, [0.0]])
                phi = naive.plane_phi(origin, normal)
                place = lambda h: origin + h * normal  # noqa: E731
            else:
                drum = 0.02
                wall = np.array([0.0, 0, 0, 0, 0, 0, 0, drum])
                phi = naive.cylinder_phi(drum)
                angle = rng.uniform(0, 2 * np.pi)
                outward = np.array([np.cos(angle), np.sin(angle), 0.0])
                place = lambda h: (drum - h) * outward + [0, 0, 1e-3]  # noqa: E731
            near, far = 0.0, t.bounding_radius
            for _ in range(60):  # bisection on the centre's distance from the wall
                mid = 0.5 * (near + far)
                got = kernel_wall(tab, tn, wall, place(mid), q)
                if (got["delta"].max() if got["count"] else 0.0) > target:
                    near = mid
                else:
                    far = mid
            x = place(near)
            got = kernel_wall(tab, tn, wall, x, q)
            band = naive.fit_band(tab.link[tn], t.equivalent_radius)
            hits = naive.banded_nodes(t.nodes, x, q, phi, band)
            assert sorted(got["nodes"].tolist()) == [h[0] for h in hits]
            contacts = naive.fitted_contacts(hits, t.nodes, tab.link[tn], x, E_STAR, t.equivalent_radius, band)
            assert_contacts_match(got, contacts)


def test_exact_sphere_at_a_wall_is_the_hertz_point_contact(table):
    _, tab = table
    wall = np.array([2.0, 0, 0, 0, 0, 1, 0, 0])
    got = kernel_wall(tab, 4, wall, [1e-3, 1.5e-3 - 3e-5, 0.0], IDENTITY)
    assert got["count"] == 1 and got["delta"][0] == pytest.approx(3e-5, rel=1e-10)
    f = 4.0 / 3.0 * E_STAR * math.sqrt(1.5e-3) * 3e-5 ** 1.5
    assert got["force"][0] == pytest.approx([0.0, f, 0.0], rel=1e-12, abs=1e-12 * f)
    assert got["torque"][0] == pytest.approx(np.zeros(3), abs=1e-12 * f * R)
    assert got["contact_point"][0] == pytest.approx([1e-3, -1.5e-5, 0.0], abs=1e-15)


def test_separated_pair_has_no_contact(table, rng):
    templates, tab = table
    for _ in range(5):
        d = rng.normal(size=3)
        d *= (tab.bounding_radius[0] + tab.bounding_radius[1]) * 1.001 / np.linalg.norm(d)
        q = Rotation.random(2, random_state=rng.integers(2**31)).as_quat(scalar_first=True)
        got = kernel_pair(tab, 0, 1, d, q[0], np.zeros(3), q[1])
        assert got["count"] == 0 and len(got["nodes"]) == 0


def test_exact_sphere_grid_holder_is_analytic(table, rng):
    """A sphere grid holder uses phi = |x - c| - R exactly: depths and (unit) gradients of every
    node below the band."""
    templates, tab = table
    x_n, q_n, x_g, q_g = random_overlap(rng, tab, 1, 4, 1e-4)
    got = kernel_pair(tab, 1, 4, x_n, q_n, x_g, q_g)
    world = x_n + templates[1].nodes @ naive.quaternion_matrix(q_n).T
    r = np.linalg.norm(world - x_g, axis=1)
    band = naive.fit_band(tab.link[1], r_star_of(tab, 1, 4))
    inside = np.nonzero(r - 1.5e-3 < band)[0]
    assert sorted(got["nodes"].tolist()) == inside.tolist()
    assert got["depth"] == pytest.approx(r[got["nodes"]] - 1.5e-3, abs=1e-18)
    expected = (world[got["nodes"]] - x_g) / r[got["nodes"], None]
    assert got["grad"] == pytest.approx(expected, abs=1e-14)


# ---------------------------------------------------------------------------------------------
# the fitted law: a conservative force, the true overlap of spheres
# ---------------------------------------------------------------------------------------------

def _turn(q, axis, angle):
    """q turned by ``angle`` about the world ``axis`` (a rotation about the body's centre)."""
    return (Rotation.from_rotvec(angle * np.asarray(axis)) * Rotation.from_quat(q, scalar_first=True)).as_quat(
        scalar_first=True)


@pytest.mark.parametrize("tn, tg", [(0, 1), (2, 1), (3, 3), (1, 4)])
def test_force_and_torque_are_minus_the_gradient_of_the_potential(table, rng, tn, tg):
    """The elastic force on the node holder is -dU/dx_n and its torque about x_n is -dU/dtheta,
    U = sum over its contacts of 8/15 E* sqrt(R*) delta^2.5 with delta the naive fitted overlap
    (naive.fitted_contacts), by central differences: moving the node holder by h = 0.1 nm
    (turning it by h / R), far below a grid cell."""
    templates, tab = table
    r_star = r_star_of(tab, tn, tg)
    for target in (3e-5, 2e-4):
        x_n, q_n, x_g, q_g = random_overlap(rng, tab, tn, tg, target)
        got = kernel_pair(tab, tn, tg, x_n, q_n, x_g, q_g)
        force, torque = got["force"].sum(axis=0), got["torque"].sum(axis=0)

        def energy(x, q):
            contacts = naive_pair(templates, tab, tn, tg, x, q, x_g, q_g)["contacts"]
            return sum(8.0 / 15.0 * E_STAR * math.sqrt(r_star) * c["delta"] ** 2.5 for c in contacts)

        h = 1e-10
        grad_x = np.array([(energy(x_n + h * e, q_n) - energy(x_n - h * e, q_n)) / (2 * h) for e in np.eye(3)])
        a = h / R
        grad_t = np.array([(energy(x_n, _turn(q_n, e, a)) - energy(x_n, _turn(q_n, e, -a))) / (2 * a)
                           for e in np.eye(3)])
        size = np.linalg.norm(force)
        print(f"\n{tn} on {tg} at {target * 1e6:.0f} um: |F + dU/dx| / |F| = {np.linalg.norm(force + grad_x) / size:.1e}, "
              f"|T + dU/dtheta| / (|F| R) = {np.linalg.norm(torque + grad_t) / (size * R):.1e}")
        assert -grad_x == pytest.approx(force, abs=1e-6 * size)
        assert -grad_t == pytest.approx(torque, abs=1e-6 * size * R)


def test_area_shares_sum_to_the_surface_area(table):
    templates, _ = table
    for t in templates[:4]:
        assert t.node_areas.sum() == pytest.approx(t.surface_area, rel=1e-12)
        assert np.all(t.node_areas > 0)


def _grid_bias(template, rng, count=4000):
    """Mean trilinear phi on the exact surface of a level-set sphere: the convex distance
    function interpolated between grid points lies above it (m)."""
    u = rng.normal(size=(count, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    phi, _ = template.grid.interpolate(u * template.equivalent_radius)
    return float(np.mean(phi))


def test_interpolation_bias_is_the_mean_trilinear_error_on_a_sphere(table, rng):
    """levelset.interpolation_bias (h^2 / 12 lap(phi)) at points of a level-set sphere's true
    surface averages to the grid's measured mean phi there (~1.5 um at 30 cells per diameter),
    within 10 %, and matches naive.interpolation_bias point by point."""
    templates, tab = table
    t = templates[3]
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    points = u * t.equivalent_radius
    got = np.array([ls_kernel.interpolation_bias(tab.grid_values, tab.grid_offset[3],
                                                 *(int(d) for d in tab.grid_dims[3]), *tab.grid_origin[3],
                                                 tab.grid_spacing[3], *p) for p in points])
    want = np.array([naive.interpolation_bias(t.grid.values, t.grid.origin, t.grid.spacing, p) for p in points[:50]])
    np.testing.assert_allclose(got[:50], want, rtol=1e-12, atol=1e-18)
    measured = _grid_bias(t, rng)
    print(f"\nLS sphere grid: mean trilinear phi on the surface {measured * 1e6:.3f} um, mean estimate "
          f"{got.mean() * 1e6:.3f} um (h^2 / (6 R) = {t.grid.spacing ** 2 / (6 * 1.5e-3) * 1e6:.3f} um)")
    assert got.mean() == pytest.approx(measured, rel=0.1)


@pytest.mark.parametrize("overlap", [3e-6, 3e-5, 1.04e-4, 3e-4], ids=["3um", "30um", "104um", "300um"])
@pytest.mark.parametrize("tg", [4, 3], ids=["exact-grid", "level-set-grid"])
def test_level_set_sphere_overlap_is_the_true_overlap(table, rng, tg, overlap):
    """800-node level-set sphere nodes against the exact sphere and against the level-set
    sphere's own grid (30 cells per diameter), 40 random poses: the fitted overlap is the
    spheres' true overlap (3 mm - centre distance) within 1 um at every overlap from 3 to
    300 um (a node sits up to (h / sqrt(3))^2 / (2 R*) = 13 um above the contact axis here,
    which the deepest node of the paper's law misses) and the force is Hertz's within 1.5 % of
    it and within 1 deg of the line of centres."""
    templates, tab = table
    r_star = 0.75e-3
    errors, ratio, angle = [], [], []
    for _ in range(40):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        q = Rotation.random(2, random_state=rng.integers(2**31)).as_quat(scalar_first=True)
        x_g = rng.uniform(-1e-3, 1e-3, 3)
        got = kernel_pair(tab, 3, tg, x_g + (3e-3 - overlap) * d, q[0], x_g, q[1], r_star=r_star)
        assert got["count"] == 1
        errors.append(got["delta"][0] - overlap)
        f = got["force"][0]
        ratio.append(np.linalg.norm(f) / (4.0 / 3.0 * E_STAR * math.sqrt(r_star) * overlap ** 1.5))
        angle.append(np.degrees(np.arccos(np.clip(f @ d / np.linalg.norm(f), -1, 1))))
    errors, ratio, angle = np.array(errors), np.array(ratio), np.array(angle)
    print(f"\nLS sphere nodes on {'exact sphere' if tg == 4 else 'LS grid'} at {overlap * 1e6:.0f} um: fitted - true "
          f"{errors.min() * 1e6:+.2f}..{errors.max() * 1e6:+.2f} um, |F|/Hertz(true) {ratio.min():.4f}..{ratio.max():.4f}, "
          f"angle from the line of centres max {angle.max():.2f} deg")
    assert np.abs(errors).max() < 1e-6
    assert np.abs(ratio - 1).max() < 0.015 + 1.5 * 1e-6 / overlap
    assert angle.max() < 1.0


# ---------------------------------------------------------------------------------------------
# concave pairs: several contacts, merging
# ---------------------------------------------------------------------------------------------

def test_sphere_in_peanut_waist_touches_twice_then_merges(table):
    """A 1.5 mm sphere lowered into the waist of a peanut lying along x: first two separate
    contacts (one per lobe, mirror images), then one once the touching regions join."""
    templates, tab = table
    # |x| of the peanut's surface point nearest the sphere's centre (0, h, 0): r(alpha) =
    # a (1 + b P2(cos alpha)), alpha from the long axis x
    alpha = np.linspace(0.0, np.pi / 2, 200001)
    r = 1.5e-3 * (1 + 0.7 * 0.5 * (3 * np.cos(alpha) ** 2 - 1))
    closest = {h: (r * np.cos(alpha))[np.argmin(np.hypot(r * np.cos(alpha), r * np.sin(alpha) - h))]
               for h in np.linspace(2.53e-3, 2.40e-3, 14)}
    seen = []
    for h in np.linspace(2.53e-3, 2.40e-3, 14):
        for tn, tg, x_n, x_g in ((2, 4, np.zeros(3), [0, h, 0]),   # peanut nodes, exact sphere
                                 (3, 2, [0, h, 0], np.zeros(3))):  # LS sphere nodes, peanut grid
            got = kernel_pair(tab, tn, tg, x_n, IDENTITY, x_g, IDENTITY)
            want = naive_pair(templates, tab, tn, tg, np.asarray(x_n, float), IDENTITY, np.asarray(x_g, float),
                              IDENTITY)
            if set(got["nodes"].tolist()) == set(want["nodes"].tolist()):
                assert_contacts_match(got, want["contacts"])
            assert got["count"] == len(want["contacts"])
            seen.append((tn, got["count"]))
            if got["count"] == 2:
                (pa, pb), (na, nb) = got["contact_point"], got["contact_normal"]
                # one per lobe, near where the surfaces are closest (within half a node spacing)
                assert pa[0] * pb[0] < 0
                assert abs(abs(pa[0]) - closest[h]) < tab.link[tn] / 3
                assert abs(abs(pb[0]) - closest[h]) < tab.link[tn] / 3
                assert abs(pa[0] + pb[0]) < 0.2e-3 and abs(pa[1] - pb[1]) < 0.1e-3  # mirror images
                assert na[0] * nb[0] < 0 and abs(na[1] - nb[1]) < 0.1
    for tn in (2, 3):
        counts = [c for t, c in seen if t == tn]
        assert counts[0] == 2, counts           # shallow: two contacts
        assert counts[-1] == 1, counts          # deep: merged into one
        assert all(c in (1, 2) for c in counts)
        first_one = counts.index(1)
        assert all(c == 1 for c in counts[first_one:]), counts  # once merged, stays merged


def test_two_parallel_peanuts_make_two_contacts_in_simulation(table):
    """Two peanuts side by side (both along x, offset in y) touch lobe to lobe twice;
    Simulation.contacts() lists two rows for the pair with mirror-image normals."""
    templates, tab = table
    peanut = templates[2]
    gap = 2 * peanut.nodes[:, 1].max() - 4e-5  # lobes overlap by ~40 um
    rho = 2500.0
    n = 2
    particles = Particles(template=np.zeros(n, np.int64), species=np.arange(n), mass=np.full(n, rho * peanut.volume),
                          inertia=np.tile(rho * peanut.principal_moments, (n, 1)),
                          radius=np.full(n, peanut.equivalent_radius),
                          bounding_radius=np.full(n, peanut.bounding_radius))
    state = State(np.array([[0.0, 0.0, 0.0], [0.0, gap, 0.0]]), np.zeros((n, 3)), np.tile(IDENTITY, (n, 1)),
                  np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    sim = Simulation([peanut], particles, state, MaterialLaw(1e7, 0.3, 0.3, 0.0, 0.3, 0.3), dt=1e-6)
    c = sim.contacts()
    rows = np.nonzero((c["i"] == 0) & (c["j"] == 1))[0]
    assert len(rows) == 2
    na, nb = c["normal"][rows]
    # the midplane y = gap / 2 maps one peanut onto the other: each lobe's force on particle 0
    # is along -y (up to the normal error of level-set spheres, < 3 deg, see below)
    print(f"\nparallel peanuts: normals {na}, {nb}")
    assert na @ [0, -1, 0] > np.cos(np.radians(3.0)) and nb @ [0, -1, 0] > np.cos(np.radians(3.0))
    assert np.all(c["overlap"][rows] > 1e-5) and np.all(c["normal_force"][rows] > 0)
    anchors = sim.contact_store.pair_geometry[0, :2, ANCHOR:ANCHOR + 3]
    assert abs(anchors[0, 0] - anchors[1, 0]) > 2e-3  # distinct contact points, one per lobe
    # net force on 0 is along -y (symmetric pair) and equal and opposite on 1
    assert state.force[0, 1] < 0
    assert state.force[0] == pytest.approx(-state.force[1], abs=1e-12 * abs(state.force[0, 1]))


# ---------------------------------------------------------------------------------------------
# which body gives the nodes: normal mismatch (a measurement, with a bound)
# ---------------------------------------------------------------------------------------------

def _mismatch(tab, rng, a, b, target, poses):
    angles, depth_ratio = [], []
    for _ in range(poses):
        x_a, q_a, x_b, q_b = random_overlap(rng, tab, a, b, target)
        ab = kernel_pair(tab, a, b, x_a, q_a, x_b, q_b)   # a's nodes in b's grid: normal out of b
        ba = kernel_pair(tab, b, a, x_b, q_b, x_a, q_a)   # b's nodes in a's grid: normal out of a
        if ab["count"] == 0 or ba["count"] == 0:
            angles.append(np.nan)
            continue
        n_ab = ab["contact_normal"][np.argmax(ab["delta"])]
        n_ba = ba["contact_normal"][np.argmax(ba["delta"])]
        angles.append(np.degrees(np.arccos(np.clip(-n_ab @ n_ba, -1, 1))))
        depth_ratio.append(ba["delta"].max() / ab["delta"].max())
    return np.array(angles), np.array(depth_ratio)


# regression bounds on a measurement (no requirement of the issue): (mean, max) angle in degrees.
# N = 5 particle 600 nodes vs lumpy SH 500 nodes, 30 cells per diameter, 40 poses.
# Fitted law (narrowphase): 20 um: mean 4.09 deg, max 15.3, overlap ratio 0.16..2.37, none missed;
# 100 um: mean 3.51, max 16.7, ratio 0.83..1.15. The distributed law before it: 20 um: 6.3 / 18
# deg, overlap ratio 0.34..1.86, 4 of 40 missed one way; 100 um: 2.2 / 5.1 deg, ratio 0.83..1.09.
# Deep overlaps are where the fitted law is worse: its normal is grad(phi) of the grid holder
# weighted by the fit's sensitivities, which gather near the deepest point, where the distributed
# law averaged grad(phi) over every penetrating node (a region ~2 node spacings wide at 100 um),
# which on lumpy bodies spread less.
# The deepest-node law before both measured 7.6 / 16 deg and 9.2 / 25 deg: the bounds catch a
# return to it, and a return to the distributed law's misses at 20 um.
MISMATCH_BOUNDS = {2e-5: (6.0, 20.0), 1e-4: (4.0, 20.0)}


@pytest.mark.parametrize("target", sorted(MISMATCH_BOUNDS))
def test_normal_mismatch_between_node_holder_choices(table, rng, target):
    """Run the pair kernel both ways for random overlapping poses of the N = 5 particle and
    the lumpy SH body (overlap ~1 % and 5 % of R); report and bound the angle between the
    two normals and the ratio of the two overlaps.

    A shallow contact can fall between the nodes of one body (no penetrating node at all
    that way round): counted as a miss and bounded too."""
    _, tab = table
    angles, ratio = _mismatch(tab, rng, 0, 1, target, 40)
    misses = int(np.sum(np.isnan(angles)))
    angles = angles[~np.isnan(angles)]
    print(f"\nnormal mismatch at overlap {target * 1e6:.0f} um: mean {angles.mean():.2f} deg, "
          f"median {np.median(angles):.2f}, max {angles.max():.2f}; overlap ratio (b->a / a->b) "
          f"{ratio.min():.3f}..{ratio.max():.3f}, median {np.median(ratio):.3f}; missed one way: {misses}/40")
    mean_bound, max_bound = MISMATCH_BOUNDS[target]
    assert np.mean(angles) < mean_bound
    assert np.max(angles) < max_bound
    assert misses <= (4 if target > 5e-5 else 0)  # the fitted law sees shallow overlaps between nodes
    assert 0.5 < np.median(ratio) < 2.0


@pytest.mark.parametrize("target", [2e-5, 1e-4])
def test_level_set_sphere_normal_against_line_of_centres(table, rng, target):
    """Two level-set spheres (800 nodes, 30 cells per diameter): the true normal is the line
    of centres. Report and bound each direction's error and their mismatch."""
    _, tab = table
    errors, mismatch = [], []
    for _ in range(30):
        x_a, q_a, x_b, q_b = random_overlap(rng, tab, 3, 3, target)
        exact = (x_a - x_b) / np.linalg.norm(x_a - x_b)
        ab = kernel_pair(tab, 3, 3, x_a, q_a, x_b, q_b)
        ba = kernel_pair(tab, 3, 3, x_b, q_b, x_a, q_a)
        if ba["count"] == 0:
            continue
        n_ab = ab["contact_normal"][np.argmax(ab["delta"])]
        n_ba = ba["contact_normal"][np.argmax(ba["delta"])]
        errors += [np.degrees(np.arccos(np.clip(n_ab @ exact, -1, 1))),
                   np.degrees(np.arccos(np.clip(-n_ba @ exact, -1, 1)))]
        mismatch.append(np.degrees(np.arccos(np.clip(-n_ab @ n_ba, -1, 1))))
    errors, mismatch = np.array(errors), np.array(mismatch)
    print(f"\nLS sphere pair at overlap {target * 1e6:.0f} um: normal error vs line of centres mean "
          f"{errors.mean():.2f} deg, max {errors.max():.2f}; mismatch mean {mismatch.mean():.2f}, "
          f"max {mismatch.max():.2f} ({len(mismatch)} poses)")
    assert len(mismatch) >= 25
    # measured: 20 um mean 1.2 deg, max 2.9; 100 um mean 0.5, max 1.4 (bounds as for the mismatch)
    assert errors.mean() < 2.5 and errors.max() < 6.0


# ---------------------------------------------------------------------------------------------
# helpers the kernel relies on
# ---------------------------------------------------------------------------------------------

def test_group_patches_matches_naive_peak_patches(rng):
    """Random clusters of points with depths both sides of phi = 0: patches, labels and deepest
    member per patch as naive.peak_patches (grown from depth maxima, merged only through
    penetrating nodes); chains of nodes outside the partner join nothing."""
    merged_through_band = 0
    for trial in range(40):
        centres = rng.uniform(-1, 1, (rng.integers(1, 7), 3))
        pts = np.concatenate([c + 0.05 * rng.normal(size=(rng.integers(1, 15), 3)) for c in centres])
        m = len(pts)
        depth = rng.uniform(-1.0, 0.3, m)  # phi: some nodes only within the band
        parent = np.zeros(m, np.int64)
        label = np.zeros(m, np.int64)
        patch = np.zeros(m, np.int64)
        deepest = np.zeros(MP, np.int64)
        link = 0.12
        count = narrowphase.group_patches(m, pts, depth, link, parent, label, patch, deepest)
        patches = naive.peak_patches(pts, depth, link)
        merged_through_band += len(patches) > len(naive.connected_patches(pts, link))
        if len(patches) > MP:  # only the deepest MAX_PATCHES patches are kept
            rank = sorted(range(len(patches)), key=lambda p: (min(depth[patches[p]]), p))
            patches = [patches[p] for p in sorted(rank[:MP])]
        assert count == len(patches)
        got = {frozenset(np.nonzero(label[:m] == c)[0].tolist()): int(deepest[c]) for c in range(count)}
        want = {frozenset(p): p[int(np.argmin(depth[p]))] for p in patches}
        assert got == want
        assert np.all((label[:m] >= 0) | ~np.isin(np.arange(m), np.concatenate(patches)))
    assert merged_through_band > 5  # the band splits what plain connectivity would join


def test_rotate_matches_naive_matrix(rng):
    for q in Rotation.random(20, random_state=1).as_quat(scalar_first=True):
        v = rng.normal(size=3)
        assert quaternion.rotate(q, *v) == pytest.approx(naive.quaternion_matrix(q) @ v, abs=1e-14)
