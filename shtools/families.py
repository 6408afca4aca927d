"""Seeded random spherical-harmonic particles with a target Wadell sphericity.

The paper (Wang, Liang & Ji, Sec. 3, Figs. 4 and 5) uses two families of
concave spherical-harmonic particles, all with a 4 mm volume-equivalent
diameter: one at a fixed maximum degree N = 10 with sphericities
S_r = 1.0 ... 0.77 (Eq. 12), and one at S_r = 0.85 with N = 2 ... 30. The
paper does not give its coefficients; this module makes such families,
reproducibly from a seed.

Design
------
1. **Random draw.** ``numpy.random.default_rng(seed)`` draws, for every degree
   n = 2 .. N in turn, 2n+1 standard normal numbers z and sets (relative to
   A_00)::

       A_n0 / A_00 = sigma_n z_0,    A_nm / A_00 = sigma_n (z_m + i z_{n+m}) / sqrt(2)  (m = 1..n)
       sigma_n = (n / 2) ** -slope,  slope = 2 by default

   so every one of the 2n+1 real degrees of freedom of degree n has variance
   sigma_n^2 and the expected per-degree RMS of |A_nm| / A_00 is sigma_n: an
   isotropic random surface (no preferred direction) with a power-law
   spectrum. A_1m = 0 (degree 1 only shifts the body); A_00 is fixed. The
   numbers for degree n are drawn after those for n-1, so a draw at degree N
   is the first part of the draw at any higher degree from the same seed.

   *Spectrum.* The three Ottawa-sand files in ``shared/data/vcctl/`` (CT
   scans by Garboczi) have a per-degree RMS |A_nm| / A_00 that falls as
   n^-1.87 over n = 2..11 and n^-1.71 over n = 2..16 (geometric mean of the
   three particles); above n ~ 16, where Garboczi's own geometry table
   stops using the terms, the tail flattens to n^-1.5 (scan noise). The
   default slope 2 follows the low degrees that set the body's form and
   leaves out the noise floor, so a high-degree member is rough but not
   ragged. ``slope`` can be changed.

2. **Amplitude.** One factor alpha multiplies all n >= 2 terms:
   r_alpha = A_00 Y_0^0 + alpha * r_1, where r_1 is the drawn perturbation
   (alpha is then the expected per-degree RMS of |A_2m| / A_00; the Ottawa
   sand has about 0.09). alpha = 0 is the sphere (S = 1); S falls as alpha
   grows (in practice monotonically; brentq returns one root if not). The largest
   admissible amplitude alpha_max is where the smallest radius reaches
   ``min_radius_fraction`` of the mean radius A_00 / sqrt(4 pi) (found on a
   product grid and refined by a local minimisation; r is linear in alpha,
   so this is a division). If S(alpha_max) is still above the target, the
   draw cannot reach it (see 3). Otherwise ``scipy.optimize.brentq`` finds
   alpha in (0, alpha_max] with S(alpha) = target, where S is the sphericity
   from :func:`shtools.massprops.quadrature_properties` (Eq. 12,
   pi^(1/3) (6V)^(2/3) / S_p). The achieved sphericity is within about 1e-10
   of the target; ``tolerance`` (default 1e-4) is the check that must pass.
   The result must pass :meth:`Shape.check_star_shaped`.

3. **Redraws.** If a draw cannot reach the target (S(alpha_max) > target) or
   the fitted body fails ``check_star_shaped``, the next draw comes from the
   *same* generator (the stream simply continues), at most ``max_draws``
   times; then :class:`ShapeError` names the lowest sphericity each draw
   could reach. A family is one draw for all its members: if any member
   fails, the whole family is redrawn. ``info["draw"]`` is the index of the
   accepted draw (0 = the first).

4. **Size.** The body is scaled to the volume-equivalent diameter
   ``diameter`` (default 4 mm, the paper's). Sphericity does not change with
   scale. The expansion is about the frame's origin; the centroid of the
   result is generally not at the origin (``ParticleTemplate`` moves it).

Sphericity 1.0 gives the exact sphere (:func:`shtools.shape.sphere`, degree 0)
whatever the degree. Same arguments give bit-identical coefficients.

The same two families from a *real* particle's A_nm (no random draw), as the
paper makes them: :func:`scaled_to_sphericity` (one factor on the n >= 1
terms of the truncation at N, fitted to a sphericity) and :func:`truncated`
(the first N degrees as scanned); :func:`min_radius_ratio` and
:func:`convexity` measure the members. ``cases/shapes/make_real_families.py``
writes them for an Ottawa-sand grain.

Feasibility: the lowest sphericity a draw can reach (at alpha_max, smallest
radius 10 % of the mean, default slope) over the first draws of seeds 0-19:

    N               2      3      5      10     20     30
    median         0.815  0.818  0.790  0.756  0.718  0.697
    range          0.796-0.847 (N=2) ... 0.600-0.761 (N=30)

So at N = 2 a target of S = 0.85 needs a strongly deformed, two-lobed body
and S = 0.82 may need many redraws; S = 0.77 at N = 10 works for most draws.
"""

