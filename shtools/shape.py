"""Star-shaped bodies described by a radius function r(theta, phi).

A ``Shape`` is immutable. Its radius is measured from the origin of the frame
the shape was defined in (for an A_nm file: the frame of the expansion, whose
origin is generally *not* the centroid of the truncated body).
"""

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import harmonics
from .errors import ShapeError

FOUR_PI_SQRT = np.sqrt(4.0 * np.pi)


class Shape:
    """Interface: a star-shaped body with radius r(theta, phi) > 0, lengths in metres."""

    name = "shape"

    def radius(self, theta, phi, derivatives=False):
        raise NotImplementedError

    def radius_grid(self, theta, phi, derivatives=False):
        """``radius`` on the product grid theta (T,) x phi (F,), as (T, F) arrays."""
        tt, pp = np.meshgrid(theta, phi, indexing="ij")
        return self.radius(tt, pp, derivatives)

    @property
    def degree(self):
        """Highest harmonic degree, or None for an analytic body."""
        return None

    def scaled(self, factor):
        raise NotImplementedError

    def describe(self):
        return self.name

    def check_star_shaped(self, n_theta=None):
        """Raise ShapeError unless r > 0 on the whole sphere; return bounds on r.

        r is sampled on a product grid fine enough for the highest degree, and
        the sampled minimum must exceed the largest change of r possible
        between samples (max |grad r| times half the sample spacing); this
        makes the check conservative, not a sampled guess.

        Returns (r_low, r_high): a lower bound of min r and an upper bound of
        max r over the sphere, by the same margin.
        """
        degree = self.degree if self.degree is not None else 32
        n_theta = max(4 * degree + 32, 64) if n_theta is None else n_theta
        theta = (np.arange(n_theta) + 0.5) * np.pi / n_theta
        phi = np.arange(2 * n_theta) * np.pi / n_theta
        tt, pp = np.meshgrid(theta, phi, indexing="ij")
        r, r_t, r_p = self.radius_grid(theta, phi, derivatives=True)
        # angular step between neighbouring samples, at most pi / n_theta
        slope = np.sqrt(r_t**2 + (r_p / np.maximum(np.sin(tt), 1e-12)) ** 2)
        margin = 0.5 * np.pi / n_theta * np.sqrt(2.0) * slope.max()
        i = int(np.argmin(r))
        if r.flat[i] <= margin:
            raise ShapeError(
                f"{self.describe()} is not star-shaped: r(theta, phi) = {r.flat[i]:.4g} "
                f"at theta = {np.degrees(tt.flat[i]):.1f} deg, phi = {np.degrees(pp.flat[i]):.1f} deg "
                "(r must stay > 0 on the whole sphere)"
            )
        return float(r.flat[i] - margin), float(r.max() + margin)


@dataclass(frozen=True, eq=False)
class SHShape(Shape):
    """Surface r(theta, phi) = sum A_nm Y_n^m (Eq. 1).

    coeffs : (N+1, N+1) complex, A_nm for m >= 0 in metres.
    name : label used in messages and outputs.
    """

    coeffs: np.ndarray
    name: str = "spherical-harmonic shape"

    def __post_init__(self):
        coeffs = harmonics.validate_coefficients(self.coeffs).copy()
        # Im(A_n0) is zero for a real surface; validation allowed round-off, drop it
        coeffs[:, 0] = coeffs[:, 0].real
        if coeffs[0, 0].real <= 0:
            raise ShapeError(f"{self.name}: A_00 must be positive (it sets the mean radius)")
        coeffs.setflags(write=False)
        object.__setattr__(self, "coeffs", coeffs)

    @property
    def degree(self):
        return self.coeffs.shape[0] - 1

    def radius(self, theta, phi, derivatives=False):
        return harmonics.evaluate(self.coeffs, theta, phi, derivatives)

    def radius_grid(self, theta, phi, derivatives=False):
        return harmonics.evaluate_grid(self.coeffs, theta, phi, derivatives)

    def scaled(self, factor):
        return SHShape(self.coeffs * float(factor), self.name)

    def truncated(self, degree):
        """The expansion up to ``degree`` (the paper's shape parameter N)."""
        if not 0 <= degree <= self.degree:
            raise ShapeError(f"cannot truncate {self.describe()} at degree {degree} (0 to {self.degree})")
        return SHShape(self.coeffs[: degree + 1, : degree + 1], self.name)

    def describe(self):
        return f"{self.name} (degree {self.degree})"

    @cached_property
    def content(self):
        return self.coeffs.tobytes()


def sphere(radius, name="sphere"):
    """An exact sphere as a degree-0 expansion: A_00 = sqrt(4 pi) R."""
    if not radius > 0:
        raise ShapeError(f"sphere radius must be positive, got {radius}")
    return SHShape(np.array([[FOUR_PI_SQRT * radius]], dtype=complex), name)


@dataclass(frozen=True, eq=False)
class Ellipsoid(Shape):
    """Analytic ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 (semi-axes in metres)."""

    a: float
    b: float
    c: float
    name: str = "ellipsoid"

    def __post_init__(self):
        for key in ("a", "b", "c"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ShapeError(f"ellipsoid semi-axis {key} must be positive and finite, got {value}")

    def radius(self, theta, phi, derivatives=False):
        theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
        st, ct = np.sin(theta), np.cos(theta)
        sp, cp = np.sin(phi), np.cos(phi)
        ia, ib, ic = 1 / self.a**2, 1 / self.b**2, 1 / self.c**2
        g = st**2 * (cp**2 * ia + sp**2 * ib) + ct**2 * ic
        r = g**-0.5
        if not derivatives:
            return r
        g_t = 2 * st * ct * (cp**2 * ia + sp**2 * ib - ic)
        g_p = st**2 * 2 * sp * cp * (ib - ia)
        return r, -0.5 * g**-1.5 * g_t, -0.5 * g**-1.5 * g_p

    def scaled(self, factor):
        return Ellipsoid(self.a * factor, self.b * factor, self.c * factor, self.name)

    def describe(self):
        return f"{self.name} ({self.a:g}, {self.b:g}, {self.c:g})"

    def exact_volume(self):
        return 4.0 / 3.0 * np.pi * self.a * self.b * self.c

    def exact_surface_area(self):
        """Closed form by Carlson's symmetric integral: S = 4 pi abc R_G(a^-2, b^-2, c^-2)."""
        from scipy.special import elliprg

        return float(4 * np.pi * self.a * self.b * self.c * elliprg(self.a**-2, self.b**-2, self.c**-2))

    def to_sh(self, degree, n_theta=None):
        """Least-squares SH expansion up to ``degree``; returns (SHShape, residual dict)."""
        coeffs, residual = harmonics.fit(self.radius, degree, n_theta)
        return SHShape(coeffs, f"{self.name} N={degree}"), residual
