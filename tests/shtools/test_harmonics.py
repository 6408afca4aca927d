"""shtools.harmonics (and its kernels) against pyshtools, hand-computed
harmonics and the naive Eq. (1)-(4) implementation in tests/naive.py."""

import math

import numpy as np
import pytest
from scipy.special import sph_harm_y

import naive
from shtools import harmonics
from shtools.shape import Ellipsoid

import pyshtools  # a test dependency: if it is missing the tests must fail, not skip

SQ = math.sqrt
PI = math.pi


def sample_angles(rng, count, near_poles=True):
    """Random directions plus the poles, the seam phi = 0 and phi near 2 pi.

    near_poles adds theta = 1e-9 and pi - 1e-9. pyshtools loses accuracy there
    (about 1e-16 / theta absolute: it takes sin(theta) from cos(theta)), so the
    pyshtools comparisons leave them out and the naive comparison keeps them.
    """
    theta = [0.0, PI, PI / 2, 0.3]
    phi = [0.0, 1.0, 0.0, 2 * PI - 1e-9]
    if near_poles:
        theta += [1e-9, PI - 1e-9]
        phi += [2.0, 2 * PI - 1e-9]
    theta = np.concatenate([theta, np.arccos(rng.uniform(-1, 1, count))])
    phi = np.concatenate([phi, rng.uniform(0, 2 * PI, count)])
    return theta, phi


def to_cilm(coeffs):
    """pyshtools' complex cilm (2, N+1, N+1): [0, n, m] = A_nm, [1, n, m] = A_n,-m."""
    degree = coeffs.shape[0] - 1
    cilm = np.zeros((2, degree + 1, degree + 1), dtype=complex)
    cilm[0] = coeffs
    sign = (-1.0) ** np.arange(degree + 1)
    cilm[1] = np.tril(sign[None, :] * np.conj(coeffs))
    return cilm


def rms_radius(coeffs):
    """RMS of r over the sphere by Parseval: sum over all (n, m), m from -n to n, of |A_nm|^2 / 4 pi."""
    weight = np.where(np.arange(coeffs.shape[0]) == 0, 1.0, 2.0)[None, :]
    return math.sqrt(np.sum(weight * np.abs(coeffs) ** 2) / (4 * PI))


def pyshtools_radius(coeffs, theta, phi):
    clm = pyshtools.SHCoeffs.from_array(to_cilm(coeffs), normalization="ortho", csphase=-1)
    assert clm.kind == "complex"
    return np.asarray(clm.expand(lat=90.0 - np.degrees(theta), lon=np.degrees(phi)))


# --------------------------------------------------------------------------
# the naive reference itself
# --------------------------------------------------------------------------

def test_naive_harmonics_match_scipy_sph_harm_y():
    theta = np.linspace(0.0, PI, 13)
    phi = np.linspace(-1.0, 7.0, 13)
    worst = 0.0
    for n in range(13):
        for m in range(-n, n + 1):
            # sph_harm_y takes the polar angle first
            worst = max(worst, float(np.max(np.abs(naive.sph_harm(n, m, theta, phi) - sph_harm_y(n, m, theta, phi)))))
    assert worst < 1e-12


# --------------------------------------------------------------------------
# hand-computed low degrees: values and derivatives
# --------------------------------------------------------------------------

def single(degree, n, m, value):
    c = np.zeros((degree + 1, degree + 1), dtype=complex)
    c[n, m] = value
    return c


T = np.array([0.0, 0.2, 0.7, 1.3, PI / 2, 2.1, 2.9, PI])
P = np.array([0.0, 0.4, 1.9, 3.0, 3.5, 4.4, 5.8, 6.1])

