"""Slow validation of the shape pipeline: convergence with mesh and grid refinement.

Run with ``python -m pytest -m slow``.
"""

from pathlib import Path

import numpy as np
import pytest

from shtools import massprops, template as templates
from shtools.io import read_anm
from shtools.shape import sphere

pytestmark = pytest.mark.slow
SHAPES = Path(__file__).resolve().parents[2] / "cases" / "shapes"


def test_meshes_converge_at_second_order_to_the_quadrature():
    shape = read_anm(SHAPES / "degree" / "N30_S0.85.anm")
    rows = massprops.mesh_convergence(shape, levels=(4, 5, 6, 7, 8))
    for coarse, fine in zip(rows, rows[1:]):
        for key in ("volume_error", "area_error", "inertia_error"):
            ratio = abs(coarse[key]) / abs(fine[key])
            assert 3.5 < ratio < 4.5, f"{key} ratio {ratio:.2f} between levels {coarse['level']} and {fine['level']}"
    # level 5 (the default) is within 3e-3 for this rough N = 30 body; each level gains 4x
    assert abs(rows[1]["area_error"]) < 3e-3 and abs(rows[-1]["area_error"]) < 3e-3 / 4**3 * 1.1


def test_sphere_level_set_error_stays_a_small_fraction_of_the_spacing():
    for cells in (20, 40, 80):
        template = templates.build_template(sphere(2e-3), cells_per_diameter=cells, node_count=200)
        exact = np.linalg.norm(template.grid.points(), axis=-1) - 2e-3
        error = np.max(np.abs(template.grid.values - exact)) / template.grid.spacing
        assert error < 0.01, f"{cells} cells per diameter: {error:.4f} d0"


@pytest.mark.parametrize("path", sorted(SHAPES.glob("*/*.anm")), ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_shipped_shapes_give_sound_templates(path):
    shape = read_anm(path)
    template = templates.build_template(shape)
    phi, gradient = template.grid.interpolate(template.nodes)
    # nodes interpolate to within a fraction of a cell of the zero level set, and the grid
    # normal agrees with the exact surface normal on almost every node
    assert np.max(np.abs(phi)) < 0.4 * template.grid.spacing
    unit = gradient / np.linalg.norm(gradient, axis=1, keepdims=True)
    cosine = np.sum(unit * template.node_normals, axis=1)
    assert np.percentile(cosine, 1) > 0.95
    finer = templates.build_template(shape, cells_per_diameter=60)
    phi_fine, _ = finer.grid.interpolate(finer.nodes)
    assert np.percentile(np.abs(phi_fine), 99) < np.percentile(np.abs(phi), 99)
