"""Multisphere (clump) fits: exact bodies, convergence with K, union integration, files, CLI.

Bodies are meshed at icosphere level 4 and voxelised at 24 to 32 voxels along
their longest side, with a 48-voxel Dice grid, so that the whole module runs
in well under a minute; the figures the project reports are measured at the
default resolutions (see the issue note), not here.
"""

import json
import math

import numpy as np
import pytest

from clicall import call_main
from shtools import cli, multisphere as ms, multisphere_kernels as kernels
from shtools.errors import ShapeFileError
from shtools.massprops import quadrature_properties
from shtools.shape import Ellipsoid, sphere

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MESH_LEVEL = 4
EVAL = 48
METHODS = ("edt", "surface")


@pytest.fixture(scope="module")
def sphere_body():
    return ms.as_body(sphere(1e-3), mesh_level=MESH_LEVEL)


@pytest.fixture(scope="module")
def dumbbell_body():
    return ms.as_body(ms.Dumbbell(1e-3, 1.2e-3), mesh_level=MESH_LEVEL)


@pytest.fixture(scope="module")
def capsule_body():
    return ms.as_body(ms.Capsule(0.5e-3, 2e-3), mesh_level=MESH_LEVEL)


@pytest.fixture(scope="module")
def ellipsoid_body():
    """The paper's Section 4.1 ellipsoid, semi-axes 2.5, 2.5, 5 mm."""
    return ms.as_body(Ellipsoid(2.5e-3, 2.5e-3, 5e-3), mesh_level=MESH_LEVEL)


def _fit(body, k, method, resolution=32, **options):
    return ms.fit_clump(body, k, method=method, resolution=resolution, eval_resolution=EVAL, **options)


# --------------------------------------------------------------------------
# analytic bodies
# --------------------------------------------------------------------------

@pytest.mark.parametrize("shape", [ms.Capsule(0.5e-3, 2e-3), ms.Dumbbell(1e-3, 1.2e-3)], ids=["capsule", "dumbbell"])
def test_analytic_bodies_mass_properties_match_quadrature(shape):
    """The closed forms agree with surface quadrature of r(theta) (which converges
    only algebraically here, because of the curvature jumps and the crease)."""
    exact = shape.mass_properties()
    quad = quadrature_properties(shape, n_theta=800)
    assert exact.volume == pytest.approx(quad.volume, rel=1e-4)
    assert exact.surface_area == pytest.approx(quad.surface_area, rel=1e-3)
    np.testing.assert_allclose(exact.principal_moments, quad.principal_moments, rtol=1e-4)
    shape.check_star_shaped()


def test_dumbbell_volume_is_two_spheres_less_the_lens():
    r, d = 1e-3, 1.2e-3
    expected = 2 * 4 / 3 * math.pi * r**3 - ms.lens_volume(r, r, d)
    assert ms.Dumbbell(r, d).mass_properties().volume == pytest.approx(expected, rel=1e-12)
    capsule = ms.Capsule(0.5e-3, 2e-3)
    assert capsule.mass_properties().volume == pytest.approx(math.pi * 0.25e-6 * 2e-3 + 4 / 3 * math.pi * 0.125e-9,
                                                             rel=1e-12)


# --------------------------------------------------------------------------
# fits of bodies a clump can represent exactly
# --------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_sphere_gives_one_sphere(sphere_body, method):
    resolution = 24
    clump = _fit(sphere_body, 1, method, resolution=resolution)
    voxel = 2e-3 / resolution
    assert clump.count == 1
    assert abs(clump.radii[0] - 1e-3) <= voxel
    assert np.linalg.norm(clump.centers[0]) <= voxel
    if method == "surface":  # exact normals and surface points: the tangent sphere is the sphere
        assert clump.radii[0] == pytest.approx(1e-3, rel=1e-9)
    report = clump.report
    assert report["dice"] > 0.99
    assert abs(report["volume_error"]) < 0.01
    assert report["surface_deviation_max"] < voxel / 2e-3


