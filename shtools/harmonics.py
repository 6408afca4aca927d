"""Spherical-harmonic radius functions, Eqs. (1)-(4) of the paper.

Coefficients are held as a complex array ``coeffs[n, m]`` of shape
(N+1, N+1) for m >= 0 only; the m < 0 coefficients of a real surface follow
from the reality condition A_{n,-m} = (-1)^m conj(A_nm), so storing them would
only allow them to disagree. ``Y_n^m`` are the orthonormal complex harmonics
with the Condon-Shortley phase (Eq. 2-4, Garboczi's convention).
"""

import numpy as np

from . import kernels


def validate_coefficients(coeffs):
    """Return ``coeffs`` as a C-contiguous complex128 (N+1, N+1) array.

    Raises ValueError for a wrong shape, non-finite values, entries with m > n
    or an imaginary part on an m = 0 term (which would make r complex).
    """
    coeffs = np.ascontiguousarray(coeffs, dtype=np.complex128)
    if coeffs.ndim != 2 or coeffs.shape[0] != coeffs.shape[1] or coeffs.shape[0] < 1:
        raise ValueError(f"coefficients must be a square (N+1, N+1) array, got shape {coeffs.shape}")
    if not np.all(np.isfinite(coeffs)):
        raise ValueError("coefficients contain non-finite values")
    if np.any(np.triu(coeffs, 1) != 0):
        raise ValueError("coefficients[n, m] with m > n must be zero")
    # relative to the largest coefficient, so a pure perturbation (A_00 = 0) is judged fairly
    scale = float(np.max(np.abs(coeffs))) if coeffs.size else 0.0
    if np.any(np.abs(coeffs[:, 0].imag) > 1e-9 * scale):
        raise ValueError("A_n0 must be real for a real surface r(theta, phi)")
    return coeffs


def evaluate(coeffs, theta, phi, derivatives=False):
    """r(theta, phi) by Eq. (1), vectorised over any array shape.

    Parameters
    ----------
    coeffs : (N+1, N+1) complex, A_nm for m >= 0 (length unit L).
    theta, phi : array_like, polar angle from +z and azimuth from +x, radians;
        broadcast against each other.
    derivatives : bool
        Also return dr/dtheta and dr/dphi (L per radian).

    Returns
    -------
    r, or (r, dr_dtheta, dr_dphi), each of the broadcast shape.
    """
    coeffs = validate_coefficients(coeffs)
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
    shape = theta.shape
    t = np.ascontiguousarray(theta.ravel())
    p = np.ascontiguousarray(phi.ravel())
    r = np.empty_like(t)
    dt = np.empty_like(t) if derivatives else np.empty(0)
    dp = np.empty_like(t) if derivatives else np.empty(0)
    kernels.evaluate_radius(np.ascontiguousarray(coeffs.real), np.ascontiguousarray(coeffs.imag),
                            t, p, derivatives, r, dt, dp)
    if derivatives:
        return r.reshape(shape), dt.reshape(shape), dp.reshape(shape)
    return r.reshape(shape)


def evaluate_grid(coeffs, theta, phi, derivatives=False):
    """``evaluate`` on the product grid theta (T,) x phi (F,), returning (T, F) arrays.

    Same values as ``evaluate(coeffs, *meshgrid(theta, phi, indexing="ij"))``,
    at a fraction of the cost for large grids.
    """
    coeffs = validate_coefficients(coeffs)
    t = np.ascontiguousarray(np.asarray(theta, dtype=float).ravel())
    p = np.ascontiguousarray(np.asarray(phi, dtype=float).ravel())
    r = np.empty((len(t), len(p)))
    dt = np.empty_like(r) if derivatives else np.empty((0, 0))
    dp = np.empty_like(r) if derivatives else np.empty((0, 0))
    kernels.evaluate_radius_grid(np.ascontiguousarray(coeffs.real), np.ascontiguousarray(coeffs.imag),
                                 t, p, derivatives, r, dt, dp)
    return (r, dt, dp) if derivatives else r


