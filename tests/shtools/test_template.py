"""Surface nodes and ParticleTemplate: area shares, principal frame, HDF5 round trip."""

import h5py
import numpy as np
import pytest

from shtools import massprops, template as templates
from shtools.errors import ShapeError, ShapeFileError
from shtools.io import read_anm
from shtools.shape import Ellipsoid, SHShape, sphere


@pytest.fixture(scope="module")
def sand(vcctl_file):
    shape = read_anm(vcctl_file("Ottawa-sand-anm-20001.dat"), unit=1e-5).truncated(12)
    return templates.build_template(shape, diameter=4e-3, node_count=1000)


def test_nodes_lie_on_the_exact_surface(sand):
    q = templates._to_shape_frame(sand.nodes, sand.centroid, sand.rotation)
    theta = np.arctan2(np.hypot(q[:, 0], q[:, 1]), q[:, 2])
    phi = np.arctan2(q[:, 1], q[:, 0])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), sand.shape.radius(theta, phi), rtol=1e-12)


def test_node_areas_and_normals_satisfy_the_divergence_theorem(sand):
    a, n, x = sand.node_areas, sand.node_normals, sand.nodes
    assert len(a) == 1000 and np.all(a > 0)
    assert a.sum() == pytest.approx(sand.surface_area, rel=1e-12)
    # closed surface: the integral of n dA vanishes and that of x.n dA is 3V
    assert np.linalg.norm((a[:, None] * n).sum(axis=0)) < 0.01 * sand.surface_area
    assert (a * np.sum(x * n, axis=1)).sum() / 3 == pytest.approx(sand.volume, rel=0.01)


def test_raw_node_areas_cover_the_surface_before_rescaling(sand):
    from shtools import mesh as meshes, nodes

    fine = meshes.radial_mesh(sand.shape, 6)
    body = templates._to_body(fine.vertices, sand.centroid, sand.rotation)
    project = templates._radial_projector(sand.shape, sand.centroid, sand.rotation)
    _, raw = nodes.surface_nodes(body, np.asarray(fine.faces), 500, project, total_area=None)
    assert raw.sum() == pytest.approx(sand.surface_area, rel=0.01)


def test_nodes_are_spread_evenly_on_a_sphere():
    template = templates.build_template(sphere(2e-3), node_count=500)
    shares = template.node_areas / template.node_areas.mean()
    assert shares.std() < 0.15 and shares.min() > 0.5
    gaps = np.sort(np.linalg.norm(template.nodes[:, None] - template.nodes[None], axis=-1), axis=1)[:, 1]
    assert gaps.min() > 0.5 * gaps.mean()


def test_template_is_in_its_principal_frame(sand):
    props = massprops.mesh_properties(sand.mesh())
    scale = sand.equivalent_radius
    assert np.linalg.norm(props.centroid) < 1e-3 * scale
    off_diagonal = props.inertia - np.diag(np.diag(props.inertia))
    assert np.max(np.abs(off_diagonal)) < 2e-3 * props.inertia.max()
    np.testing.assert_allclose(np.diag(props.inertia), sand.principal_moments, rtol=5e-3)
    assert np.all(np.diff(sand.principal_moments) >= 0)
    np.testing.assert_allclose(sand.rotation @ sand.rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(sand.rotation) == pytest.approx(1.0)


def test_scaling_to_the_equivalent_diameter(sand):
    assert sand.equivalent_diameter == pytest.approx(4e-3, rel=1e-12)
    assert sand.bounding_radius >= np.linalg.norm(sand.vertices, axis=1).max() * (1 - 1e-9)


def test_hdf5_round_trip_is_lossless(sand, tmp_path):
    path = tmp_path / "sand.h5"
    templates.save(sand, path)
    loaded = templates.load(path)
    assert loaded.content_hash == sand.content_hash
    for key in ("centroid", "rotation", "principal_moments", "vertices", "faces", "nodes", "node_areas",
                "node_normals"):
        np.testing.assert_array_equal(getattr(loaded, key), getattr(sand, key))
    np.testing.assert_array_equal(loaded.grid.values, sand.grid.values)
    np.testing.assert_array_equal(loaded.shape.coeffs, sand.shape.coeffs)
    assert (loaded.volume, loaded.surface_area, loaded.bounding_radius, loaded.grid.spacing) == (
        sand.volume, sand.surface_area, sand.bounding_radius, sand.grid.spacing)
    assert [p.name for p in tmp_path.iterdir()] == ["sand.h5"]


def test_analytic_template_round_trip(tmp_path):
    template = templates.build_template(Ellipsoid(1e-3, 1.5e-3, 2e-3), node_count=100)
    templates.save(template, tmp_path / "e.h5")
    loaded = templates.load(tmp_path / "e.h5")
    assert isinstance(loaded.shape, Ellipsoid) and loaded.content_hash == template.content_hash


def test_corrupted_template_is_refused(sand, tmp_path):
    path = tmp_path / "sand.h5"
    templates.save(sand, path)
    with h5py.File(path, "r+") as h5:
        h5["nodes"][0, 0] += 1e-9
    with pytest.raises(ShapeFileError, match="content hash mismatch"):
        templates.load(path)
    path.write_bytes(b"not hdf5 at all")
    with pytest.raises(ShapeFileError, match="sand.h5"):
        templates.load(path)


def test_content_hash_tracks_the_content():
    a = templates.build_template(sphere(1e-3), node_count=50)
    b = templates.build_template(sphere(1e-3), node_count=50)
    c = templates.build_template(sphere(1e-3), node_count=60)
    assert a.content_hash == b.content_hash != c.content_hash


def test_non_star_shapes_are_refused():
    coeffs = np.zeros((3, 3), dtype=complex)
    coeffs[0, 0] = 1.0
    coeffs[2, 0] = 3.0  # r = (1 + 3 sqrt(5) P2) / sqrt(4 pi) < 0 near the equator
    with pytest.raises(ShapeError, match="not star-shaped"):
        templates.build_template(SHShape(coeffs, "bad"))