HAND = {
    # (n, m, A_nm): (r, dr/dtheta, dr/dphi) of the real surface sum_{+-m} A Y
    "Y00": (0, 0, 1.0, lambda t, p: (np.full_like(t, 1 / SQ(4 * PI)), 0 * t, 0 * t)),
    "Y10": (1, 0, 1.0, lambda t, p: (SQ(3 / (4 * PI)) * np.cos(t), -SQ(3 / (4 * PI)) * np.sin(t), 0 * t)),
    # A_11 Y_11 + A_1,-1 Y_1,-1 = 2 Re(A_11 Y_11), Y_11 = -sqrt(3/8pi) sin(t) e^{i p}
    "Y11 real": (1, 1, 1.0, lambda t, p: (-2 * SQ(3 / (8 * PI)) * np.sin(t) * np.cos(p),
                                          -2 * SQ(3 / (8 * PI)) * np.cos(t) * np.cos(p),
                                          2 * SQ(3 / (8 * PI)) * np.sin(t) * np.sin(p))),
    "Y11 imag": (1, 1, 1j, lambda t, p: (2 * SQ(3 / (8 * PI)) * np.sin(t) * np.sin(p),
                                         2 * SQ(3 / (8 * PI)) * np.cos(t) * np.sin(p),
                                         2 * SQ(3 / (8 * PI)) * np.sin(t) * np.cos(p))),
    # Y_20 = sqrt(5/16pi) (3 cos^2 t - 1)
    "Y20": (2, 0, 1.0, lambda t, p: (SQ(5 / (16 * PI)) * (3 * np.cos(t) ** 2 - 1),
                                     -6 * SQ(5 / (16 * PI)) * np.cos(t) * np.sin(t), 0 * t)),
    # Y_21 = -sqrt(15/8pi) sin t cos t e^{ip}; A = 2 - 1j
    "Y21": (2, 1, 2 - 1j, lambda t, p: (
        -2 * SQ(15 / (8 * PI)) * np.sin(t) * np.cos(t) * (2 * np.cos(p) + np.sin(p)),
        -2 * SQ(15 / (8 * PI)) * np.cos(2 * t) * (2 * np.cos(p) + np.sin(p)),
        -2 * SQ(15 / (8 * PI)) * np.sin(t) * np.cos(t) * (-2 * np.sin(p) + np.cos(p)))),
    # Y_22 = 1/4 sqrt(15/2pi) sin^2 t e^{2ip}; A = 0.5 + 1.5j
    "Y22": (2, 2, 0.5 + 1.5j, lambda t, p: (
        0.5 * SQ(15 / (2 * PI)) * np.sin(t) ** 2 * (0.5 * np.cos(2 * p) - 1.5 * np.sin(2 * p)),
        0.5 * SQ(15 / (2 * PI)) * 2 * np.sin(t) * np.cos(t) * (0.5 * np.cos(2 * p) - 1.5 * np.sin(2 * p)),
        0.5 * SQ(15 / (2 * PI)) * np.sin(t) ** 2 * (-np.sin(2 * p) - 3 * np.cos(2 * p)))),
}