import math
import numbers

import numpy as np
from scipy.optimize import brentq, minimize

from . import harmonics
from .errors import ShapeError
from .io import MAX_DEGREE
from .massprops import quadrature_properties
from .metrics import scale_to_diameter
from .shape import FOUR_PI_SQRT, SHShape, sphere

DEFAULT_DIAMETER = 0.004  # m, the paper's volume-equivalent diameter
DEFAULT_SLOPE = 2.0
DEFAULT_TOLERANCE = 1e-4
DEFAULT_MIN_RADIUS_FRACTION = 0.1
DEFAULT_MAX_DRAWS = 20
MAX_TOLERANCE = 0.002  # the acceptance the paper's families need

# brentq stops when alpha is known to this absolute accuracy; dS/dalpha is of
# order one, so the sphericity is then met to ~1e-10.
_ALPHA_XTOL = 1e-11


# ----------------------------------------------------------------- validation

def _check_sphericity(value, what="sphericity"):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what} must be a number in (0, 1], got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and 0.0 < value <= 1.0):
        raise ValueError(f"{what} must be in (0, 1] (Wadell sphericity, 1 = sphere), got {value!r}")
    return value


def _check_degree(value, sphericity_one):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"degree must be an integer, got {value!r}")
    value = int(value)
    if value > MAX_DEGREE:
        raise ValueError(f"degree {value} exceeds the supported maximum {MAX_DEGREE}")
    if sphericity_one:
        if value < 0:
            raise ValueError(f"degree must be >= 0, got {value}")
    elif value < 2:
        raise ValueError(
            f"degree must be >= 2 for a sphericity below 1, got {value} "
            "(degree 0 is a sphere and degree 1 only shifts it)"
        )
    return value


def _check_seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _check_options(diameter, tolerance, slope, min_radius_fraction, max_draws):
    def real(value, name):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
        return float(value)

    diameter = real(diameter, "diameter")
    if diameter <= 0:
        raise ValueError(f"diameter (volume-equivalent, m) must be positive, got {diameter!r}")
    tolerance = real(tolerance, "tolerance")
    if not 0 < tolerance <= MAX_TOLERANCE:
        raise ValueError(f"tolerance must be in (0, {MAX_TOLERANCE}], got {tolerance!r}")
    slope = real(slope, "slope")
    if slope < 0:
        raise ValueError(f"slope (sigma_n = (n/2)^-slope) must be >= 0, got {slope!r}")
    min_radius_fraction = real(min_radius_fraction, "min_radius_fraction")
    if not 0 <= min_radius_fraction < 1:
        raise ValueError(f"min_radius_fraction must be in [0, 1), got {min_radius_fraction!r}")
    if isinstance(max_draws, bool) or not isinstance(max_draws, numbers.Integral) or max_draws < 1:
        raise ValueError(f"max_draws must be a positive integer, got {max_draws!r}")
    return diameter, tolerance, slope, min_radius_fraction, int(max_draws)