@pytest.mark.parametrize("method", METHODS)
def test_dumbbell_is_recovered_by_two_spheres(dumbbell_body, method):
    clump = _fit(dumbbell_body, 2, method, resolution=24)
    voxel = 3.2e-3 / 24
    report = clump.report
    assert report["dice"] > 0.99
    assert abs(report["volume_error"]) < 0.01
    assert report["surface_deviation_max"] < 0.01
    # in the principal frame the long axis is x (smallest moment first)
    order = np.argsort(clump.centers[:, 0])
    np.testing.assert_allclose(clump.centers[order, 0], [-0.6e-3, 0.6e-3], atol=voxel)
    np.testing.assert_allclose(clump.radii, 1e-3, atol=voxel)


@pytest.mark.parametrize("method", METHODS)
def test_capsule_is_recovered_with_few_spheres(capsule_body, method):
    report = _fit(capsule_body, 8, method).report
    assert report["dice"] > 0.95
    assert -0.08 < report["volume_error"] <= 0.005  # spheres sit inside: the union is a little short
    assert report["surface_deviation_mean"] < 0.02


@pytest.mark.parametrize("method", METHODS)
def test_ellipsoid_errors_fall_as_spheres_are_added(ellipsoid_body, method):
    reports = [_fit(ellipsoid_body, k, method).report for k in (1, 4, 16)]
    dice = [r["dice"] for r in reports]
    mean = [r["surface_deviation_mean"] for r in reports]
    worst = [r["surface_deviation_max"] for r in reports]
    volume = [abs(r["volume_error"]) for r in reports]
    assert dice[0] < dice[1] < dice[2]
    assert mean[0] > mean[1] > mean[2]
    assert worst[0] > worst[1] > worst[2]
    assert volume[0] > volume[1] > volume[2]
    # one sphere is the inscribed ball of radius 2.5 mm: half the volume
    assert reports[0]["volume_error"] == pytest.approx(-0.5, abs=0.02)
    assert dice[2] > 0.98 and volume[2] < 0.03


# --------------------------------------------------------------------------
# mass correction and report
# --------------------------------------------------------------------------

def test_density_correction_matches_the_mass(ellipsoid_body):
    clump = _fit(ellipsoid_body, 3, "edt")
    report = clump.report
    assert clump.mass_correction == "density" and clump.radius_scale == 1.0
    assert clump.density_scale > 1.0  # inscribed spheres: the union is lighter before correction
    assert report["mass_ratio"] == pytest.approx(1.0, rel=1e-9)
    assert report["mass_correction"]["mode"] == "density"
    assert clump.density_scale == pytest.approx(1.0 / (1.0 + report["volume_error"]), rel=1e-9)
    json.dumps(report)  # plain data
    for key in ("method", "spheres", "volume_error", "dice", "surface_deviation_mean", "surface_deviation_max",
                "inertia_body", "inertia_clump", "inertia_error", "mass_ratio", "fit_seconds"):
        assert key in report


def test_radius_correction_matches_the_mass(capsule_body):
    fitted = _fit(capsule_body, 3, "surface")
    scaled = _fit(capsule_body, 3, "surface", mass_correction="radii")
    assert scaled.density_scale == 1.0 and scaled.radius_scale > 1.0
    np.testing.assert_allclose(scaled.radii, fitted.radii * scaled.radius_scale, rtol=1e-12)
    np.testing.assert_array_equal(scaled.centers, fitted.centers)
    assert scaled.report["mass_ratio"] == pytest.approx(1.0, abs=1e-6)
    assert abs(scaled.report["volume_error"]) < 1e-6


def test_fit_rejects_bad_arguments(sphere_body):
    with pytest.raises(ValueError, match="spheres"):
        ms.fit_clump(sphere_body, 0)
    with pytest.raises(ValueError, match="method"):
        ms.fit_clump(sphere_body, 1, method="octree")
    with pytest.raises(ValueError, match="resolution"):
        ms.fit_clump(sphere_body, 1, resolution=4)
    with pytest.raises(ValueError, match="mass correction"):
        ms.fit_clump(sphere_body, 1, mass_correction="volume")
    with pytest.raises(TypeError):
        ms.as_body(42)


