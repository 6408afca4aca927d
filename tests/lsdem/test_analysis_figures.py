"""PNG figures (lsdem.analysis.figures): each is a real, non-blank PNG written atomically."""

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread
from scipy.special import erf

from lsdem.analysis import figures as fg
from lsdem.analysis import measures as ms

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
R = 0.1


def read_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    image = imread(path)
    colours = np.unique(image[..., :3].reshape(-1, 3), axis=0)
    assert len(colours) > 1, "the image is blank"
    return image


def only(folder, name):
    """The folder holds exactly the PNG: no temporary file was left behind."""
    assert sorted(p.name for p in folder.iterdir()) == [name]
    return folder / name


def bed(n=600, seed=0):
    rng = np.random.default_rng(seed)
    rho = 0.09 * np.sqrt(rng.random(n))
    phi = rng.uniform(np.pi, 2 * np.pi, n)  # lower half of the drum
    pos = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(-0.01, 0.01, n)])
    return pos, (pos[:, 0] >= 0).astype(int), np.full(n, 3e-3)


def colour_masks(image):
    rgb = image[..., :3].astype(float)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    blue = (b > 0.6) & (r < 0.35) & (g < 0.45)
    red = (r > 0.6) & (g < 0.3) & (b < 0.3)
    return blue, red


def colour_pixels(image):
    blue, red = colour_masks(image)
    return int(blue.sum()), int(red.sum())


def test_snapshot_draws_both_species(tmp_path):
    pos, sp, rad = bed()
    path = fg.plot_snapshot(pos, sp, rad, R, tmp_path / "snap.png", title="t = 0 s")
    image = read_png(only(tmp_path, "snap.png"))
    assert path == tmp_path / "snap.png"
    blue, red = colour_pixels(image)
    total = image.shape[0] * image.shape[1]
    assert blue > 0.01 * total and red > 0.01 * total
    # Blue particles (x < 0) are drawn left of the red ones (x >= 0), and nothing of
    # either colour lies on the other's side of the dividing column.
    blue_cols = np.nonzero(colour_masks(image)[0])[1]
    red_cols = np.nonzero(colour_masks(image)[1])[1]
    assert np.percentile(blue_cols, 99) < np.percentile(red_cols, 1) + 5


def test_snapshot_with_one_species_has_no_red(tmp_path):
    pos, _, rad = bed()
    image = read_png(fg.plot_snapshot(pos, np.zeros(len(pos), int), rad, R, tmp_path / "a.png"))
    blue, red = colour_pixels(image)
    assert blue > 0 and red == 0


