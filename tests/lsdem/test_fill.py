"""The drum fills: bounding-sphere lattice for spheres, shape-checked sites for SH bodies."""

import numpy as np
import pytest

from lsdem import fill
from lsdem.state import rotate


@pytest.fixture(scope="module")
def sh_template(shared_cases_dir=None):
    from pathlib import Path

    from shtools import template as templates
    from shtools.io import read_anm

    path = Path(__file__).resolve().parents[2] / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"
    return templates.build_template(read_anm(path), diameter=0.004, node_count=300, cells_per_diameter=20)


def test_shape_fill_places_bodies_apart_inside_the_drum(sh_template):
    radius, length, count = 0.02, 0.012, 60
    x, q = fill.shape_fill([sh_template], np.zeros(count, np.int64), radius, length, np.random.default_rng(3))
    assert x.shape == (count, 3) and q.shape == (count, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    nodes = [rotate(np.tile(q[k], (len(sh_template.nodes), 1)), sh_template.nodes) + x[k] for k in range(count)]
    # every node inside the drum
    for world in nodes:
        assert np.all(np.hypot(world[:, 0], world[:, 1]) < radius)
        assert np.all(np.abs(world[:, 2]) < 0.5 * length)
    # no node of one body within the fill's clearance (gap 0.05 equivalent radii) of another,
    # checked with the grid of the other in its own frame
    clearance = 0.05 * sh_template.equivalent_radius
    worst, checked = np.inf, 0
    for a in range(count):
        for b in range(count):
            if a == b or np.linalg.norm(x[a] - x[b]) > 2 * sh_template.bounding_radius:
                continue
            conj = np.tile(q[b] * [1, -1, -1, -1], (len(nodes[a]), 1))
            phi, _ = sh_template.grid.interpolate(rotate(conj, nodes[a] - x[b]))
            inside_grid = ~np.isnan(phi)  # NaN: outside b's grid box, so outside b
            if inside_grid.any():
                checked += 1
                worst = min(worst, phi[inside_grid].min())
    # the check saw close pairs: most bodies have a neighbour whose grid box holds some of their
    # nodes, and the closest pair is within twice the clearance (a dense bed, not a sparse one)
    assert checked >= count, f"only {checked} ordered pairs near each other"
    assert clearance * (1 - 1e-9) <= worst < 2 * clearance
    # highest sites first: the bed starts in the upper part of the drum
    assert np.mean(x[:, 1]) > 0.0


def test_shape_fill_packs_more_than_bounding_spheres_and_is_seeded(sh_template):
    radius, length = 0.02, 0.012
    with pytest.raises(fill.FillError):
        fill.lattice_fill(70, sh_template.bounding_radius, radius, length, np.random.default_rng(0))
    x1, q1 = fill.shape_fill([sh_template], np.zeros(70, np.int64), radius, length, np.random.default_rng(5))
    x2, q2 = fill.shape_fill([sh_template], np.zeros(70, np.int64), radius, length, np.random.default_rng(5))
    assert np.array_equal(x1, x2) and np.array_equal(q1, q2)


def test_shape_fill_reports_how_many_fit(sh_template):
    with pytest.raises(fill.FillError, match=r"only \d+ of 5000 particles fit"):
        fill.shape_fill([sh_template], np.zeros(5000, np.int64), 0.02, 0.012, np.random.default_rng(0))


# -- the kernel fill against the numpy reference ------------------------------------------------

def _small_template(name, diameter, nodes, cells):
    from pathlib import Path

    from shtools import template as templates
    from shtools.io import read_anm

    path = Path(__file__).resolve().parents[2] / "cases" / "shapes" / "sphericity" / f"{name}.anm"
    return templates.build_template(read_anm(path), diameter=diameter, node_count=nodes, cells_per_diameter=cells)


@pytest.fixture(scope="module")
def small_s080():
    return _small_template("S0.80_N10", 0.004, 100, 14)


@pytest.fixture(scope="module")
def filled_both_ways(small_s080):
    """200 S0.80 bodies (100 nodes) in a drum where some sites are skipped: (kernel result, numpy
    reference result, and the state each leaves its generator in)."""
    count, radius, length = 200, 0.03, 0.016
    kernel_rng, numpy_rng = np.random.default_rng(11), np.random.default_rng(11)
    placed = fill.shape_fill([small_s080], np.zeros(count, np.int64), radius, length, kernel_rng)
    reference = fill._shape_fill_numpy([small_s080], np.zeros(count, np.int64), radius, length, numpy_rng)
    return placed, reference, (kernel_rng.bit_generator.state, numpy_rng.bit_generator.state)


def test_the_kernel_fill_places_what_the_numpy_reference_places(filled_both_ways, small_s080, monkeypatch):
    (x, q), (x_ref, q_ref), (state, state_ref) = filled_both_ways
    assert np.array_equal(x, x_ref) and np.array_equal(q, q_ref)
    # the generator ends where the reference leaves it: what the set-up draws next (and the run's
    # checkpointed generator state) is unchanged
    assert state == state_ref
    # the same in one kernel call of 200 bodies (the sites drawn as the bodies left need them)
    # as in the default calls of a few bodies each
    monkeypatch.setattr(fill, "FILL_UPDATES", 1)
    rng = np.random.default_rng(11)
    x1, q1 = fill.shape_fill([small_s080], np.zeros(len(x), np.int64), 0.03, 0.016, rng)
    assert np.array_equal(x1, x) and np.array_equal(q1, q)
    assert rng.bit_generator.state == state_ref


def test_the_kernel_fill_leaves_no_two_bodies_within_the_clearance(filled_both_ways, small_s080):
    """Nodes of a body against the level set of its neighbours (numpy's interpolation), on the
    closest pairs."""
    (x, q), _, _ = filled_both_ways
    template = small_s080
    clearance = 0.05 * template.equivalent_radius
    distance = np.linalg.norm(x[:, None] - x[None], axis=2)
    a, b = np.nonzero((distance < 2 * template.bounding_radius + clearance) & ~np.eye(len(x), dtype=bool))
    closest = np.argsort(distance[a, b])[:120]
    assert len(closest) >= 100
    worst = np.inf
    for i, j in zip(a[closest], b[closest]):
        world = rotate(np.tile(q[i], (len(template.nodes), 1)), template.nodes) + x[i]
        conj = np.tile(q[j] * [1, -1, -1, -1], (len(world), 1))
        phi, _ = template.grid.interpolate(rotate(conj, world - x[j]))
        if np.isfinite(phi).any():
            worst = min(worst, np.nanmin(phi))
    assert clearance * (1 - 1e-9) <= worst < 2 * clearance


def test_the_kernel_fill_matches_the_reference_with_two_templates_and_when_full(small_s080):
    small = _small_template("S0.90_N10", 0.003, 100, 14)
    owner = np.random.default_rng(0).integers(0, 2, 90)
    cases = [([small_s080, small], owner, 0.025, 0.012), ([small_s080], np.zeros(90, np.int64), 0.014, 0.012)]
    for templates, template_of, radius, length in cases:
        results = []
        for shape_fill in (fill.shape_fill, fill._shape_fill_numpy):
            rng = np.random.default_rng(4)
            try:
                results.append((shape_fill(templates, template_of, radius, length, rng), rng.bit_generator.state))
            except fill.FillError as error:
                results.append((str(error), rng.bit_generator.state))
        (got, got_state), (want, want_state) = results
        if isinstance(want, str):
            assert got == want and want.startswith("only ")
        else:
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert got_state == want_state


def test_a_second_pass_with_more_orientations_completes_a_dense_fill(small_s080, monkeypatch):
    """92 S0.80 bodies in a 20 x 12 mm drum use up the lattice with 30 orientations a site; the
    second pass (the same sites, RETRY_TRIES x 30 orientations) places the rest, the kernel as the
    numpy reference does, and a fill the first pass completes never reaches it."""
    tries_seen = []
    candidates = fill._candidates

    def recording(rng, sites, first, count, step, tries):
        tries_seen.append(tries)
        return candidates(rng, sites, first, count, step, tries)

    monkeypatch.setattr(fill, "_candidates", recording)
    radius, length = 0.02, 0.012
    results = []
    for count in (92, 80):
        tries_seen.clear()
        kernel_rng, numpy_rng = np.random.default_rng(4), np.random.default_rng(4)
        x, q = fill.shape_fill([small_s080], np.zeros(count, np.int64), radius, length, kernel_rng)
        x_ref, q_ref = fill._shape_fill_numpy([small_s080], np.zeros(count, np.int64), radius, length, numpy_rng)
        assert np.array_equal(x, x_ref) and np.array_equal(q, q_ref)
        assert kernel_rng.bit_generator.state == numpy_rng.bit_generator.state
        results.append((x, q, max(tries_seen)))
    (x, q, most), (_, _, most_at_80) = results
    assert most == fill.RETRY_TRIES * 30 and most_at_80 == 30
    assert len(x) == 92 and np.all(np.hypot(x[:, 0], x[:, 1]) < radius)
    # the bodies the second pass placed are as clear of their neighbours as the first pass's
    template, clearance = small_s080, 0.05 * small_s080.equivalent_radius
    worst = np.inf
    for i in range(len(x)):
        world = rotate(np.tile(q[i], (len(template.nodes), 1)), template.nodes) + x[i]
        for j in range(len(x)):
            if i == j or np.linalg.norm(x[i] - x[j]) > 2 * template.bounding_radius + clearance:
                continue
            conj = np.tile(q[j] * [1, -1, -1, -1], (len(world), 1))
            phi, _ = template.grid.interpolate(rotate(conj, world - x[j]))
            if np.isfinite(phi).any():
                worst = min(worst, np.nanmin(phi))
    assert worst >= clearance * (1 - 1e-9)