def _check_list(values, what):
    try:
        values = list(values)
    except TypeError:
        raise ValueError(f"{what} must be a list, got {values!r}") from None
    if not values:
        raise ValueError(f"{what} must not be empty")
    return values


# ------------------------------------------------------------------- the draw

def draw_perturbation(rng, degree, slope=DEFAULT_SLOPE):
    """One random perturbation (coefficients relative to A_00, A_00 = A_1m = 0).

    rng : numpy.random.Generator, advanced by sum(2n+1 for n = 2..degree)
    normal numbers, degree by degree (see the module docstring).
    Returns (degree+1, degree+1) complex, m >= 0.
    """
    coeffs = np.zeros((degree + 1, degree + 1), dtype=complex)
    for n in range(2, degree + 1):
        z = rng.standard_normal(2 * n + 1)
        sigma = (n / 2.0) ** (-slope)
        coeffs[n, 0] = sigma * z[0]
        coeffs[n, 1 : n + 1] = sigma * (z[1 : n + 1] + 1j * z[n + 1 :]) / np.sqrt(2.0)
    return coeffs


def _body(perturbation, alpha, name="family member"):
    """Unit body A_00 = sqrt(4 pi) (mean radius 1) plus alpha times the perturbation."""
    coeffs = (alpha * FOUR_PI_SQRT) * perturbation
    coeffs[0, 0] = FOUR_PI_SQRT
    return SHShape(coeffs, name)


def _sphericity(perturbation, alpha):
    return quadrature_properties(_body(perturbation, alpha)).sphericity


def _lowest_perturbation(perturbation):
    """min over the sphere of r_1 = sum_{n>=2} A_nm Y_n^m for A_00 = sqrt(4 pi).

    A product grid as fine as ``check_star_shaped`` uses, then Nelder-Mead on
    a direction vector from the three lowest samples.
    """
    degree = perturbation.shape[0] - 1
    coeffs = FOUR_PI_SQRT * perturbation
    n_theta = max(4 * degree + 32, 64)
    theta, phi, _ = harmonics.gauss_grid(n_theta)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    values = harmonics.evaluate(coeffs, tt, pp)

    def along(vector):
        t, p = harmonics.angles(vector)
        return float(harmonics.evaluate(coeffs, t, p))

    best = float(values.min())
    for index in np.argsort(values, axis=None)[:3]:
        start = harmonics.directions(tt.flat[index], pp.flat[index])
        result = minimize(along, start, method="Nelder-Mead",
                          options={"xatol": 1e-9, "fatol": 1e-13, "maxiter": 2000})
        best = min(best, float(result.fun))
    return best


def _fit(perturbation, target, min_radius_fraction):
    """(alpha, alpha_max, None) meeting ``target``, or (None, alpha_max, S(alpha_max)) if it cannot."""
    lowest = _lowest_perturbation(perturbation)
    if not lowest < 0:  # a zero-mean perturbation is negative somewhere unless it is zero
        raise ShapeError("the random draw has no n >= 2 terms (all zero)")
    alpha_max = (1.0 - min_radius_fraction) / -lowest
    s_max = _sphericity(perturbation, alpha_max)
    if s_max > target:
        return None, alpha_max, s_max
    if s_max == target:
        return alpha_max, alpha_max, s_max
    alpha = brentq(lambda a: _sphericity(perturbation, a) - target, 0.0, alpha_max,
                   xtol=_ALPHA_XTOL, rtol=4 * np.finfo(float).eps, maxiter=200)
    return alpha, alpha_max, None


# --------------------------------------------------------------- the families

def _call_text(function, first, second, seed, diameter, slope, min_radius_fraction):
    return (f"shtools.families.{function}({first!r}, {second!r}, seed={seed}, diameter={diameter!r}, "
            f"slope={slope!r}, min_radius_fraction={min_radius_fraction!r})")