def test_snapshot_bad_input(tmp_path):
    pos, sp, rad = bed(20)
    with pytest.raises(ValueError, match="species"):
        fg.plot_snapshot(pos, sp + 1, rad, R, tmp_path / "x.png")
    with pytest.raises(ValueError, match="radius"):
        fg.plot_snapshot(pos, sp, rad[:-1], R, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []


def test_velocity_field_figure(tmp_path):
    pos, _, _ = bed(3000)
    vel = np.column_stack([-2.0 * pos[:, 1], 2.0 * pos[:, 0], np.zeros(len(pos))])
    field = ms.velocity_field(pos, vel, R, bins=12)
    fg.plot_velocity_field(field, R, tmp_path / "v.png", title="30 rpm")
    image = read_png(only(tmp_path, "v.png"))
    # A colour map with a colour bar holds many distinct colours, not a few line colours.
    assert len(np.unique(image[..., :3].reshape(-1, 3), axis=0)) > 50


def test_lacey_figure_with_and_without_fit(tmp_path):
    t = np.linspace(0, 20, 41)
    M = erf(0.15 * t)
    fg.plot_lacey(t, M, tmp_path / "m.png", label="S_r = 1.0")
    read_png(only(tmp_path, "m.png"))
    fg.plot_lacey(t, M, tmp_path / "m.png", M_r=0.15, t0=0.0)  # overwrites in place
    read_png(only(tmp_path, "m.png"))


def test_series_pdf_and_curves(tmp_path):
    t = np.linspace(0, 5, 50)
    fg.plot_series(t, {"translational": t**2, "rotational": np.sqrt(t)}, tmp_path / "e.png",
                   ylabel="energy (J)")
    read_png(only(tmp_path, "e.png"))
    (tmp_path / "e.png").unlink()

    c, d = ms.normal_force_pdf(np.random.default_rng(0).exponential(1.0, 5000), bins=20)
    fg.plot_force_pdf({"sphere": (c, d), "N = 5": (c, 0.9 * d)}, tmp_path / "f.png")
    read_png(only(tmp_path, "f.png"))
    (tmp_path / "f.png").unlink()

    curves = {"30 rpm": ([0.8, 0.9, 1.0], [0.1, 0.15, 0.2]), "60 rpm": ([0.8, 0.9, 1.0],
                                                                        [0.2, 0.3, 0.35])}
    for kind in ("line", "marker"):
        fg.plot_curves(curves, tmp_path / "c.png", "sphericity", "M_r (1/s)", kind=kind)
        read_png(only(tmp_path, "c.png"))
    with pytest.raises(ValueError, match="kind"):
        fg.plot_curves(curves, tmp_path / "c.png", "x", "y", kind="bar")
    with pytest.raises(ValueError, match="length"):
        fg.plot_series(t, {"bad": t[:-1]}, tmp_path / "s.png", ylabel="y")
    with pytest.raises(ValueError, match="non-empty dict"):
        fg.plot_force_pdf({}, tmp_path / "p.png")
    only(tmp_path, "c.png")


def test_failed_save_leaves_old_file_and_no_temporary(tmp_path, monkeypatch):
    t = np.linspace(0, 1, 10)
    target = fg.plot_series(t, {"a": t}, tmp_path / "s.png", ylabel="y")
    before = target.read_bytes()

    def broken(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        fg.plot_series(t, {"b": -t}, target, ylabel="y")
    assert only(tmp_path, "s.png").read_bytes() == before


def test_creates_missing_folder(tmp_path):
    t = np.linspace(0, 1, 10)
    path = fg.plot_series(t, {"a": t}, tmp_path / "analysis" / "s.png", ylabel="y")
    read_png(only(tmp_path / "analysis", "s.png"))
    assert path.parent.name == "analysis"


# --------------------------------------------------------------------------- body outlines

from pathlib import Path  # noqa: E402

from matplotlib import colormaps  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from lsdem.analysis import bodies as bd  # noqa: E402
from lsdem.analysis import scene  # noqa: E402
from shtools.io import load_shape  # noqa: E402
from shtools.levelset import star_inside  # noqa: E402
from shtools.mesh import radial_mesh  # noqa: E402
from shtools.shape import Ellipsoid  # noqa: E402

SEMI = np.array([3e-3, 2e-3, 1.2e-3])
CONCAVE = Path(__file__).resolve().parents[2] / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"


def shoelace(polygon):
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def wxyz(rotation):
    x, y, z, w = rotation.as_quat()
    return np.array([w, x, y, z])


def ellipsoid_section_area(semi, rotation, height):
    """Area of the section of x^T A x <= 1 (A = diag(semi^-2), body frame) by the world plane z = 0
    with the body centre at z = height: pi (1 - h^2 / nAn) / sqrt(det A nAn), n = R^T e_z, h = -height."""
    normal = rotation.as_matrix()[2]
    nan = float(normal @ np.diag(semi ** 2) @ normal)
    return np.pi * (1.0 - height ** 2 / nan) / np.sqrt(np.prod(semi ** -2.0) * nan)


@pytest.fixture(scope="module")
def ellipsoid_mesh():
    mesh = radial_mesh(Ellipsoid(*SEMI), 5)
    return bd.BodyMesh.from_mesh(mesh.vertices, mesh.faces)


def test_ellipsoid_section_has_the_analytic_area_and_extent(ellipsoid_mesh):
    assert not ellipsoid_mesh.sphere and ellipsoid_mesh.bounding_radius == pytest.approx(SEMI[0])
    # Axis-aligned at height d: the ellipse of semi-axes a, b scaled by sqrt(1 - (d/c)^2).
    for d in (0.0, 0.4e-3, 0.9e-3):
        section = bd.section_by_plane([[0.01, -0.02, d]], [[1.0, 0, 0, 0]], [0], [2e-3], [ellipsoid_mesh])
        (body, polygon), = section.loops
        scale = np.sqrt(1 - (d / SEMI[2]) ** 2)
        assert body == 0
        assert shoelace(polygon) == pytest.approx(np.pi * SEMI[0] * SEMI[1] * scale ** 2, rel=3e-3)
        assert np.ptp(polygon[:, 0]) == pytest.approx(2 * SEMI[0] * scale, rel=1e-3)
        assert np.ptp(polygon[:, 1]) == pytest.approx(2 * SEMI[1] * scale, rel=2e-3)
        np.testing.assert_allclose(polygon.mean(axis=0), [0.01, -0.02], atol=2e-5)
    # Any pose: the analytic section of the tilted ellipsoid; outer loops run counter-clockwise.
    rotations = Rotation.random(12, random_state=4)
    heights = np.linspace(-0.8e-3, 0.8e-3, 12)
    position = np.column_stack([np.linspace(-0.04, 0.04, 12), np.zeros(12), heights])
    quaternion = np.array([wxyz(r) for r in rotations])
    section = bd.section_by_plane(position, quaternion, np.zeros(12, int), np.full(12, 2e-3), [ellipsoid_mesh])
    assert sorted(k for k, _ in section.loops) == list(range(12))
    for k, polygon in section.loops:
        assert shoelace(polygon) == pytest.approx(ellipsoid_section_area(SEMI, rotations[k], heights[k]), rel=1e-2)


def test_bodies_the_plane_misses_are_not_drawn(ellipsoid_mesh):
    position = [[0.0, 0.0, 3.1e-3], [0.01, 0.0, -1.5e-3], [0.02, 0.0, -3.1e-3]]
    section = bd.section_by_plane(position, np.tile([1.0, 0, 0, 0], (3, 1)), [0, 0, 0], np.full(3, 2e-3),
                                  [ellipsoid_mesh])
    assert [k for k, _ in section.loops] == []  # c = 1.2 mm: the middle one's bounding sphere meets z = 0, it does not
    section = bd.section_by_plane(position, np.tile([1.0, 0, 0, 0], (3, 1)), [0, 0, 0], np.full(3, 2e-3),
                                  [ellipsoid_mesh], plane_z=-1.0e-3)
    assert [k for k, _ in section.loops] == [1]


def test_concave_body_section_matches_its_star_test():
    """The S_r 0.80 body's section, against an independent count of plane points inside the shape."""
    shape = load_shape(CONCAVE)  # in m: 1.3 to 6.2 mm across
    mesh = radial_mesh(shape, 5)
    body = bd.BodyMesh.from_mesh(mesh.vertices, mesh.faces)
    radius_range = shape.check_star_shaped()
    rotation = Rotation.from_euler("zyx", [35.0, -20.0, 60.0], degrees=True)
    centre = np.array([0.012, 0.004, 0.3e-3])
    section = bd.section_by_plane([centre], [wxyz(rotation)], [0], [2e-3], [body])
    area = sum(shoelace(polygon) for _, polygon in section.loops)
    # Points of the plane z = 0 on a fine grid, moved into the shape's frame and tested against r(theta, phi).
    half = body.bounding_radius
    u = np.linspace(-half, half, 601)
    x, y = np.meshgrid(centre[0] + u, centre[1] + u, indexing="ij")
    plane = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    inside = star_inside(shape, rotation.inv().apply(plane - centre), radius_range)
    counted = inside.sum() * (u[1] - u[0]) ** 2
    assert area == pytest.approx(counted, rel=2e-3)
    # It is a concave outline, not a disc: well short of its convex hull.
    outline = np.concatenate([polygon for _, polygon in section.loops])
    assert area < 0.97 * ConvexHull(outline).volume


def test_sphere_sections_have_the_radius_of_their_slab():
    sphere = radial_mesh(Ellipsoid(1.0, 1.0, 1.0), 2)
    mesh = bd.BodyMesh.from_mesh(1.5e-3 * sphere.vertices, sphere.faces)
    assert mesh.sphere
    r = np.array([1.5e-3, 1.5e-3, 1.5e-3, 1.5e-3, 1.0e-3])
    offset = np.array([0.0, 0.6, 0.99, 1.01, -0.5]) * r
    position = np.column_stack([np.arange(5) * 0.01, np.zeros(5), 2e-3 + offset])
    section = bd.section_by_plane(position, np.tile([1.0, 0, 0, 0], (5, 1)), np.zeros(5, int), r, [mesh],
                                  plane_z=2e-3)
    assert not section.loops
    np.testing.assert_array_equal(section.circles[:, 0], [0, 1, 2, 4])
    cut = [0, 1, 2, 4]
    np.testing.assert_allclose(section.circles[:, 3], np.sqrt(r[cut] ** 2 - offset[cut] ** 2), rtol=1e-12)
    np.testing.assert_allclose(section.circles[:, 1:3], position[[0, 1, 2, 4], :2])


def pixel_axes(mask):
    """(major / minor, angle of the major axis in degrees) from the mask's second moments (image rows run down)."""
    rows, cols = np.nonzero(mask)
    xy = np.column_stack([cols, -rows]).astype(float)
    values, vectors = np.linalg.eigh(np.cov(xy.T))
    major = vectors[:, 1]
    return float(np.sqrt(values[1] / values[0])), float(np.degrees(np.arctan2(major[1], major[0]))) % 180.0


def test_snapshot_draws_the_section_of_the_mesh_not_a_disc(tmp_path):
    semi = np.array([9e-3, 3e-3, 3e-3])  # a 3:1 prolate body, long axis turned 30 deg from x
    mesh = radial_mesh(Ellipsoid(*semi), 4)
    body = bd.BodyMesh.from_mesh(mesh.vertices, mesh.faces)
    turn = Rotation.from_euler("z", 30.0, degrees=True)
    position = np.array([[-0.02, -0.02, 0.0], [0.03, -0.01, 1e-3]])
    quaternion = np.array([wxyz(turn), wxyz(turn)])
    image = read_png(fg.plot_snapshot(position, [0, 1], np.full(2, np.cbrt(np.prod(semi))), 0.05,
                                      tmp_path / "s.png", quaternion=quaternion, template=[0, 0], meshes=[body]))
    blue, red = colour_masks(image)
    ratio, angle = pixel_axes(blue)
    assert ratio == pytest.approx(3.0, rel=0.05) and angle == pytest.approx(30.0, abs=2.0)
    # The red body is cut 1 mm off its centre: sqrt(1 - 1/9) of the blue one's axes, so 8/9 of its area.
    assert red.sum() / blue.sum() == pytest.approx(8 / 9, rel=0.05)
    assert pixel_axes(red)[0] == pytest.approx(3.0, rel=0.05)


def test_velocity_field_uses_a_perceptually_uniform_colormap(tmp_path):
    pos, _, _ = bed(3000)
    vel = np.column_stack([-2.0 * pos[:, 1], 2.0 * pos[:, 0], np.zeros(len(pos))])
    image = read_png(fg.plot_velocity_field(ms.velocity_field(pos, vel, R, bins=12), R, tmp_path / "v.png"))
    rgb = image[..., :3].reshape(-1, 3).astype(float)
    coloured = rgb[np.ptp(rgb, axis=1) > 0.15]  # the map and its colour bar; greys are text and lines
    assert len(coloured) > 5000
    coloured = coloured[np.random.default_rng(0).choice(len(coloured), 4000, replace=False)]

    def share_on(name):
        lut = colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3]
        nearest = np.min(np.linalg.norm(coloured[:, None, :] - lut[None, :, :], axis=2), axis=1)
        return float(np.mean(nearest < 0.02))

    assert fg.SPEED_COLORMAP in ("viridis", "cividis")
    assert share_on(fg.SPEED_COLORMAP) > 0.95
    assert share_on("jet") < 0.5


def scene_bodies():
    mesh = radial_mesh(Ellipsoid(*SEMI), 3)
    body = bd.BodyMesh.from_mesh(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(2)
    position = np.column_stack([rng.uniform(-0.012, 0.012, 40), rng.uniform(-0.015, 0.0, 40),
                                rng.uniform(-0.004, 0.004, 40)])
    quaternion = np.array([wxyz(r) for r in Rotation.random(40, random_state=1)])
    return position, quaternion, (position[:, 0] > 0).astype(int), np.zeros(40, int), [body]


def test_3d_snapshot_writes_a_png_or_says_why_not(tmp_path):
    position, quaternion, species, template, meshes = scene_bodies()
    written, message = scene.snapshot_3d(tmp_path / "scene.png", position, quaternion, species, template, meshes,
                                         0.02, 0.01, title="t = 1 s")
    if written is None:  # no headless OpenGL here: one line that says so and how to get one
        assert message.startswith("3-D snapshot skipped: ") and "\n" not in message
        assert list(tmp_path.iterdir()) == []
        return
    assert message is None and written == tmp_path / "scene.png"
    blue, red = colour_pixels(read_png(only(tmp_path, "scene.png")))
    assert blue > 500 and red > 500


def test_3d_snapshot_failures_become_one_line(tmp_path, monkeypatch):
    position, quaternion, species, template, meshes = scene_bodies()
    # A render the child refuses: its one-line error is quoted.
    written, message = scene.snapshot_3d(tmp_path / "a.png", position, quaternion, species, template + 3, meshes,
                                         0.02, 0.01)
    assert written is None and message.startswith("3-D snapshot skipped: ValueError: template indices")
    # A renderer killed by a signal (what VTK does without any OpenGL): the install hint.
    import subprocess

    def crashed(command, **kwargs):
        return subprocess.CompletedProcess(command, -11, "", "WARN| libOSMesa not found\n")

    monkeypatch.setattr(scene.subprocess, "run", crashed)
    written, message = scene.snapshot_3d(tmp_path / "b.png", position, quaternion, species, template, meshes,
                                         0.02, 0.01)
    assert written is None and "SIGSEGV" in message and "libegl1" in message and "\n" not in message
    assert list(tmp_path.iterdir()) == []


def test_body_meshes_come_from_the_template_files(tmp_path):
    from shtools.template import build_template, save

    from lsdem.write.trajectory import template_record

    template = build_template(Ellipsoid(*SEMI), name="ell", mesh_level=2, distance_mesh_level=2,
                              cells_per_diameter=6, node_count=40)
    save(template, tmp_path / "template_0.h5")
    name, digest, vertices, faces, _ = template_record(template, file="template_0.h5")
    good = {"name": name, "content_hash": digest, "vertices": vertices, "faces": faces, "file": "template_0.h5"}
    parsed = dict(good, file="")
    stale = dict(good, content_hash="0" * 64)
    meshes, notes = bd.load_body_meshes(tmp_path, [good, parsed, stale])
    assert len(meshes[0].vertices) == 2562 and len(meshes[0].faces) == 5120  # re-meshed at DRAWING_LEVEL 4
    assert len(meshes[1].vertices) == len(vertices) == len(meshes[2].vertices)  # the trajectory's own mesh
    assert len(notes) == 1 and "template 2" in notes[0] and "content hash" in notes[0]
    # The fine mesh's section is the analytic one; the coarse one is a cruder inscribed polygon.
    exact = np.pi * SEMI[0] * SEMI[1]
    fine = bd.section_by_plane([[0, 0, 0]], [[1.0, 0, 0, 0]], [0], [1e-3], meshes[:1]).loops[0][1]
    assert shoelace(fine) == pytest.approx(exact, rel=5e-3)