@pytest.mark.parametrize("case", sorted(HAND))
@pytest.mark.parametrize("degree_pad", [0, 3])
def test_hand_computed_low_degree(case, degree_pad):
    n, m, value, exact = HAND[case]
    coeffs = single(n + degree_pad, n, m, value)
    r, r_t, r_p = harmonics.evaluate(coeffs, T, P, derivatives=True)
    e, e_t, e_p = exact(T, P)
    np.testing.assert_allclose(r, e, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r_t, e_t, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r_p, e_p, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(harmonics.evaluate(coeffs, T, P), r)


# --------------------------------------------------------------------------
# pyshtools cross-check
# --------------------------------------------------------------------------

@pytest.mark.parametrize("degree", [0, 1, 2, 5, 12, 21, 30])
@pytest.mark.parametrize("decay", [0.0, 1.5])
def test_evaluate_matches_pyshtools(degree, decay, rng, random_coefficients):
    coeffs = random_coefficients(rng, degree, decay=decay)
    theta, phi = sample_angles(rng, 400, near_poles=False)
    ours = harmonics.evaluate(coeffs, theta, phi)
    ref = pyshtools_radius(coeffs, theta, phi)
    # the reality condition makes pyshtools' sum real too
    scale = rms_radius(coeffs)  # rms of r over the sphere
    assert np.max(np.abs(ref.imag)) <= 1e-12 * scale
    assert np.max(np.abs(ours - ref.real)) / scale < 1e-10


def test_garboczi_particle_matches_pyshtools_pointwise(vcctl_file, rng):
    from shtools import io

    coeffs = io.read_anm(vcctl_file("Ottawa-sand-anm-20001.dat")).coeffs
    theta, phi = sample_angles(rng, 2000, near_poles=False)
    ours = harmonics.evaluate(coeffs, theta, phi)
    ref = pyshtools_radius(coeffs, theta, phi).real
    assert np.all(ours > 0)
    assert np.max(np.abs(ours / ref - 1.0)) < 1e-10


# --------------------------------------------------------------------------
# against the naive Eq. (1)-(4) sum: values and derivatives
# --------------------------------------------------------------------------

@pytest.mark.parametrize("degree", [1, 4, 9])
def test_evaluate_and_derivatives_match_naive(degree, rng, random_coefficients):
    coeffs = random_coefficients(rng, degree, decay=0.5)
    theta, phi = sample_angles(rng, 60)
    r, r_t, r_p = harmonics.evaluate(coeffs, theta, phi, derivatives=True)
    ref = naive.radius(coeffs, theta, phi)
    scale = rms_radius(coeffs)
    assert np.max(np.abs(ref.imag)) < 1e-13 * scale
    assert np.max(np.abs(r - ref.real)) < 1e-13 * scale * (degree + 1)
    ref_t, ref_p = naive.radius_derivatives(coeffs, theta, phi)
    tol = 1e-9 * scale * (degree + 1)
    assert np.max(np.abs(r_t - ref_t)) < tol
    assert np.max(np.abs(r_p - ref_p)) < tol


def test_derivatives_of_a_garboczi_shape_match_finite_differences(vcctl_file, rng):
    from shtools import io

    coeffs = io.read_anm(vcctl_file("Ottawa-sand-anm-20097.dat")).coeffs
    theta = np.arccos(rng.uniform(-0.99, 0.99, 50))
    phi = rng.uniform(0, 2 * PI, 50)
    r, r_t, r_p = harmonics.evaluate(coeffs, theta, phi, derivatives=True)
    h = 1e-5
    fd_t = (harmonics.evaluate(coeffs, theta + h, phi) - harmonics.evaluate(coeffs, theta - h, phi)) / (2 * h)
    fd_p = (harmonics.evaluate(coeffs, theta, phi + h) - harmonics.evaluate(coeffs, theta, phi - h)) / (2 * h)
    # O(h^2 r''') with r''' up to ~N^3 |A|: a few 1e-6 of r
    assert np.max(np.abs(r_t - fd_t)) < 1e-5 * r.mean()
    assert np.max(np.abs(r_p - fd_p)) < 1e-5 * r.mean()


def test_evaluate_broadcasts_and_keeps_shape(rng, random_coefficients):
    coeffs = random_coefficients(rng, 4)
    theta = np.linspace(0.1, 3.0, 5)[:, None]
    phi = np.linspace(0.0, 6.0, 7)[None, :]
    r, r_t, r_p = harmonics.evaluate(coeffs, theta, phi, derivatives=True)
    assert r.shape == r_t.shape == r_p.shape == (5, 7)
    tt, pp = np.broadcast_arrays(theta, phi)
    np.testing.assert_array_equal(r, harmonics.evaluate(coeffs, tt.copy(), pp.copy()))
    assert np.shape(harmonics.evaluate(coeffs, 0.5, 0.25)) == ()
    assert harmonics.evaluate(coeffs, 0.5, 0.25) == pytest.approx(float(naive.radius(coeffs, 0.5, 0.25).real), abs=1e-13)


def test_polar_angle_outside_zero_pi_is_the_reflected_direction(rng, random_coefficients):
    """theta -> -theta is the same direction as (theta, phi + pi)."""
    coeffs = random_coefficients(rng, 7)
    theta = rng.uniform(0.05, PI - 0.05, 40)
    phi = rng.uniform(0, 2 * PI, 40)
    r, r_t, r_p = harmonics.evaluate(coeffs, theta, phi + PI, derivatives=True)
    s, s_t, s_p = harmonics.evaluate(coeffs, -theta, phi, derivatives=True)
    np.testing.assert_allclose(s, r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s_t, -r_t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s_p, r_p, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------
# validation of coefficient arrays
# --------------------------------------------------------------------------

@pytest.mark.parametrize("bad, fragment", [
    (np.zeros((2, 3), complex), "square"),
    (np.zeros((0, 0), complex), "square"),
    (np.zeros(3, complex), "square"),
    (np.array([[1.0, 0.0], [np.nan, 0.0]]), "non-finite"),
    (np.array([[1.0, 0.0], [np.inf, 0.0]]), "non-finite"),
    (np.array([[1.0, 0.5], [0.0, 0.0]]), "m > n"),
    (np.array([[1.0, 0.0], [0.3j, 0.0]]), "real"),
])
def test_validate_coefficients_rejects(bad, fragment):
    with pytest.raises(ValueError, match=fragment):
        harmonics.validate_coefficients(bad)
    with pytest.raises(ValueError):
        harmonics.evaluate(bad, 0.1, 0.2)


# --------------------------------------------------------------------------
# quadrature, projection, fitting
# --------------------------------------------------------------------------

def test_gauss_grid_integrates_harmonic_products_exactly():
    degree = 6
    theta, phi, weights = harmonics.gauss_grid(degree + 1, 2 * degree + 1)
    assert weights.sum() * len(phi) == pytest.approx(4 * PI, rel=1e-14)
    assert np.all(np.diff(theta) > 0) and 0 < theta[0] and theta[-1] < PI
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    w = weights[:, None]
    labels = [(n, m) for n in range(degree // 2 + 1) for m in range(-n, n + 1)]
    ys = {k: naive.sph_harm(k[0], k[1], tt, pp) for k in labels}
    for i in labels:
        for j in labels:
            value = np.sum(w * ys[i] * np.conj(ys[j]))
            assert abs(value - (i == j)) < 1e-13, (i, j, value)


@pytest.mark.parametrize("degree", [0, 1, 3, 8, 17])
def test_project_recovers_band_limited_coefficients(degree, rng, random_coefficients):
    coeffs = random_coefficients(rng, degree)
    # the smallest grid the function accepts
    theta, phi, weights = harmonics.gauss_grid(degree + 1, 2 * degree + 2)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    values = harmonics.evaluate(coeffs, tt, pp)
    got = harmonics.project(values, theta, weights, degree)
    assert got.shape == coeffs.shape
    np.testing.assert_allclose(got, coeffs, rtol=0, atol=1e-12 * np.abs(coeffs).max())


@pytest.mark.parametrize("degree", [1, 4, 9])
def test_project_is_exact_on_the_documented_minimum_grid(degree, rng, random_coefficients):
    """The docstring promises exactness when n_theta > degree and n_phi > 2 degree,
    so n_phi = 2 degree + 1 (no aliasing of +-m onto each other) must work."""
    coeffs = random_coefficients(rng, degree)
    theta, phi, weights = harmonics.gauss_grid(degree + 1, 2 * degree + 1)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    values = harmonics.evaluate(coeffs, tt, pp)
    got = harmonics.project(values, theta, weights, degree)
    np.testing.assert_allclose(got, coeffs, rtol=0, atol=1e-12 * np.abs(coeffs).max())


@pytest.mark.parametrize("n_theta, n_phi", [(4, 10), (5, 8), (2, 3)])
def test_project_rejects_too_coarse_grids(n_theta, n_phi):
    degree = 4  # needs n_theta >= 5 and n_phi >= 9
    theta, phi, weights = harmonics.gauss_grid(n_theta, n_phi)
    with pytest.raises(ValueError, match="coarse"):
        harmonics.project(np.ones((n_theta, n_phi)), theta, weights, degree)


@pytest.mark.parametrize("degree", [0, 3, 10, 20])
def test_fit_recovers_band_limited_coefficients(degree, rng, random_coefficients):
    coeffs = random_coefficients(rng, degree, mean_radius=5.0)

    def f(t, p):
        return harmonics.evaluate(coeffs, t, p)

    got, residual = harmonics.fit(f, degree)
    np.testing.assert_allclose(got, coeffs, rtol=0, atol=1e-12 * abs(coeffs[0, 0]))
    assert np.all(got[:, 0].imag == 0)
    assert residual["rms"] < 1e-12 * 5.0 and residual["max"] < 1e-11 * 5.0
    assert residual["relative_rms"] == pytest.approx(residual["rms"] / 5.0, rel=1e-6, abs=1e-30)
    # a higher degree adds zeros; a lower one is the truncation (orthogonality)
    higher, _ = harmonics.fit(f, degree + 3)
    np.testing.assert_allclose(higher[: degree + 1, : degree + 1], coeffs, rtol=0, atol=1e-12 * abs(coeffs[0, 0]))
    assert np.abs(higher[degree + 1:]).max() < 1e-12 * abs(coeffs[0, 0])
    if degree >= 2:
        lower, low_res = harmonics.fit(f, degree - 2)
        np.testing.assert_allclose(lower, coeffs[: degree - 1, : degree - 1], rtol=0, atol=1e-12 * abs(coeffs[0, 0]))
        # the misfit is exactly the dropped degrees: rms^2 = sum |A|^2 / 4pi over them (both signs of m)
        dropped = coeffs.copy()
        dropped[: degree - 1] = 0
        assert low_res["rms"] == pytest.approx(rms_radius(dropped), rel=1e-9)


def test_fit_rejects_negative_degree():
    with pytest.raises(ValueError):
        harmonics.fit(lambda t, p: np.ones_like(t), -1)


def test_ellipsoid_fit_residual_falls_with_degree():
    shape = Ellipsoid(2.5e-3, 2.5e-3, 5e-3)
    degrees = [0, 2, 4, 8, 12, 16]
    rms = []
    for degree in degrees:
        coeffs, residual = harmonics.fit(shape.radius, degree)
        rms.append(residual["relative_rms"])
        # the reported misfit agrees with an independent check at random points
        rng = np.random.default_rng(degree)
        t = np.arccos(rng.uniform(-1, 1, 500))
        p = rng.uniform(0, 2 * PI, 500)
        misfit = harmonics.evaluate(coeffs, t, p) - shape.radius(t, p)
        assert np.max(np.abs(misfit)) <= 1.5 * residual["max"] + 1e-15
        assert np.sqrt(np.mean(misfit**2)) == pytest.approx(residual["rms"], rel=0.25)
    assert all(b < 0.5 * a for a, b in zip(rms, rms[1:])), rms
    assert rms[-1] < 1e-4
    # odd degrees add nothing for a body symmetric under x -> -x
    c3, r3 = harmonics.fit(shape.radius, 3)
    c2, r2 = harmonics.fit(shape.radius, 2)
    assert r3["rms"] == pytest.approx(r2["rms"], rel=1e-9)


def test_directions_and_angles_are_inverse(rng):
    theta = np.arccos(rng.uniform(-1, 1, 100))
    phi = rng.uniform(-PI, PI, 100)
    u = harmonics.directions(theta, phi)
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0, atol=1e-15)
    t2, p2 = harmonics.angles(3.7 * u)
    np.testing.assert_allclose(t2, theta, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (p2 - phi))), 0.0, atol=1e-12)


@pytest.mark.parametrize("degree", [0, 3, 16])
def test_evaluate_grid_matches_evaluate(degree, rng, random_coefficients):
    coeffs = random_coefficients(rng, degree)
    theta = np.concatenate([[0.0, PI, -0.4, 3.5], np.arccos(rng.uniform(-1, 1, 9))])
    phi = np.concatenate([[0.0, 2 * PI], rng.uniform(-1, 7, 11)])
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    r, r_t, r_p = harmonics.evaluate(coeffs, tt, pp, derivatives=True)
    g, g_t, g_p = harmonics.evaluate_grid(coeffs, theta, phi, derivatives=True)
    assert g.shape == g_t.shape == g_p.shape == (len(theta), len(phi))
    scale = np.abs(coeffs).sum()
    for a, b in ((g, r), (g_t, r_t), (g_p, r_p)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14 * scale)
    np.testing.assert_array_equal(harmonics.evaluate_grid(coeffs, theta, phi), g)


def test_repeated_evaluation_is_stable(rng, random_coefficients):
    """Many calls of mixed degree and size, each larger than any internal chunk,
    give the same numbers as a first call (an earlier kernel corrupted the heap
    here: 'free(): invalid next size' after a few calls)."""
    cases = [(degree, random_coefficients(rng, degree)) for degree in (1, 2, 5, 12, 21, 30)]
    theta = np.arccos(rng.uniform(-1, 1, 1500))
    phi = rng.uniform(0, 2 * PI, 1500)
    first = [harmonics.evaluate(c, theta, phi, derivatives=True) for _, c in cases]
    for _ in range(4):
        for (degree, c), ref in zip(cases, first):
            for size in (1, 255, 257, 1500):
                got = harmonics.evaluate(c, theta[:size], phi[:size], derivatives=True)
                for a, b in zip(got, ref):
                    np.testing.assert_array_equal(a, b[:size])
