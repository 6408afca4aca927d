"""shtools.massprops (and shtools.metrics): exact bodies, independent
quadrature, Garboczi's geometry table and mesh convergence."""

import json
import math

import numpy as np
import pytest

import naive
from shtools import harmonics, io, massprops, metrics
from shtools.shape import Ellipsoid, SHShape, sphere
from vcctl_table import assert_printed

PI = math.pi
VOXEL = 1e-5  # metres per voxel (0.01 mm) for Ottawa sand
ELLIPSOID = (2.5e-3, 2.5e-3, 5e-3)


def random_shape(rng, random_coefficients, degree=8, mean_radius=1e-3, roughness=0.08):
    coeffs = random_coefficients(rng, degree, decay=1.0) * roughness * mean_radius
    coeffs[0, 0] = math.sqrt(4 * PI) * mean_radius
    shape = SHShape(coeffs, "random")
    shape.check_star_shaped()
    return shape


def assert_frame(props):
    axes = props.principal_axes
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(props.principal_moments) >= 0)
    np.testing.assert_allclose(props.inertia @ axes, axes * props.principal_moments,
                               rtol=0, atol=1e-10 * props.principal_moments.max())
    np.testing.assert_allclose(props.inertia, props.inertia.T, rtol=0, atol=0)


# --------------------------------------------------------------------------
# exact bodies
# --------------------------------------------------------------------------

@pytest.mark.parametrize("radius", [2e-3, 0.37])
def test_sphere_is_exact(radius):
    props = massprops.quadrature_properties(sphere(radius))
    volume = 4 / 3 * PI * radius**3
    assert props.volume == pytest.approx(volume, rel=1e-13)
    assert props.surface_area == pytest.approx(4 * PI * radius**2, rel=1e-13)
    np.testing.assert_allclose(props.centroid, 0.0, atol=1e-15 * radius)
    np.testing.assert_allclose(props.inertia, 0.4 * volume * radius**2 * np.eye(3), rtol=0,
                               atol=1e-13 * volume * radius**2)
    assert props.sphericity == pytest.approx(1.0, abs=1e-12)
    assert props.equivalent_diameter == pytest.approx(2 * radius, rel=1e-13)
    assert props.bounding_radius == pytest.approx(radius, rel=1e-13)
    assert_frame(props)


def test_metrics_formulas():
    assert metrics.equivalent_diameter(PI / 6) == pytest.approx(1.0, rel=1e-15)
    assert metrics.sphericity(4 / 3 * PI, 4 * PI) == pytest.approx(1.0, rel=1e-15)
    # a cube of side 1: pi^(1/3) 6^(2/3) / 6
    assert metrics.sphericity(1.0, 6.0) == pytest.approx(0.8059959770082348, rel=1e-14)
    # Eq. (12) as written: S_A / S_p with S_A the area of the equal-volume sphere
    v, s = 3.0, 15.0
    assert metrics.sphericity(v, s) == pytest.approx(PI * metrics.equivalent_diameter(v) ** 2 / s, rel=1e-14)


@pytest.mark.parametrize("a, c", [(2.5e-3, 5e-3), (1.0, 1.7), (0.2, 3.0)])
def test_carlson_formula_against_prolate_closed_form(a, c):
    ell = Ellipsoid(a, a, c)
    assert ell.exact_surface_area() == pytest.approx(naive.prolate_spheroid_area(a, c), rel=1e-13)
    # the same body with the long axis along x
    assert Ellipsoid(c, a, a).exact_surface_area() == pytest.approx(naive.prolate_spheroid_area(a, c), rel=1e-13)


@pytest.mark.parametrize("a, c", [(5e-3, 2.5e-3), (1.0, 0.1)])
def test_carlson_formula_against_oblate_closed_form(a, c):
    assert Ellipsoid(a, a, c).exact_surface_area() == pytest.approx(naive.oblate_spheroid_area(a, c), rel=1e-13)


@pytest.mark.parametrize("axes", [(1.0, 2.0, 3.0), (2.5e-3, 4e-3, 1e-3), (1.0, 1.0, 1.0)])
def test_carlson_formula_against_direct_integration(axes):
    ell = Ellipsoid(*axes)
    assert ell.exact_surface_area() == pytest.approx(naive.ellipsoid_area_dblquad(*axes), rel=1e-10)
    assert ell.exact_volume() == pytest.approx(4 / 3 * PI * np.prod(axes), rel=1e-15)
    if len(set(axes)) == 1:
        assert ell.exact_surface_area() == pytest.approx(4 * PI * axes[0] ** 2, rel=1e-14)


