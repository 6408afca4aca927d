"""shtools.mesh: closed radial meshes of star-shaped bodies and their export."""

from collections import Counter

import numpy as np
import pytest
import pyvista
import trimesh

from shtools import harmonics, io, massprops, mesh
from shtools.shape import Ellipsoid, sphere


@pytest.fixture(scope="module")
def garboczi(vcctl_dir):
    """A real, concave sand grain at full degree 30 (metres)."""
    path = vcctl_dir / "Ottawa-sand-anm-20001.dat"
    if not path.is_file():
        pytest.fail(f"VCCTL data file {path} is missing", pytrace=False)
    return io.read_anm(path, unit=1e-5)


def signed_volume(vertices, faces):
    """Divergence theorem: sum of det(a, b, c) / 6 over the triangles."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


def check_closed_oriented(m):
    faces = np.asarray(m.faces)
    directed = Counter()
    for f in faces:
        for k in range(3):
            directed[(int(f[k]), int(f[(k + 1) % 3]))] += 1
    # every directed edge once, and its reverse once: closed, manifold, consistently wound
    assert max(directed.values()) == 1
    assert all(directed[(j, i)] == 1 for (i, j) in directed)
    edges = len(directed) // 2
    assert len(m.vertices) - edges + len(faces) == 2  # Euler characteristic of a sphere
    assert len(np.unique(faces)) == len(m.vertices)   # no unused vertex
    assert m.is_watertight and m.is_winding_consistent and m.is_volume
    volume = signed_volume(np.asarray(m.vertices), faces)
    assert volume > 0  # outward normals
    assert m.volume == pytest.approx(volume, rel=1e-12)


@pytest.mark.parametrize("level", [0, 1, 2, 3, 4, 5])
def test_vertex_and_face_counts(level):
    m = mesh.radial_mesh(sphere(1e-3), level)
    assert len(m.vertices) == 10 * 4**level + 2
    assert len(m.faces) == 20 * 4**level
    assert isinstance(m, trimesh.Trimesh)


def test_default_level_is_five():
    m = mesh.radial_mesh(sphere(1e-3))
    assert len(m.vertices) == 10242 and len(m.faces) == 20480


@pytest.mark.parametrize("body", ["sphere", "ellipsoid", "garboczi"])
@pytest.mark.parametrize("level", [1, 4])
def test_mesh_is_closed_and_outward(body, level, garboczi):
    shape = {"sphere": sphere(2e-3), "ellipsoid": Ellipsoid(1e-3, 2e-3, 3e-3), "garboczi": garboczi}[body]
    m = mesh.radial_mesh(shape, level)
    check_closed_oriented(m)
    # every vertex lies on the surface, in the shape's own frame
    v = np.asarray(m.vertices)
    theta, phi = harmonics.angles(v)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), shape.radius(theta, phi), rtol=1e-13)


def test_concave_grain_faces_point_outward(garboczi):
    """On a star-shaped radial graph every outward normal has a positive radial
    component, concave regions included; the level-5 mesh of a real grain keeps it."""
    m = mesh.radial_mesh(garboczi, 5)
    check_closed_oriented(m)
    centres = np.asarray(m.triangles_center)
    radial = np.einsum("ij,ij->i", np.asarray(m.face_normals), centres / np.linalg.norm(centres, axis=1)[:, None])
    assert radial.min() > 0
    assert m.volume == pytest.approx(massprops.quadrature_properties(garboczi).volume, rel=5e-3)


@pytest.mark.parametrize("level", [-1, 10])
def test_level_out_of_range(level):
    with pytest.raises(ValueError, match="level"):
        mesh.radial_mesh(sphere(1.0), level)


# --------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def grain_mesh(garboczi):
    return mesh.radial_mesh(garboczi.truncated(12), 2)


def read_back(path):
    suffix = path.suffix.lower()
    if suffix == ".vtp":
        poly = pyvista.read(path)
        faces = poly.faces.reshape(-1, 4)
        assert np.all(faces[:, 0] == 3)
        return np.asarray(poly.points), faces[:, 1:]
    loaded = trimesh.load(path, process=(suffix == ".stl"))  # STL stores triangles: merge them
    assert isinstance(loaded, trimesh.Trimesh)
    return np.asarray(loaded.vertices), np.asarray(loaded.faces)


@pytest.mark.parametrize("suffix", ["stl", "ply", "obj", "vtp", "STL"])
def test_export_and_read_back(suffix, grain_mesh, tmp_path):
    path = tmp_path / f"grain.{suffix}"
    mesh.export(grain_mesh, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left
    vertices, faces = read_back(path)
    assert len(vertices) == len(grain_mesh.vertices) == 162
    assert len(faces) == len(grain_mesh.faces) == 320
    # the same triangles: trimesh writes STL and PLY as float32 (~6e-8 relative), OBJ
    # with 8 decimals, i.e. 5e-9 m absolute for a mesh in metres
    size = np.abs(grain_mesh.vertices).max()
    atol = {"stl": 1e-7 * size, "obj": 5.1e-9, "ply": 1e-7 * size, "vtp": 1e-15 * size}[suffix.lower()]
    np.testing.assert_allclose(vertices[faces], np.asarray(grain_mesh.triangles), rtol=0, atol=atol)
    assert signed_volume(vertices, faces) == pytest.approx(grain_mesh.volume, rel=1e-5)


def test_export_overwrites_an_existing_file(grain_mesh, tmp_path):
    path = tmp_path / "grain.ply"
    path.write_text("old")
    mesh.export(grain_mesh, path)
    assert len(read_back(path)[0]) == 162
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grain.ply"]


@pytest.mark.parametrize("name", ["grain.xyz", "grain", "grain.stl.gz", "grain.vtk"])
def test_unsupported_suffix(name, grain_mesh, tmp_path):
    with pytest.raises(ValueError, match="unsupported mesh format"):
        mesh.export(grain_mesh, tmp_path / name)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("suffix", ["stl", "vtp"])
def test_failed_export_leaves_nothing_behind(suffix, grain_mesh, tmp_path, monkeypatch):
    def broken_writer(self, target, *args, **kwargs):
        with open(target, "w") as handle:
            handle.write("half a file")
        raise RuntimeError("disk full")

    monkeypatch.setattr(trimesh.Trimesh, "export", broken_writer)
    monkeypatch.setattr(pyvista.PolyData, "save", broken_writer)
    previous = tmp_path / f"grain.{suffix}"
    previous.write_text("the previous good file")
    with pytest.raises(RuntimeError, match="disk full"):
        mesh.export(grain_mesh, previous)
    assert sorted(p.name for p in tmp_path.iterdir()) == [previous.name]
    assert previous.read_text() == "the previous good file"
