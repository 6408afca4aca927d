"""Level-set grids (Section 2.2): signed distance, sign tests, trilinear interpolation (Eqs. 5-9)."""

import itertools

import numpy as np
import pytest

from shtools import levelset, template as templates
from shtools.shape import Ellipsoid, sphere

R = 2e-3


@pytest.fixture(scope="module")
def sphere_template():
    return templates.build_template(sphere(R), node_count=400)


@pytest.fixture(scope="module")
def ellipsoid_template():
    return templates.build_template(Ellipsoid(2.5e-3, 2.5e-3, 5e-3), node_count=400)


def naive_trilinear(values, origin, spacing, point):
    """Eqs. (5)-(9) written out for one point, in plain Python."""
    x, y, z = ((point[a] - origin[a]) / spacing for a in range(3))
    i, j, k = int(np.floor(x)), int(np.floor(y)), int(np.floor(z))
    x, y, z = x - i, y - j, z - k
    phi = gx = gy = gz = 0.0
    for a, b, c in itertools.product((0, 1), repeat=3):
        psi = float(values[i + a, j + b, k + c])
        wx = (1 - a) * (1 - x) + a * x
        wy = (1 - b) * (1 - y) + b * y
        wz = (1 - c) * (1 - z) + c * z
        phi += psi * wx * wy * wz
        gx += psi * (2 * a - 1) * wy * wz
        gy += psi * wx * (2 * b - 1) * wz
        gz += psi * wx * wy * (2 * c - 1)
    return phi, np.array([gx, gy, gz]) / spacing


def test_sphere_grid_is_the_exact_signed_distance(sphere_template):
    grid = sphere_template.grid
    exact = np.linalg.norm(grid.points(), axis=-1) - R
    error = np.max(np.abs(grid.values - exact)) / grid.spacing
    assert error < 0.005, f"max |phi - (|x| - R)| = {error:.4f} d0"
    assert np.all(grid.values[np.linalg.norm(grid.points(), axis=-1) < R - 1e-9] < 0)


def test_default_spacing_and_padding(sphere_template, ellipsoid_template):
    for template in (sphere_template, ellipsoid_template):
        grid = template.grid
        assert grid.spacing == pytest.approx(template.equivalent_diameter / levelset.DEFAULT_CELLS_PER_DIAMETER)
        low = template.vertices.min(axis=0) - grid.origin
        high = grid.upper - template.vertices.max(axis=0)
        assert np.all(low >= 2 * grid.spacing - 1e-12) and np.all(high >= 2 * grid.spacing - 1e-12)
        # the outermost layer is outside the body by at least ~2 cells
        faces = [grid.values[0], grid.values[-1], grid.values[:, 0], grid.values[:, -1],
                 grid.values[:, :, 0], grid.values[:, :, -1]]
        assert min(f.min() for f in faces) > 1.9 * grid.spacing


def test_gradient_has_unit_length_away_from_the_medial_axis(sphere_template, ellipsoid_template):
    grid = sphere_template.grid
    magnitude = grid.gradient_magnitude()
    radius = np.linalg.norm(grid.points()[1:-1, 1:-1, 1:-1], axis=-1)
    away = radius > 3 * grid.spacing  # the sphere's medial axis is its centre
    assert np.max(np.abs(magnitude[away] - 1)) < 0.05
    # a convex body's exterior distance field has no medial axis
    grid = ellipsoid_template.grid
    outside = grid.values[1:-1, 1:-1, 1:-1] > 0.5 * grid.spacing
    assert np.max(np.abs(grid.gradient_magnitude()[outside] - 1)) < 0.05


def test_interpolation_matches_the_naive_formula(ellipsoid_template):
    grid = ellipsoid_template.grid
    rng = np.random.default_rng(4)
    points = grid.origin + rng.uniform(0, 1, (50, 3)) * (grid.upper - grid.origin)
    phi, gradient = grid.interpolate(points)
    for point, value, grad in zip(points, phi, gradient):
        ref_phi, ref_grad = naive_trilinear(grid.values, grid.origin, grid.spacing, point)
        assert value == pytest.approx(ref_phi, rel=1e-12, abs=1e-18)
        np.testing.assert_allclose(grad, ref_grad, rtol=1e-12, atol=1e-15)


def test_interpolation_is_exact_for_a_linear_field():
    axes = [np.linspace(-1, 1, 5) * 1e-3, np.linspace(0, 2, 7) * 1e-3, np.linspace(-2, 0, 4) * 1e-3]
    spacing = 0.5e-3
    axes = [a[0] + spacing * np.arange(len(a)) for a in axes]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    direction = np.array([0.3, -0.5, 0.8])
    grid = levelset.LevelSetGrid([a[0] for a in axes], spacing, points @ direction + 1e-4)
    rng = np.random.default_rng(1)
    query = grid.origin + rng.uniform(0, 1, (100, 3)) * (grid.upper - grid.origin)
    phi, gradient = grid.interpolate(query)
    np.testing.assert_allclose(phi, query @ direction + 1e-4, rtol=0, atol=1e-15)
    np.testing.assert_allclose(gradient, np.broadcast_to(direction, gradient.shape), atol=1e-10)
    outside_phi, outside_grad = grid.interpolate(grid.upper + 1e-6)
    assert np.isnan(outside_phi) and np.all(np.isnan(outside_grad))


def test_surface_nodes_sit_on_the_zero_level_set(sphere_template, ellipsoid_template):
    for template, bound in ((sphere_template, 0.03), (ellipsoid_template, 0.06)):
        phi, gradient = template.grid.interpolate(template.nodes)
        assert np.max(np.abs(phi)) < bound * template.grid.spacing
        unit = gradient / np.linalg.norm(gradient, axis=1, keepdims=True)
        assert np.min(np.sum(unit * template.node_normals, axis=1)) > 0.99


def test_ray_parity_and_star_tests_agree(ellipsoid_template):
    shape = ellipsoid_template.shape
    ray = templates.build_template(shape, node_count=50, sign="ray").grid
    star = ellipsoid_template.grid
    differ = np.sign(ray.values) != np.sign(star.values)
    # the two inside tests may only disagree between the mesh and the true surface
    assert np.all(np.abs(star.values[differ]) < 0.01 * star.spacing)
    assert (np.sign(ray.values) == np.sign(star.values)).mean() > 0.999


def test_ray_parity_kernel_against_a_cube():
    import trimesh

    cube = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    axes = [np.linspace(-1.5, 1.5, 13)] * 3
    inside = levelset.ray_inside(cube.vertices, cube.faces, axes)
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    expected = np.all(np.abs(points) < 1.0, axis=-1)
    # grid points on the faces (|x| = 1) are ambiguous by construction; exclude them
    clear = np.all(np.abs(np.abs(points) - 1.0) > 1e-9, axis=-1)
    np.testing.assert_array_equal(inside[clear], expected[clear])


def test_grid_refinement_reduces_the_node_error():
    shape = Ellipsoid(2.5e-3, 2.5e-3, 5e-3)
    errors = []
    for cells in (10, 20, 40):
        template = templates.build_template(shape, node_count=300, cells_per_diameter=cells)
        phi, _ = template.grid.interpolate(template.nodes)
        errors.append(np.max(np.abs(phi)))
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] / errors[2] > 4  # second order: trilinear interpolation of a smooth field
