"""Slow, obviously correct reference implementations for the tests.

Nothing here imports the code under test. Each function follows a formula of
the paper (Wang, Liang & Ji, Eqs. 1-4) or a textbook closed form as literally
as possible; speed is no concern.
"""

import math

import numpy as np
from numpy.polynomial import legendre as npleg


# --------------------------------------------------------------------------
# Spherical harmonics, Eqs. (2)-(4)
# --------------------------------------------------------------------------

def associated_legendre(n, m, theta):
    """P_n^m(cos theta) by Eq. (3) (m >= 0) and Eq. (4) (m < 0).

    Eq. (3), P_n^m(x) = (-1)^m / (2^n n!) (1-x^2)^(m/2) d^(n+m)/dx^(n+m) (x^2-1)^n,
    is Rodrigues' formula for P_n differentiated m more times:
    P_n^m(x) = (-1)^m (1-x^2)^(m/2) d^m P_n / dx^m. The m-th derivative of the
    Legendre polynomial P_n is taken in the Legendre basis (numpy.polynomial)
    and (1-x^2)^(1/2) is sin(theta) for theta in [0, pi].
    """
    if abs(m) > n:
        return np.zeros_like(np.asarray(theta, dtype=float))
    if m < 0:
        k = -m
        # Eq. (4): P_n^m = (-1)^(-m) (n+m)!/(n-m)! P_n^(-m)
        return (-1.0) ** k * math.factorial(n - k) / math.factorial(n + k) * associated_legendre(n, k, theta)
    theta = np.asarray(theta, dtype=float)
    x = np.cos(theta)
    s = np.sin(theta)
    basis = np.zeros(n + 1)
    basis[n] = 1.0                      # P_n in the Legendre basis
    derivative = npleg.legder(basis, m) if m > 0 else basis
    return (-1.0) ** m * s**m * npleg.legval(x, derivative)


def sph_harm(n, m, theta, phi):
    """Y_n^m(theta, phi) of Eq. (2), for any integer m with |m| <= n."""
    norm = math.sqrt((2 * n + 1) * math.factorial(n - m) / (4.0 * math.pi * math.factorial(n + m)))
    return norm * associated_legendre(n, m, theta) * np.exp(1j * m * np.asarray(phi, dtype=float))


def full_coefficient(coeffs, n, m):
    """A_nm for any m from the m >= 0 storage, by A_n,-m = (-1)^m conj(A_nm)."""
    if m >= 0:
        return complex(coeffs[n, m])
    return (-1) ** (-m) * complex(np.conj(coeffs[n, -m]))


def radius(coeffs, theta, phi):
    """Eq. (1), summed over every (n, m) with m from -n to n.

    Returns the complex sum; for coefficients obeying the reality condition
    its imaginary part is round-off (the tests check that).
    """
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    total = np.zeros(theta.shape, dtype=complex)
    degree = coeffs.shape[0] - 1
    for n in range(degree + 1):
        for m in range(-n, n + 1):
            a = full_coefficient(coeffs, n, m)
            if a != 0:
                total += a * sph_harm(n, m, theta, phi)
    return total


def radius_derivatives(coeffs, theta, phi, h=1e-4):
    """dr/dtheta and dr/dphi of ``radius`` by 5-point central differences.

    Truncation error h^4/30 |r^(5)|, round-off ~ eps |r| / h: about 1e-12
    relative for the degrees used in the tests.
    """
    def d(f):
        return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)

    dt = d(lambda e: radius(coeffs, theta + e, phi).real)
    dp = d(lambda e: radius(coeffs, theta, phi + e).real)
    return dt, dp


# --------------------------------------------------------------------------
# Quadrature over the unit sphere with a plain tensor rule
# --------------------------------------------------------------------------

def simpson_weights(count, a, b):
    """Composite Simpson weights for ``count`` (odd) equally spaced nodes on [a, b]."""
    if count % 2 == 0 or count < 3:
        raise ValueError("Simpson's rule needs an odd number of nodes >= 3")
    h = (b - a) / (count - 1)
    w = np.ones(count)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    return np.linspace(a, b, count), w * h / 3.0