def _members(jobs, max_degree, seed, diameter, tolerance, slope, min_radius_fraction, max_draws, call):
    """Fit every (target, degree) of ``jobs`` on one shared draw; redraw the lot on failure."""
    rng = np.random.default_rng(seed)
    failures = []
    for draw in range(max_draws):
        base = draw_perturbation(rng, max_degree, slope) if max_degree >= 2 else None
        fitted = []
        for target, degree in jobs:
            if target == 1.0:
                fitted.append((target, degree, None))
                continue
            perturbation = base[: degree + 1, : degree + 1].copy()
            alpha, alpha_max, s_max = _fit(perturbation, target, min_radius_fraction)
            if alpha is None:
                failures.append(f"draw {draw}: N={degree} reaches only S={s_max:.4f} "
                                f"(min radius {min_radius_fraction:g} x mean)")
                break
            body = _body(perturbation, alpha)
            try:
                body.check_star_shaped()
            except ShapeError:
                failures.append(f"draw {draw}: N={degree} at S={target} fails check_star_shaped")
                break
            fitted.append((target, degree, (perturbation, alpha, alpha_max)))
        else:
            return [_finish(target, degree, fit, seed, draw, diameter, tolerance, slope,
                            min_radius_fraction, call) for target, degree, fit in fitted]
    raise ShapeError(
        f"{call}: no star-shaped draw meets every target in {max_draws} draws from seed {seed} ("
        + "; ".join(failures)
        + "); raise the degree or the target sphericity, lower min_radius_fraction, "
        "raise max_draws or try another seed"
    )


def _finish(target, degree, fit, seed, draw, diameter, tolerance, slope, min_radius_fraction, call):
    name = f"S{target:.2f}_N{degree:02d}_seed{seed}"
    if fit is None:
        shape = sphere(0.5 * diameter, name)
        alpha = alpha_max = 0.0
    else:
        perturbation, alpha, alpha_max = fit
        unit = _body(perturbation, alpha, name)
        shape = scale_to_diameter(unit, diameter, quadrature_properties(unit).volume)
    props = quadrature_properties(shape)
    if abs(props.sphericity - target) > tolerance:
        raise ShapeError(f"{call}: N={degree} reached S={props.sphericity:.6f}, "
                         f"not {target} within {tolerance}")
    shape.check_star_shaped()
    theta, phi, _ = harmonics.gauss_grid(max(4 * shape.degree + 32, 64))
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    mean_radius = shape.coeffs[0, 0].real / FOUR_PI_SQRT
    info = {
        "target_sphericity": target,
        "sphericity": props.sphericity,
        "degree": shape.degree,
        "nominal_degree": degree,
        "seed": seed,
        "draw": draw,
        "alpha": float(alpha),
        "alpha_max": float(alpha_max),
        "slope": slope,
        "min_radius_fraction": min_radius_fraction,
        "diameter": diameter,
        "equivalent_diameter": props.equivalent_diameter,
        "volume": props.volume,
        "surface_area": props.surface_area,
        "min_radius_ratio": float(shape.radius(tt, pp).min() / mean_radius),
        "call": call,
    }
    return shape, info


def generate(sphericity, degree, seed, diameter=DEFAULT_DIAMETER, tolerance=DEFAULT_TOLERANCE,
             slope=DEFAULT_SLOPE, min_radius_fraction=DEFAULT_MIN_RADIUS_FRACTION,
             max_draws=DEFAULT_MAX_DRAWS):
    """A random star-shaped SHShape of maximum degree ``degree`` with Wadell sphericity ``sphericity``.

    Parameters
    ----------
    sphericity : target S_r of Eq. (12), 0 < S <= 1 (1 gives the exact sphere, degree 0).
    degree : the paper's shape parameter N, >= 2 (any >= 0 when sphericity is 1).
    seed : non-negative int for ``numpy.random.default_rng``.
    diameter : volume-equivalent diameter in metres (default 4 mm).
    tolerance : |S - target| that must be met (default 1e-4, at most 0.002).
    slope : spectral slope, sigma_n = (n/2)^-slope relative to A_00.
    min_radius_fraction : the smallest radius must stay above this fraction of
        the mean radius (0 leaves only ``check_star_shaped``).
    max_draws : draws tried before giving up with ShapeError.

    Returns (shape, info): info holds target_sphericity, sphericity (measured
    on the returned shape), degree (of the returned shape: 0 for the sphere),
    nominal_degree (the argument), seed, draw (index of the accepted draw),
    alpha, alpha_max, slope, min_radius_fraction, diameter, volume,
    surface_area, equivalent_diameter, min_radius_ratio (min r / mean radius,
    sampled on the star-shape check grid) and call (the generator call as text).
    Raises ValueError for bad arguments, ShapeError when no draw works.
    """
    sphericity = _check_sphericity(sphericity)
    degree = _check_degree(degree, sphericity == 1.0)
    seed = _check_seed(seed)
    options = _check_options(diameter, tolerance, slope, min_radius_fraction, max_draws)
    diameter, tolerance, slope, min_radius_fraction, max_draws = options
    call = _call_text("generate", sphericity, degree, seed, diameter, slope, min_radius_fraction)
    return _members([(sphericity, degree)], degree, seed, diameter, tolerance, slope,
                    min_radius_fraction, max_draws, call)[0]