def gauss_grid(n_theta, n_phi=None):
    """Product quadrature on the unit sphere, exact for harmonics of degree
    <= min(2 n_theta - 1, n_phi - 1).

    Returns theta (n_theta,), phi (n_phi,), and weights (n_theta,) such that
    the integral of f over the sphere is ``sum_j w_j * (2 pi / n_phi) * sum_k f(theta_j, phi_k)``
    (the azimuthal factor is already folded into ``weights``).
    """
    n_phi = 2 * n_theta if n_phi is None else n_phi
    mu, w = np.polynomial.legendre.leggauss(n_theta)
    theta = np.arccos(mu[::-1])
    weights = w[::-1] * (2.0 * np.pi / n_phi)
    phi = 2.0 * np.pi * np.arange(n_phi) / n_phi
    return theta, phi, weights


def project(radius_values, theta, weights, degree):
    """Spherical-harmonic transform of samples on a ``gauss_grid``.

    radius_values : (n_theta, n_phi) samples of a real function.
    Returns A_nm (degree+1, degree+1) complex: the L2 projection onto the
    harmonics up to ``degree``, which is the least-squares fit over the sphere.
    Exact for band-limited input when n_theta > degree and n_phi > 2 degree.
    """
    n_phi = radius_values.shape[1]
    if n_phi < 2 * degree + 1 or len(theta) < degree + 1:
        raise ValueError(f"grid of {len(theta)} x {n_phi} points is too coarse for degree {degree} "
                         f"(needs at least {degree + 1} x {2 * degree + 1})")
    # integral over phi of f e^{-i m phi}: the FFT times the uniform weight
    fourier = np.fft.fft(radius_values, axis=1)[:, : degree + 1]
    legendre = kernels.legendre_table(np.cos(theta), degree)  # (nt, n, m)
    # weights already carry 2 pi / n_phi
    coeffs = np.einsum("j,jnm,jm->nm", weights, legendre, fourier)
    return np.tril(coeffs)


def fit(radius_function, degree, n_theta=None):
    """Least-squares spherical-harmonic fit of an analytic radial function.

    radius_function(theta, phi) -> r for arrays of angles.
    Returns (coeffs, residual) where residual is a dict with the RMS and
    maximum absolute misfit r - r_N on a finer check grid, in r's unit, and
    the RMS relative to the mean radius.
    """
    if degree < 0:
        raise ValueError("degree must be >= 0")
    n_theta = max(2 * degree + 16, 48) if n_theta is None else n_theta
    theta, phi, weights = gauss_grid(n_theta)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    coeffs = project(radius_function(tt, pp), theta, weights, degree)
    coeffs[:, 0] = coeffs[:, 0].real
    # misfit on a grid that does not coincide with the fitting nodes
    ct, cp, cw = gauss_grid(n_theta + 7)
    ctt, cpp = np.meshgrid(ct, cp, indexing="ij")
    exact = radius_function(ctt, cpp)
    misfit = evaluate(coeffs, ctt, cpp) - exact
    area_weights = np.broadcast_to(cw[:, None], misfit.shape)
    rms = float(np.sqrt(np.sum(area_weights * misfit**2) / (4.0 * np.pi)))
    mean_radius = float(np.sum(area_weights * exact) / (4.0 * np.pi))
    residual = {"rms": rms, "max": float(np.max(np.abs(misfit))), "relative_rms": rms / mean_radius}
    return coeffs, residual


def directions(theta, phi):
    """Unit vectors (..., 3) for polar angle theta and azimuth phi."""
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def angles(points):
    """Polar and azimuthal angles (theta, phi) of points (..., 3) seen from the origin."""
    points = np.asarray(points, dtype=float)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    theta = np.arctan2(np.hypot(x, y), z)
    phi = np.arctan2(y, x)
    return theta, phi