def test_analytic_ellipsoid_properties():
    a, b, c = ELLIPSOID
    ell = Ellipsoid(a, b, c)
    props = massprops.quadrature_properties(ell)
    volume = 4 / 3 * PI * a * b * c
    assert props.volume == pytest.approx(volume, rel=1e-12)
    assert ell.exact_volume() == volume
    assert props.surface_area == pytest.approx(ell.exact_surface_area(), rel=1e-10)
    np.testing.assert_allclose(props.centroid, 0.0, atol=1e-15)
    expected = volume / 5 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(props.inertia, expected, rtol=0, atol=1e-12 * expected.max())
    # smallest moment about the long (z) axis
    assert props.principal_moments[0] == pytest.approx(volume / 5 * 2 * a * a, rel=1e-12)
    assert abs(props.principal_axes[2, 0]) == pytest.approx(1.0, abs=1e-12)
    assert props.bounding_radius == pytest.approx(c, rel=1e-6)
    assert_frame(props)


def test_ellipsoid_sh_fit_degree_16_matches_exact():
    ell = Ellipsoid(*ELLIPSOID)
    sh, residual = ell.to_sh(16)
    assert sh.degree == 16
    props = massprops.quadrature_properties(sh)
    area_error = props.surface_area / ell.exact_surface_area() - 1
    volume_error = props.volume / ell.exact_volume() - 1
    assert abs(area_error) < 1e-4
    assert abs(volume_error) < 1e-4
    assert residual["relative_rms"] < 1e-4
    # and the error does fall with the degree (the check can fail)
    coarse = massprops.quadrature_properties(ell.to_sh(4)[0])
    assert abs(coarse.surface_area / ell.exact_surface_area() - 1) > 10 * abs(area_error)


# --------------------------------------------------------------------------
# independent quadrature of a random shape
# --------------------------------------------------------------------------

def test_random_shape_against_simpson_quadrature(rng, random_coefficients):
    shape = random_shape(rng, random_coefficients, degree=8)
    props = massprops.quadrature_properties(shape)
    tt, pp, w = naive.sphere_grid(801, 48)
    r = naive.radius(shape.coeffs, tt, pp)
    assert np.max(np.abs(r.imag)) < 1e-15
    volume, first, second = naive.star_body_moments(r.real, tt, pp, w)
    centroid = first / volume
    inertia = naive.inertia_about(centroid, volume, first, second)
    assert props.volume == pytest.approx(volume, rel=1e-10)
    np.testing.assert_allclose(props.centroid, centroid, rtol=0, atol=1e-10 * 1e-3)
    np.testing.assert_allclose(props.inertia, inertia, rtol=0, atol=1e-10 * np.abs(inertia).max())
    # the shape is not trivially centred: the centroid test means something
    assert np.linalg.norm(centroid) > 1e-6
    assert_frame(props)


def test_random_shape_volume_by_scipy_dblquad(rng, random_coefficients):
    """V = integral of r^3/3 over the sphere by adaptive quadrature, with r from
    scipy's own sph_harm_y (polar angle first) summed over m = -n..n."""
    from scipy.integrate import dblquad
    from scipy.special import sph_harm_y

    shape = random_shape(rng, random_coefficients, degree=5)
    props = massprops.quadrature_properties(shape)
    labels = [(n, m) for n in range(shape.degree + 1) for m in range(-n, n + 1)]
    n_all = np.array([n for n, _ in labels])
    m_all = np.array([m for _, m in labels])
    a_all = np.array([naive.full_coefficient(shape.coeffs, n, m) for n, m in labels])

    def integrand(theta, phi):
        r = np.sum(a_all * sph_harm_y(n_all, m_all, theta, phi)).real
        return r**3 / 3 * math.sin(theta)

    volume, _ = dblquad(integrand, 0.0, 2 * PI, 0.0, PI, epsabs=0.0, epsrel=1e-10)
    assert props.volume == pytest.approx(volume, rel=1e-9)


def test_area_converges_with_quadrature_order(rng, random_coefficients):
    shape = random_shape(rng, random_coefficients, degree=8)
    default = massprops.quadrature_properties(shape)
    fine = massprops.quadrature_properties(shape, n_theta=240)
    assert default.surface_area == pytest.approx(fine.surface_area, rel=1e-12)
    assert default.volume == pytest.approx(fine.volume, rel=1e-13)


def test_shifted_sphere_centroid_is_the_shift():
    big_r = 2e-3
    shift = np.array([0.3e-3, -0.2e-3, 0.25e-3])
    coeffs, residual = harmonics.fit(naive.shifted_sphere_radius(shift, big_r), 24)
    assert residual["max"] < 1e-14
    props = massprops.quadrature_properties(SHShape(coeffs, "shifted sphere"))
    np.testing.assert_allclose(props.centroid, shift, rtol=0, atol=1e-12 * big_r)
    volume = 4 / 3 * PI * big_r**3
    assert props.volume == pytest.approx(volume, rel=1e-12)
    assert props.surface_area == pytest.approx(4 * PI * big_r**2, rel=1e-12)
    # inertia about the centroid, not about the expansion origin
    np.testing.assert_allclose(props.inertia, 0.4 * volume * big_r**2 * np.eye(3), rtol=0,
                               atol=1e-11 * volume * big_r**2)
    assert props.bounding_radius == pytest.approx(big_r, rel=1e-6)
    assert props.sphericity == pytest.approx(1.0, abs=1e-11)