def test_template_and_file_inputs(tmp_path):
    """A ParticleTemplate (in memory or as .h5) fits like the shape it was built from."""
    from shtools import template as templates

    shape = Ellipsoid(1e-3, 1.2e-3, 2e-3)
    template = templates.build_template(shape, name="ell", mesh_level=MESH_LEVEL, cells_per_diameter=10,
                                        node_count=100, distance_mesh_level=3)
    templates.save(template, tmp_path / "ell.h5")
    body = ms.as_body(tmp_path / "ell.h5")
    assert body.name == "ell"
    assert body.volume == pytest.approx(template.volume)
    np.testing.assert_allclose(body.principal_moments, template.principal_moments)
    from_template = _fit(template, 4, "edt", resolution=24).report
    from_shape = _fit(shape, 4, "edt", resolution=24).report
    assert from_template["dice"] == pytest.approx(from_shape["dice"], abs=0.01)
    assert from_template["volume_error"] == pytest.approx(from_shape["volume_error"], abs=0.01)
    scaled = ms.as_body(template, diameter=2 * template.equivalent_diameter)
    assert scaled.volume == pytest.approx(8 * template.volume)
    assert scaled.inside(np.array([[1.9e-3, 0, 0]]))[0]  # the long axis is 4 mm long after scaling


# --------------------------------------------------------------------------
# union of spheres: integration and distance (exact cases)
# --------------------------------------------------------------------------

def _sphere_inertia(centers, radii):
    masses = 4 / 3 * np.pi * radii**3
    centroid = (masses[:, None] * centers).sum(axis=0) / masses.sum()
    inertia = np.zeros((3, 3))
    for c, r, m in zip(centers, radii, masses):
        d = c - centroid
        inertia += 0.4 * m * r**2 * np.eye(3) + m * (d @ d * np.eye(3) - np.outer(d, d))
    return masses.sum(), centroid, inertia


def test_union_properties_of_disjoint_spheres():
    centers = np.array([[-2e-3, 0.0, 0.0], [1.5e-3, 0.5e-3, 0.2e-3]])
    radii = np.array([1e-3, 0.7e-3])
    volume, centroid, inertia = _sphere_inertia(centers, radii)
    union = ms.union_properties(centers, radii, resolution=128)
    assert union["volume"] == pytest.approx(volume, rel=1e-3)
    np.testing.assert_allclose(union["centroid"], centroid, atol=1e-3 * 1e-3)
    np.testing.assert_allclose(union["inertia"], inertia, atol=2e-3 * np.abs(inertia).max())


@pytest.mark.parametrize("distance", [0.3e-3, 1.2e-3, 1.7e-3])
def test_union_properties_of_overlapping_spheres_count_the_lens_once(distance):
    centers = np.array([[0.0, 0.0, 0.0], [distance, 0.0, 0.0]])
    radii = np.array([1e-3, 0.8e-3])
    expected = 4 / 3 * np.pi * (radii**3).sum() - ms.lens_volume(1e-3, 0.8e-3, distance)
    assert ms.union_properties(centers, radii, resolution=128)["volume"] == pytest.approx(expected, rel=1e-3)


def test_lens_volume_limits():
    r1, r2 = 1.0, 0.6
    assert ms.lens_volume(r1, r2, 1.7) == 0.0
    assert ms.lens_volume(r1, r2, 0.3) == pytest.approx(4 / 3 * np.pi * r2**3)
    # continuous at both ends of the crossing range
    assert ms.lens_volume(r1, r2, 1.6 - 1e-9) == pytest.approx(0.0, abs=1e-8)
    assert ms.lens_volume(r1, r2, 0.4 + 1e-9) == pytest.approx(4 / 3 * np.pi * r2**3, rel=1e-7)