def sphere_grid(n_theta=801, n_phi=96):
    """Simpson in theta (with the sin theta Jacobian) x trapezoid in phi.

    Returns theta, phi (2-D, 'ij') and the solid-angle weights, so that
    sum(w * f) approximates the integral of f over the unit sphere. The
    trapezoid rule in phi is exact for trigonometric polynomials of degree
    < n_phi; Simpson converges as h^4.
    """
    theta, wt = simpson_weights(n_theta, 0.0, math.pi)
    phi = 2.0 * math.pi * np.arange(n_phi) / n_phi
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    w = (wt * np.sin(theta))[:, None] * np.full(n_phi, 2.0 * math.pi / n_phi)[None, :]
    return tt, pp, w


def unit_vectors(theta, phi):
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def star_body_moments(r, theta, phi, w):
    """Volume, first moments (3,) and second moments (3, 3) of a star body
    from samples r on a sphere grid: V = int r^3/3, M1 = int r^4/4 u,
    M2 = int r^5/5 u u^T (integrals over solid angle)."""
    u = unit_vectors(theta, phi)
    volume = float(np.sum(w * r**3) / 3.0)
    first = np.einsum("ij,ij,ijk->k", w, r**4, u) / 4.0
    second = np.einsum("ij,ij,ijk,ijl->kl", w, r**5, u, u) / 5.0
    return volume, first, second


def inertia_about(point, volume, first, second):
    """Inertia tensor per unit density about ``point`` from origin moments."""
    point = np.asarray(point, dtype=float)
    # second moments about ``point``: int (x-p)(x-p)^T dV
    s = second - np.outer(first, point) - np.outer(point, first) + volume * np.outer(point, point)
    return np.trace(s) * np.eye(3) - s


# --------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------

def shifted_sphere_radius(centre, big_r):
    """r(theta, phi) of a sphere of radius big_r centred at ``centre`` (|centre| < big_r),
    seen from the origin: the positive root of |r u - c| = R."""
    c = np.asarray(centre, dtype=float)

    def f(theta, phi):
        uc = unit_vectors(theta, phi) @ c
        return uc + np.sqrt(uc**2 - c @ c + big_r**2)

    return f


def prolate_spheroid_area(a, c):
    """Surface area of the spheroid with equatorial semi-axis a < polar semi-axis c:
    2 pi a^2 (1 + c / (a e) arcsin e), e = sqrt(1 - a^2/c^2)."""
    e = math.sqrt(1.0 - a * a / (c * c))
    return 2.0 * math.pi * a * a * (1.0 + c / (a * e) * math.asin(e))


def oblate_spheroid_area(a, c):
    """Surface area of the spheroid with equatorial semi-axis a > polar semi-axis c:
    2 pi a^2 (1 + (1 - e^2)/e artanh e), e = sqrt(1 - c^2/a^2)."""
    e = math.sqrt(1.0 - c * c / (a * a))
    return 2.0 * math.pi * a * a * (1.0 + (1.0 - e * e) / e * math.atanh(e))


def ellipsoid_area_dblquad(a, b, c):
    """Ellipsoid area by adaptive 2-D quadrature of |x_theta x x_phi| for
    x = (a sin t cos p, b sin t sin p, c cos t)."""
    from scipy.integrate import dblquad

    def integrand(t, p):
        st, ct = math.sin(t), math.cos(t)
        sp, cp = math.sin(p), math.cos(p)
        return st * math.sqrt((b * c * st * cp) ** 2 + (a * c * st * sp) ** 2 + (a * b * ct) ** 2)

    # one octant by symmetry, times 8
    value, _ = dblquad(integrand, 0.0, math.pi / 2, 0.0, math.pi / 2, epsabs=0.0, epsrel=1e-12)
    return 8.0 * value
