"""shtools.render: the ParaView objects (level-set image, node cloud) and the
off-screen PNG of a template, plus ``shtools render`` on the command line."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pngfile import read_png
from shtools import io, render, template as templates
from shtools.shape import Ellipsoid


@pytest.fixture(scope="module")
def ottawa_template(vcctl_dir):
    """Ottawa 20001 at degree 8 scaled to 4 mm: a small, quick, concave template."""
    path = vcctl_dir / "Ottawa-sand-anm-20001.dat"
    if not path.is_file():
        pytest.fail(f"VCCTL data file {path} is missing", pytrace=False)
    shape = io.read_anm(path, unit=1e-5).truncated(8)
    return templates.build_template(shape, name="ottawa", diameter=0.004, mesh_level=2, distance_mesh_level=4,
                                    cells_per_diameter=10, node_count=120)


@pytest.fixture(scope="module")
def ellipsoid_template():
    return templates.build_template(Ellipsoid(1e-3, 1.5e-3, 2e-3), mesh_level=2, distance_mesh_level=4,
                                    cells_per_diameter=8, node_count=80)


# --------------------------------------------------------------------------
# levelset_image
# --------------------------------------------------------------------------

def test_levelset_image_geometry_and_ordering(ottawa_template, rng):
    grid = ottawa_template.grid
    image = render.levelset_image(grid)
    assert tuple(image.dimensions) == grid.shape
    np.testing.assert_allclose(image.spacing, (grid.spacing,) * 3, rtol=1e-15)
    np.testing.assert_allclose(image.origin, grid.origin, rtol=0, atol=1e-18)
    assert image.n_points == grid.values.size
    phi = np.asarray(image.point_data["phi"])
    nx, ny, nz = grid.shape
    # VTK numbers points with x fastest: id = i + nx (j + ny k)
    index = np.stack([rng.integers(0, n, 50) for n in grid.shape], axis=1)
    index = np.vstack([index, [[0, 0, 0], [nx - 1, ny - 1, nz - 1], [nx - 1, 0, 0], [0, ny - 1, nz - 1]]])
    ids = index[:, 0] + nx * (index[:, 1] + ny * index[:, 2])
    np.testing.assert_array_equal(phi[ids], grid.values[index[:, 0], index[:, 1], index[:, 2]])
    np.testing.assert_allclose(image.points[ids], grid.origin + grid.spacing * index, rtol=0,
                               atol=1e-12 * grid.spacing)


def test_levelset_image_zero_contour_is_the_particle(ottawa_template):
    """The phi = 0 surface of the exported image encloses about the template's volume."""
    image = render.levelset_image(ottawa_template.grid)
    contour = image.contour([0.0], scalars="phi")
    assert contour.n_points > 0
    assert contour.volume == pytest.approx(ottawa_template.volume, rel=0.05)
    # and lies within about a cell of the mesh's bounding radius
    radius = np.linalg.norm(np.asarray(contour.points), axis=1).max()
    assert radius == pytest.approx(ottawa_template.bounding_radius, abs=ottawa_template.grid.spacing)


def test_levelset_image_leaves_grid_untouched(ellipsoid_template):
    before = ellipsoid_template.grid.values.copy()
    image = render.levelset_image(ellipsoid_template.grid)
    image.point_data["phi"][:] = 0.0  # the image owns its copy (the grid is read-only)
    np.testing.assert_array_equal(ellipsoid_template.grid.values, before)


# --------------------------------------------------------------------------
# node_cloud
# --------------------------------------------------------------------------

def test_node_cloud(ottawa_template):
    cloud = render.node_cloud(ottawa_template)
    assert cloud.n_points == len(ottawa_template.nodes) == 120
    np.testing.assert_array_equal(np.asarray(cloud.points), ottawa_template.nodes)
    area = np.asarray(cloud.point_data["area"])
    assert area.shape == (120,) and np.all(area > 0)
    assert area.sum() == pytest.approx(ottawa_template.surface_area, rel=1e-9)
    normal = np.asarray(cloud.point_data["normal"])
    assert normal.shape == (120, 3)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(normal, ottawa_template.node_normals)


def test_node_cloud_saves_and_reloads(ellipsoid_template, tmp_path):
    import pyvista as pv

    path = tmp_path / "nodes.vtp"
    render.node_cloud(ellipsoid_template).save(path)
    back = pv.read(path)
    np.testing.assert_allclose(back.points, ellipsoid_template.nodes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.point_data["area"], ellipsoid_template.node_areas, rtol=1e-12)


# --------------------------------------------------------------------------
# render_template
# --------------------------------------------------------------------------

def panel_has_content(pixels, column, columns=3):
    """Fraction of pixels in the middle of a panel that differ from its corner colour."""
    height, width, _ = pixels.shape
    left, right = column * width // columns, (column + 1) * width // columns
    panel = pixels[height // 5: 4 * height // 5, left:right].astype(int)
    background = pixels[height - 2, left + 2].astype(int)
    return np.mean(np.abs(panel - background).sum(axis=-1) > 30)


def test_render_template_three_panels(ottawa_template, tmp_path):
    path = tmp_path / "ottawa.png"
    returned = render.render_template(ottawa_template, path)
    assert returned is None or Path(returned) == path
    pixels = read_png(path)
    assert pixels.shape == (520, 1500, 3)  # the default window size
    # the particle, its nodes and the level-set slice: every panel shows something
    for column in range(3):
        assert panel_has_content(pixels, column) > 0.005, f"panel {column} looks empty"
    # the surface panel is mostly the particle (a few percent of a panel at least)
    assert panel_has_content(pixels, 0) > 0.1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ottawa.png"], "temporary files left behind"


def test_render_template_window_size_and_overwrite(ellipsoid_template, tmp_path):
    path = tmp_path / "ell.png"
    path.write_bytes(b"old contents")
    render.render_template(ellipsoid_template, path, window_size=(600, 240))
    pixels = read_png(path)
    assert pixels.shape == (240, 600, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ell.png"]


def test_render_template_into_missing_folder_leaves_nothing(ellipsoid_template, tmp_path):
    path = tmp_path / "missing" / "x.png"
    with pytest.raises(OSError):
        render.render_template(ellipsoid_template, path, window_size=(300, 120))
    assert not path.parent.exists()
    assert sorted(tmp_path.iterdir()) == []


def test_render_reloaded_template_is_the_same_picture(ellipsoid_template, tmp_path):
    """A template saved and loaded again renders pixel for pixel the same."""
    saved = tmp_path / "ell.h5"
    templates.save(ellipsoid_template, saved)
    loaded = templates.load(saved)
    first, second = tmp_path / "a.png", tmp_path / "b.png"
    render.render_template(ellipsoid_template, first, window_size=(450, 150))
    render.render_template(loaded, second, window_size=(450, 150))
    np.testing.assert_array_equal(read_png(first), read_png(second))


# --------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------

def test_render_command_on_a_spec(tmp_path):
    """``shtools render`` through the installed script, on an analytic spec."""
    spec = tmp_path / "ell.toml"
    spec.write_text('shape = "ellipsoid"\nsemi_axes = [1.0, 1.5, 2.0]\nunit = 1e-3\n')
    out = tmp_path / "ell.png"
    script = Path(sys.executable).parent / "shtools"
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "shtools.cli"]
    result = subprocess.run(command + ["render", str(spec), "--out", str(out), "--nodes", "100",
                                       "--cells-per-diameter", "8"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert str(out) in result.stdout
    pixels = read_png(out)
    assert pixels.shape == (520, 1500, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ell.png", "ell.toml"]
