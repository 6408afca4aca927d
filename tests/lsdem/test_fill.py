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