def test_rotation_about_z_rotates_the_properties(rng, random_coefficients):
    """A_nm -> A_nm e^{-i m alpha} turns the body by alpha about z."""
    shape = random_shape(rng, random_coefficients, degree=7)
    alpha = 0.7
    m = np.arange(shape.degree + 1)
    turned = SHShape(shape.coeffs * np.exp(-1j * m * alpha)[None, :], "turned")
    rot = np.array([[math.cos(alpha), -math.sin(alpha), 0], [math.sin(alpha), math.cos(alpha), 0], [0, 0, 1]])
    p0 = massprops.quadrature_properties(shape)
    p1 = massprops.quadrature_properties(turned)
    assert p1.volume == pytest.approx(p0.volume, rel=1e-13)
    assert p1.surface_area == pytest.approx(p0.surface_area, rel=1e-12)
    np.testing.assert_allclose(p1.centroid, rot @ p0.centroid, rtol=0, atol=1e-13 * 1e-3)
    np.testing.assert_allclose(p1.inertia, rot @ p0.inertia @ rot.T, rtol=0, atol=1e-12 * p0.principal_moments.max())
    np.testing.assert_allclose(p1.principal_moments, p0.principal_moments, rtol=1e-11)
    assert p1.bounding_radius == pytest.approx(p0.bounding_radius, rel=1e-6)
    # each principal axis turns with the body (up to its sign)
    dots = np.abs(np.sum(p1.principal_axes * (rot @ p0.principal_axes), axis=0))
    np.testing.assert_allclose(dots, 1.0, atol=1e-8)


def test_scaled_properties_match_a_scaled_shape(rng, random_coefficients):
    shape = random_shape(rng, random_coefficients, degree=6)
    props = massprops.quadrature_properties(shape)
    factor = 3.5
    direct = massprops.quadrature_properties(shape.scaled(factor))
    scaled = props.scaled(factor)
    assert scaled.volume == pytest.approx(direct.volume, rel=1e-13)
    assert scaled.surface_area == pytest.approx(direct.surface_area, rel=1e-13)
    np.testing.assert_allclose(scaled.centroid, direct.centroid, rtol=1e-12)
    np.testing.assert_allclose(scaled.inertia, direct.inertia, rtol=0, atol=1e-12 * direct.principal_moments.max())
    np.testing.assert_allclose(scaled.principal_axes, direct.principal_axes, atol=1e-10)
    assert scaled.bounding_radius == pytest.approx(direct.bounding_radius, rel=1e-9)


def test_bounding_radius_is_not_a_sampled_underestimate(rng, random_coefficients):
    shape = random_shape(rng, random_coefficients, degree=8)
    props = massprops.quadrature_properties(shape)
    theta = np.arccos(rng.uniform(-1, 1, 200000))
    phi = rng.uniform(0, 2 * PI, 200000)
    points = shape.radius(theta, phi)[:, None] * harmonics.directions(theta, phi)
    sampled = np.linalg.norm(points - props.centroid, axis=1).max()
    assert props.bounding_radius >= sampled * (1 - 1e-9)
    assert props.bounding_radius <= sampled * (1 + 1e-3)


def test_as_dict_is_json_ready():
    props = massprops.quadrature_properties(Ellipsoid(*ELLIPSOID))
    data = json.loads(json.dumps(props.as_dict()))
    assert data["volume"] == props.volume
    assert data["sphericity"] == pytest.approx(props.sphericity)
    assert data["equivalent_diameter"] == pytest.approx(props.equivalent_diameter)
    assert np.array(data["principal_axes"]).shape == (3, 3)


# --------------------------------------------------------------------------
# Garboczi's geometry table
# --------------------------------------------------------------------------

def itrace_about_origin(props):
    """Trace of the inertia about the expansion origin over that of the equal-volume sphere."""
    c = props.centroid
    trace = np.trace(props.inertia) + 2 * props.volume * float(c @ c)
    r_eq = props.equivalent_diameter / 2
    return trace / (3 * 0.4 * props.volume * r_eq**2)


