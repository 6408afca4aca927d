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