def family_over_degree(sphericity, degrees, seed, diameter=DEFAULT_DIAMETER, tolerance=DEFAULT_TOLERANCE,
                       slope=DEFAULT_SLOPE, min_radius_fraction=DEFAULT_MIN_RADIUS_FRACTION,
                       max_draws=DEFAULT_MAX_DRAWS):
    """Members of one random draw at each degree N, all fitted to the same sphericity (Fig. 5).

    The draw is made at max(degrees) and truncated at each N, so the members
    share their coefficients up to one factor per member and differ only in
    how many degrees they keep. Returns a list of (shape, info) in the order
    of ``degrees``; other arguments as for :func:`generate`.
    """
    sphericity = _check_sphericity(sphericity)
    degrees = [_check_degree(d, sphericity == 1.0) for d in _check_list(degrees, "degrees")]
    if len(set(degrees)) != len(degrees):
        raise ValueError(f"degrees must not repeat, got {degrees}")
    seed = _check_seed(seed)
    diameter, tolerance, slope, min_radius_fraction, max_draws = _check_options(
        diameter, tolerance, slope, min_radius_fraction, max_draws)
    call = _call_text("family_over_degree", sphericity, degrees, seed, diameter, slope, min_radius_fraction)
    return _members([(sphericity, d) for d in degrees], max(degrees), seed, diameter, tolerance, slope,
                    min_radius_fraction, max_draws, call)


def family_over_sphericity(sphericities, degree, seed, diameter=DEFAULT_DIAMETER, tolerance=DEFAULT_TOLERANCE,
                           slope=DEFAULT_SLOPE, min_radius_fraction=DEFAULT_MIN_RADIUS_FRACTION,
                           max_draws=DEFAULT_MAX_DRAWS):
    """Members of one random draw at degree N, each fitted to one sphericity (Fig. 4).

    The members differ only in the amplitude alpha; a sphericity of 1 is the
    exact sphere (degree 0). Returns a list of (shape, info) in the order of
    ``sphericities``; other arguments as for :func:`generate`.
    """
    sphericities = [_check_sphericity(s, "each sphericity") for s in _check_list(sphericities, "sphericities")]
    if len(set(sphericities)) != len(sphericities):
        raise ValueError(f"sphericities must not repeat, got {sphericities}")
    degree = _check_degree(degree, all(s == 1.0 for s in sphericities))
    seed = _check_seed(seed)
    diameter, tolerance, slope, min_radius_fraction, max_draws = _check_options(
        diameter, tolerance, slope, min_radius_fraction, max_draws)
    call = _call_text("family_over_sphericity", sphericities, degree, seed, diameter, slope, min_radius_fraction)
    return _members([(s, degree) for s in sphericities], degree, seed, diameter, tolerance, slope,
                    min_radius_fraction, max_draws, call)