@pytest.mark.parametrize("particle", ["20001", "20097", "20002"])
def test_garboczi_table_is_reproduced(particle, geometry_table, vcctl_file):
    name = f"Ottawa-sand-anm-{particle}.dat"
    row = geometry_table[name]
    nnn = int(row["Nnn"])
    shape = io.read_anm(vcctl_file(name), unit=VOXEL).truncated(nnn)
    assert shape.degree == nnn
    props = massprops.quadrature_properties(shape)
    mm = 1e3
    assert_printed(props.volume * mm**3, row["volume"], "volume mm^3")
    assert_printed(props.surface_area * mm**2, row["surf._area"], "surface area mm^2")
    assert_printed(1 / props.sphericity, row["norm_surf_area"], "norm_surf_area")
    assert_printed(props.equivalent_diameter * mm, row["Equiv._sph._diam."], "equivalent diameter mm")
    assert_printed(itrace_about_origin(props), row["Itrace"], "Itrace")
    # The bounding-box columns are in the expansion frame (origin, not centroid).
    # The table's box is a little smaller than the true one (up to ~0.01 mm:
    # apparently sampled on a coarse grid), so only containment and closeness
    # are checked here.
    theta, phi, _ = harmonics.gauss_grid(400)
    r = shape.radius_grid(theta, phi)
    points = r[..., None] * harmonics.directions(*np.meshgrid(theta, phi, indexing="ij"))
    for k, axis in enumerate("xyz"):
        lo, hi = points[..., k].min() * mm, points[..., k].max() * mm
        table_lo, table_hi = float(row[f"{axis}low"]), float(row[f"{axis}hi"])
        assert lo <= table_lo + 1e-4 and hi >= table_hi - 1e-4, (axis, lo, hi, table_lo, table_hi)
        assert table_lo - lo < 0.015 and hi - table_hi < 0.015, (axis, lo, hi, table_lo, table_hi)


def test_garboczi_table_conventions_are_discriminating(geometry_table, vcctl_file):
    """The checks above can fail: all 30 degrees, or Itrace about the centroid,
    do not reproduce the printed values for particle 20097."""
    name = "Ottawa-sand-anm-20097.dat"
    row = geometry_table[name]
    full = massprops.quadrature_properties(io.read_anm(vcctl_file(name), unit=VOXEL))
    assert abs(full.volume * 1e9 - float(row["volume"])) > 1e-3
    props = massprops.quadrature_properties(io.read_anm(vcctl_file(name), unit=VOXEL).truncated(int(row["Nnn"])))
    about_centroid = np.trace(props.inertia) / (3 * 0.4 * props.volume * (props.equivalent_diameter / 2) ** 2)
    assert round(about_centroid, 3) != float(row["Itrace"])
    assert round(itrace_about_origin(props), 3) == float(row["Itrace"])


# --------------------------------------------------------------------------
# triangle meshes converge to the quadrature values
# --------------------------------------------------------------------------

LEVELS = (2, 3, 4, 5)


@pytest.mark.parametrize("body", ["sphere", "ellipsoid N=8"])
def test_mesh_properties_converge_to_quadrature(body):
    shape = sphere(2e-3) if body == "sphere" else Ellipsoid(*ELLIPSOID).to_sh(8)[0]
    rows = massprops.mesh_convergence(shape, levels=LEVELS)
    assert [row["level"] for row in rows] == list(LEVELS)
    assert [row["vertices"] for row in rows] == [10 * 4**level + 2 for level in LEVELS]
    for key in ("volume_error", "area_error", "inertia_error"):
        errors = np.abs([row[key] for row in rows])
        ratios = errors[:-1] / errors[1:]
        assert np.all((ratios > 3.5) & (ratios < 4.5)), (key, errors)
    level5 = rows[-1]
    assert abs(level5["volume_error"]) < 1e-3 and abs(level5["area_error"]) < 1e-3
    # inscribed polyhedron: smaller than the smooth body
    assert level5["volume_error"] < 0 and level5["area_error"] < 0
    if body == "sphere":
        assert level5["inertia_error"] < 1e-3
    else:
        assert level5["inertia_error"] < 2.5e-3


def test_mesh_properties_of_a_fine_mesh(rng, random_coefficients):
    from shtools.mesh import radial_mesh

    shape = random_shape(rng, random_coefficients, degree=6)
    ref = massprops.quadrature_properties(shape)
    props = massprops.mesh_properties(radial_mesh(shape, 5))
    assert props.volume == pytest.approx(ref.volume, rel=1e-3)
    assert props.surface_area == pytest.approx(ref.surface_area, rel=1e-3)
    np.testing.assert_allclose(props.centroid, ref.centroid, rtol=0, atol=1e-3 * 1e-3)
    np.testing.assert_allclose(props.inertia, ref.inertia, rtol=0, atol=3e-3 * ref.principal_moments.max())
    assert props.bounding_radius == pytest.approx(ref.bounding_radius, rel=1e-3)
    assert_frame(props)