def test_union_distance_exact_cases():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(500, 3)) * 1e-3
    # one sphere: | |p - c| - r |
    c, r = np.array([[0.1e-3, -0.2e-3, 0.0]]), np.array([0.8e-3])
    np.testing.assert_allclose(ms.union_distance(points, c, r), np.abs(np.linalg.norm(points - c, axis=1) - r),
                               atol=1e-15)
    # two crossing spheres against a dense sampling of the union's boundary (an upper bound)
    centers = np.array([[-0.4e-3, 0.0, 0.0], [0.5e-3, 0.1e-3, 0.0]])
    radii = np.array([0.8e-3, 0.7e-3])
    u = rng.normal(size=(60000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    boundary = np.concatenate([c + q * u for c, q in zip(centers, radii)])
    gap = np.min(np.linalg.norm(boundary[:, None] - centers[None], axis=2) - radii[None], axis=1)
    boundary = boundary[gap > -1e-12]
    from scipy.spatial import cKDTree

    sampled = cKDTree(boundary).query(points)[0]
    ours = ms.union_distance(points, centers, radii)
    assert np.all(ours <= sampled + 1e-12)
    assert np.max(sampled - ours) < 2e-5  # the sampling's own spacing, ~1% of a radius


# --------------------------------------------------------------------------
# kernels against naive twins
# --------------------------------------------------------------------------

def test_tangent_radii_against_numpy():
    rng = np.random.default_rng(2)
    points = rng.normal(size=(300, 3))
    seeds = points[:20]
    normals = rng.normal(size=(20, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    radii = kernels.tangent_radii(seeds, normals, points, 1e3)
    for s, n, r in zip(seeds, normals, radii):
        v = points - s
        along = v @ n
        bounds = (v * v).sum(axis=1)[along < 0] / (-2 * along[along < 0])
        assert r == pytest.approx(min(bounds.min(), 1e3), rel=1e-12)
        centre = s - r * n
        assert np.all(np.linalg.norm(points - centre, axis=1) >= r * (1 - 1e-9))


def test_grid_kernels_against_numpy():
    rng = np.random.default_rng(3)
    centers = rng.normal(size=(4, 3))
    radii = rng.uniform(0.3, 0.9, 4)
    origin, spacing, counts = np.array([-2.5, -2.5, -2.5]), 0.25, np.array([21, 21, 21])
    axes = [origin[a] + spacing * np.arange(counts[a]) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    phi = np.min(np.linalg.norm(grid[..., None, :] - centers, axis=-1) - radii, axis=-1)
    np.testing.assert_array_equal(ms.union_mask(centers, radii, origin, spacing, counts), phi < 0)
    fractions = np.clip(0.5 - phi / spacing, 0, 1)
    np.testing.assert_allclose(ms.union_fractions(centers, radii, origin, spacing, counts), fractions, atol=1e-14)
    volume, first, _ = kernels.union_moments_grid(centers, radii, origin, spacing, counts)
    assert volume == pytest.approx(fractions.sum() * spacing**3, rel=1e-12)
    np.testing.assert_allclose(first, (fractions[..., None] * grid).sum(axis=(0, 1, 2)) * spacing**3, rtol=1e-10)
    # ball coverage gain and update
    target = rng.uniform(0, 1, tuple(counts))
    covered = rng.uniform(0, 1, tuple(counts)) * 0.5
    c, r = centers[0], radii[0]
    w = np.clip(0.5 - (np.linalg.norm(grid - c, axis=-1) - r) / spacing, 0, 1)
    naive = (np.minimum(target, np.maximum(covered, w)) - np.minimum(target, covered)).sum()
    assert kernels.ball_gain(target, covered, c, r, origin, spacing) == pytest.approx(naive, rel=1e-12)
    kernels.close_ball(covered, c, r, origin, spacing)
    assert np.all(covered >= w - 1e-15)


def test_greedy_cover_against_python():
    rng = np.random.default_rng(4)
    cover = rng.uniform(size=(30, 80)) < 0.2
    weights = rng.uniform(size=80)
    chosen = np.zeros(6, dtype=np.int64)
    picked = kernels.greedy_cover(cover, weights, 6, np.zeros(30, bool), np.ones(80, bool), chosen, 0)
    open_points, naive = np.ones(80, bool), []
    for _ in range(picked):
        gains = [(-1.0 if s in naive else float(weights[cover[s] & open_points].sum())) for s in range(30)]
        best = int(np.argmax(gains))
        naive.append(best)
        open_points &= ~cover[best]
    assert picked == 6 and chosen.tolist() == naive


# --------------------------------------------------------------------------
# clump files
# --------------------------------------------------------------------------

def test_write_read_round_trip(tmp_path):
    clump = ms.Clump(centers=np.array([[1e-3 / 3, -2e-4, 0.0], [-1.2345678901234567e-3, 5e-5, 7e-4]]),
                     radii=np.array([5e-4 / 7, 3.3e-4]), density_scale=1.0 / 0.87, mass_correction="density",
                     method="edt", name="S0.80_N10")
    path = tmp_path / "S0.80_N10_clump.xyzr"
    ms.write_clump(path, clump)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left behind
    text = path.read_text()
    assert text.startswith("#") and "# mass_correction: density" in text and "# spheres: 2" in text
    back = ms.read_clump(path)
    np.testing.assert_array_equal(back.centers, clump.centers)  # repr precision: exact
    np.testing.assert_array_equal(back.radii, clump.radii)
    assert back.density_scale == clump.density_scale and back.radius_scale == 1.0
    assert (back.method, back.name, back.mass_correction) == ("edt", "S0.80_N10", "density")


@pytest.mark.parametrize("body, message, line", [
    ("0 0 0 1e-3\n1e-3 0 1e-3\n", "expected 4 columns", 3),
    ("0 0 0 1e-3\n0 0 x 1e-3\n", "bad number", 3),
    ("0 0 0 -1e-3\n", "radius must be positive", 2),
    ("0 0 0 nan\n", "non-finite", 2),
])
def test_read_malformed_file_names_the_line(tmp_path, body, message, line):
    path = tmp_path / "bad.xyzr"
    path.write_text("# spheres: 2\n" + body)
    with pytest.raises(ShapeFileError, match=message) as caught:
        ms.read_clump(path)
    assert str(caught.value).startswith(f"{path}:{line}:")


def test_read_header_mismatch_and_empty(tmp_path):
    path = tmp_path / "few.xyzr"
    path.write_text("# spheres: 3\n0 0 0 1e-3\n")
    with pytest.raises(ShapeFileError, match=r"few.xyzr:1: header says 3 spheres"):
        ms.read_clump(path)
    path.write_text("# only comments\n")
    with pytest.raises(ShapeFileError, match="no spheres"):
        ms.read_clump(path)
    with pytest.raises(ShapeFileError, match="cannot read"):
        ms.read_clump(tmp_path / "missing.xyzr")


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------

def _call(capsys, *args):
    return call_main(capsys, "shtools", cli.main, args)


def test_cli_clump_writes_three_files(tmp_path, capsys):
    spec = tmp_path / "egg.v1.toml"  # a dot in the stem must survive
    spec.write_text('shape = "ellipsoid"\nsemi_axes = [1.0, 1.0, 2.0]\nunit = 1e-3\n')
    out = tmp_path / "out" / "nested"
    status, stdout, stderr = _call(capsys, "clump", spec, "--spheres", 3, "--method", "surface", "--out", out,
                                   "--resolution", 24, "--diameter", 3e-3)
    assert status == 0, stderr
    xyzr, report, picture = (out / f"egg.v1_clump.{s}" for s in ("xyzr", "json", "png"))
    assert picture.read_bytes()[:8] == PNG_SIGNATURE
    record = json.loads(report.read_text())
    assert record["method"] == "surface" and record["spheres"] == 3
    assert record["equivalent_diameter"] == pytest.approx(3e-3)
    clump = ms.read_clump(xyzr)
    assert clump.count == 3 and clump.density_scale == pytest.approx(record["mass_correction"]["density_scale"])
    assert "Dice" in stdout


@pytest.mark.parametrize("args, needle", [
    (["missing.anm", "--spheres", "3"], "no such file"),
    (["bad.anm", "--spheres", "3"], "bad.anm:1"),
    (["ok.toml", "--spheres", "0"], "--spheres"),
    (["ok.toml", "--spheres", "2", "--method", "octree"], "--method"),
    (["ok.toml", "--spheres", "2", "--resolution", "4"], "--resolution"),
])
def test_cli_clump_bad_input_exits_2_with_one_line(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.anm").write_text("0 0 not-a-number 0\n")
    (tmp_path / "ok.toml").write_text('shape = "sphere"\nradius = 1e-3\n')
    status, _, stderr = _call(capsys, "clump", *args, "--out", tmp_path / "out")
    assert status == 2
    assert len(stderr.strip().splitlines()) == 1 and needle in stderr
    assert not (tmp_path / "out").exists()