# ------------------------------------------------- families of one real particle
#
# The paper takes the A_nm of one scanned particle (Garboczi's database) and
# varies (Fig. 4) its sphericity by changing the coefficients and (Fig. 5) its
# degree N. These two functions do that to a given parent expansion, without
# any random draw: ``truncated`` keeps the first N degrees as scanned, and
# ``scaled_to_sphericity`` multiplies the n >= 1 terms of a truncation by one
# factor k (k = 0 the sphere, k = 1 the particle as scanned, k > 1 exaggerated)
# chosen so that the sphericity meets a target. Both rescale the result to a
# volume-equivalent diameter. The sphericity is the one ``shtools info``
# reports: ``quadrature_properties`` at its default resolution.

def _parent_coefficients(coeffs, what="parent"):
    """(N+1, N+1) complex A_nm (m >= 0) of an SHShape or a coefficient array, validated."""
    if isinstance(coeffs, SHShape):
        return np.array(coeffs.coeffs), coeffs.name
    try:
        shape = SHShape(np.asarray(coeffs), what)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{what}: not a spherical-harmonic coefficient array ({error})") from None
    return np.array(shape.coeffs), what


def _check_parent_degree(degree, parent_degree, lowest, name):
    if isinstance(degree, bool) or not isinstance(degree, numbers.Integral):
        raise ValueError(f"degree must be an integer, got {degree!r}")
    degree = int(degree)
    if not lowest <= degree <= parent_degree:
        raise ValueError(f"{name}: cannot truncate at degree {degree}: the parent has degrees 0 to "
                         f"{parent_degree} and this needs {lowest} to {parent_degree}")
    return degree


def _check_diameter(diameter):
    if isinstance(diameter, bool) or not isinstance(diameter, numbers.Real) or not math.isfinite(diameter) \
            or diameter <= 0:
        raise ValueError(f"diameter (volume-equivalent, m) must be a positive number, got {diameter!r}")
    return float(diameter)


def _at_diameter(shape, diameter):
    """``shape`` (star-shaped, checked) scaled to the volume-equivalent ``diameter`` (m)."""
    shape.check_star_shaped()
    return scale_to_diameter(shape, diameter, quadrature_properties(shape).volume)


def truncated(coeffs, degree, diameter=DEFAULT_DIAMETER):
    """The parent expansion cut at degree N, rescaled to a volume-equivalent diameter (Fig. 5).

    No refit: every kept coefficient is the parent's times one common factor
    (diameter / equivalent diameter of the truncation).

    Parameters
    ----------
    coeffs : SHShape, or (P+1, P+1) complex array of A_nm (m >= 0); any length unit.
    degree : the paper's N, 0 <= N <= P.
    diameter : volume-equivalent diameter of the result in metres (default 4 mm).

    Returns (N+1, N+1) complex A_nm in metres. Raises ValueError (ShapeError)
    for a bad degree or diameter, or if the truncation is not star-shaped.
    """
    parent, name = _parent_coefficients(coeffs)
    degree = _check_parent_degree(degree, parent.shape[0] - 1, 0, name)
    diameter = _check_diameter(diameter)
    shape = SHShape(parent[: degree + 1, : degree + 1], name)
    return np.array(_at_diameter(shape, diameter).coeffs)


def scaled_to_sphericity(coeffs, target, degree=10, diameter=DEFAULT_DIAMETER, tolerance=DEFAULT_TOLERANCE,
                         min_radius_fraction=DEFAULT_MIN_RADIUS_FRACTION):
    """The parent cut at ``degree`` with its n >= 1 terms times one factor k, so that S_r = target (Fig. 4).

    r_k = A_00 Y_0^0 + k sum_{1 <= n <= N} A_nm Y_n^m: k = 0 is the sphere, k = 1
    the truncated particle as scanned, k > 1 an exaggerated one. The factor is
    found by ``scipy.optimize.brentq`` on the measured sphericity S(k) (Eq. 12,
    ``quadrature_properties`` at its default resolution, as ``shtools info``)
    over 0 <= k <= k_max, where k_max is the factor at which the smallest radius
    reaches ``min_radius_fraction`` of the mean radius (r is linear in k; the
    minimum of the n >= 1 part is found as for the random families). brentq
    stops at |dk| ~ 1e-11, so S meets the target to ~1e-10; ``tolerance``
    (default 1e-4, absolute) is the check that must pass. The result is scaled
    to the volume-equivalent ``diameter``.

    Parameters
    ----------
    coeffs : SHShape, or (P+1, P+1) complex array of A_nm (m >= 0); any length unit.
    target : Wadell sphericity, 0 < target <= 1; 1 gives the exact sphere
        (degree 0, k = 0).
    degree : N, 2 <= N <= P (default 10, the paper's Fig. 4).
    diameter : volume-equivalent diameter of the result in metres (default 4 mm).
    tolerance : allowed |S - target| (0 < tolerance <= 0.002).
    min_radius_fraction : smallest radius allowed, as a fraction of the mean radius.

    Returns (coefficients, k): (N+1, N+1) complex A_nm in metres ((1, 1) for
    the sphere) and the factor k (float).

    Raises ValueError if the target is outside (0, 1] or below the lowest
    sphericity reachable at this degree, i.e. S(k_max) (ShapeError, a
    ValueError, for a degenerate parent or a body that is not star-shaped).
    """
    parent, name = _parent_coefficients(coeffs)
    target = _check_sphericity(target, "target sphericity")
    degree = _check_parent_degree(degree, parent.shape[0] - 1, 0 if target == 1.0 else 2, name)
    diameter, tolerance, _, min_radius_fraction, _ = _check_options(
        diameter, tolerance, DEFAULT_SLOPE, min_radius_fraction, 1)
    if target == 1.0:
        return np.array(sphere(0.5 * diameter, name).coeffs), 0.0
    # the n >= 1 part relative to A_00: _body(perturbation, k) is then the truncated parent
    # scaled to mean radius 1 with its n >= 1 terms times k (k = 1: the parent itself)
    perturbation = parent[: degree + 1, : degree + 1] / parent[0, 0].real
    perturbation[0, 0] = 0.0
    if not np.any(perturbation):
        raise ValueError(f"{name}: the parent is a sphere up to degree {degree} (no n >= 1 terms): "
                         f"no factor gives sphericity {target}")
    k, k_max, s_max = _fit(perturbation, target, min_radius_fraction)
    if k is None:
        raise ValueError(
            f"{name}: sphericity {target} is not reachable at degree {degree}: the lowest is "
            f"{s_max:.4f}, at factor k = {k_max:.4g}, where the smallest radius reaches "
            f"{min_radius_fraction:g} of the mean (give a higher target or degree, or lower min_radius_fraction)")
    shape = _at_diameter(_body(perturbation, k, name), diameter)
    achieved = quadrature_properties(shape).sphericity
    if abs(achieved - target) > tolerance:
        raise ShapeError(f"{name}: factor k = {k!r} at degree {degree} gives sphericity {achieved:.6f}, "
                         f"not {target} within {tolerance}")
    return np.array(shape.coeffs), float(k)


def min_radius_ratio(coeffs):
    """Smallest radius over the sphere / mean radius A_00 / sqrt(4 pi) of an expansion (1 for a sphere).

    coeffs : SHShape or (N+1, N+1) complex A_nm array. The minimum is searched on
    a product grid and refined by a local minimisation (as for the random
    families' amplitude limit), so it is not a sampled overestimate.
    """
    parent, _ = _parent_coefficients(coeffs)
    relative = parent / parent[0, 0].real
    relative[0, 0] = 0.0
    if not np.any(relative):
        return 1.0
    return 1.0 + _lowest_perturbation(relative)


def convexity(coeffs, level=6):
    """Volume of the body / volume of its convex hull (1 for a convex body), from its radial mesh.

    coeffs : SHShape or (N+1, N+1) complex A_nm array (star-shaped).
    level : icosphere subdivisions of the mesh (6: 40962 vertices; the ratio of
    an N = 30 Ottawa-sand grain then agrees with level 5 to 1e-3).
    """
    from .mesh import radial_mesh

    parent, name = _parent_coefficients(coeffs)
    mesh = radial_mesh(SHShape(parent, name), level)
    return float(mesh.volume / mesh.convex_hull.volume)
