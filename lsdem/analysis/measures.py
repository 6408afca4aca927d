"""Array measures of a drum run (paper Section 3, Eqs. 13-15, and Section 4).

Pure numpy/scipy functions of plain arrays; none of them knows which engine
made the run.  Conventions (DESIGN.md §3): SI units, drum axis z, gravity -y,
so the drum cross-section is the x-y plane; species 0 = blue, 1 = red;
quaternions (w, x, y, z) body -> world.  Degrees appear only in
:class:`ReposeResult.angle_deg`.

Contents
--------
lacey_index, lacey_series      Lacey mixing index, Eqs. (13)-(14)
fit_mixing_rate, mixing_curve  mixing rate M_r of Eq. (15), its error and residual; the model
repose_angle, repose_series    dynamic angle of repose from the free surface
coordination_number            particle-particle and particle-wall contacts per particle
kinetic_energies, window_mean  translational/rotational energy, time-window averages
normal_force_pdf               PDF of f/<f> on log-spaced bins
velocity_field                 binned mean speed in the x-y cross-section
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit
from scipy.special import erf, erfinv

from ..state import rotate_inverse

__all__ = [
    "LaceyResult",
    "lacey_index",
    "lacey_series",
    "MixingFit",
    "MIXING_MODELS",
    "fit_mixing_rate",
    "mixing_curve",
    "ReposeResult",
    "repose_angle",
    "repose_series",
    "CoordinationResult",
    "coordination_number",
    "kinetic_energies",
    "window_mean",
    "normal_force_pdf",
    "VelocityField",
    "velocity_field",
]


# --------------------------------------------------------------------------- validation


def _float_array(name, value, ndim=None, last=None, allow_empty=False):
    arr = np.asarray(value, dtype=np.float64)
    if ndim is not None and arr.ndim not in np.atleast_1d(ndim):
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
        raise ValueError(f"{name} must have a last axis of length {last}, got shape {arr.shape}")
    if not allow_empty and arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def positive_scalar(name, value):
    """``value`` as a float; ValueError naming ``name`` unless it is positive and finite. The
    argument check of the measures and of analysis.figures."""
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


def _species_array(species, n):
    sp = np.asarray(species)
    if sp.shape != (n,):
        raise ValueError(f"species must have shape ({n},), got {sp.shape}")
    if sp.dtype.kind == "f":
        if not np.all(np.isfinite(sp)) or not np.all(sp == np.round(sp)):
            raise ValueError("species must hold the integers 0 and 1 only")
    elif sp.dtype.kind not in "iub":
        raise ValueError(f"species must be integers 0/1, got dtype {sp.dtype}")
    sp = sp.astype(np.int64)
    bad = (sp != 0) & (sp != 1)
    if np.any(bad):
        raise ValueError(
            f"species must be 0 (blue) or 1 (red); found {np.unique(sp[bad]).tolist()}"
        )
    return sp


# --------------------------------------------------------------------------- Lacey index


@dataclass(frozen=True)
class LaceyResult:
    """Lacey mixing index of one frame, Eqs. (13)-(14).

    M               (S0_2 - S2) / (S0_2 - Sr_2): 0 segregated, 1 randomly mixed
    S2              weighted variance of the red share over the occupied cubes
    S0_2            p (1 - p), the variance of a fully segregated bed
    Sr_2            p (1 - p) / N_a, the variance of a random mixture
    N_a             mean number of particles per occupied cube
    occupied_cubes  number of cubes holding at least one particle centre
    p               share of species 1 (red) in the whole bed (by volume or count)
    """

    M: float
    S2: float
    S0_2: float
    Sr_2: float
    N_a: float
    occupied_cubes: int
    p: float


def _check_by(by):
    if by not in ("volume", "number"):
        raise ValueError(f'by must be "volume" or "number", got {by!r}')


def _lacey_validated(position, species, volume, cube_size, by, origin):
    # Cubes are keyed by their integer grid index; np.unique over the index rows
    # avoids allocating the (mostly empty) full grid of the drum's bounding box.
    cell = np.floor((position - origin) / cube_size).astype(np.int64)
    _, cube, count = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    cube = cube.ravel()
    n_cubes = count.size
    red = species == 1
    weight = volume if by == "volume" else np.ones_like(volume)
    total_w = np.bincount(cube, weights=weight, minlength=n_cubes)
    red_w = np.bincount(cube, weights=weight * red, minlength=n_cubes)

    p = float(red_w.sum() / total_w.sum())
    if p <= 0.0 or p >= 1.0:
        raise ValueError(
            "the Lacey index needs both species in the bed; this bed holds only species "
            f"{int(round(p))}"
        )
    a = red_w / total_w
    k = count / count.sum()
    s2 = float(np.sum(k * (a - p) ** 2) / np.sum(k))
    s0 = p * (1.0 - p)
    n_a = position.shape[0] / n_cubes
    sr = s0 / n_a
    if s0 - sr <= 0.0:
        raise ValueError(
            "every occupied cube holds a single particle (N_a = 1), so S0^2 = Sr^2 and the "
            f"Lacey index is undefined; use a larger cube_size than {cube_size}"
        )
    return LaceyResult(
        M=float((s0 - s2) / (s0 - sr)),
        S2=s2,
        S0_2=s0,
        Sr_2=sr,
        N_a=float(n_a),
        occupied_cubes=int(n_cubes),
        p=p,
    )


def _lacey_inputs(species, volume, cube_size, by, n):
    _check_by(by)
    cube_size = positive_scalar("cube_size", cube_size)
    sp = _species_array(species, n)
    vol = _float_array("volume", volume, ndim=1)
    if vol.shape != (n,):
        raise ValueError(f"volume must have shape ({n},), got {vol.shape}")
    if np.any(vol <= 0.0):
        raise ValueError("volume must be positive for every particle")
    return sp, vol, cube_size


def _origin_array(origin):
    o = _float_array("origin", origin, ndim=1)
    if o.shape != (3,):
        raise ValueError(f"origin must have shape (3,), got {o.shape}")
    return o


def lacey_index(position, species, volume, cube_size, by="volume", origin=None):
    """Lacey mixing index of one frame (Eqs. 13-14).

    Space is cut into cubes of side ``cube_size`` on a grid anchored at ``origin``;
    each particle belongs to the cube holding its centre.  k_i is the share of all
    particles (by count) in cube i, a_i the share of species 1 in cube i, ā the same
    share over the whole bed, and p = ā.  Then S² = Σ k_i (a_i − ā)² / Σ k_i,
    S0² = p(1 − p), Sr² = p(1 − p)/N_a with N_a the mean particle count of the
    occupied cubes, and M = (S0² − S²)/(S0² − Sr²).  Empty cubes have k_i = 0 and
    drop out, as in the paper.

    Parameters
    ----------
    position : (N, 3) float, m. Particle centres.
    species : (N,) int, 0 (blue) or 1 (red).
    volume : (N,) float, m³. Particle volumes (used when ``by="volume"``).
    cube_size : float, m. Side of the sampling cubes (the paper uses 3 D_s).
    by : "volume" (the paper: a_i, ā are volume shares) or "number" (count shares).
    origin : (3,) float, m, optional. A corner of the grid; default: the minimum
        corner of ``position``.

    Returns
    -------
    LaceyResult

    Raises
    ------
    ValueError
        Bad shapes, empty input, species not 0/1, non-positive volumes or cube
        size, a one-species bed, or a grid so fine that N_a = 1.
    """
    pos = _float_array("position", position, ndim=2, last=3)
    sp, vol, cube_size = _lacey_inputs(species, volume, cube_size, by, pos.shape[0])
    o = pos.min(axis=0) if origin is None else _origin_array(origin)
    return _lacey_validated(pos, sp, vol, cube_size, by, o)


def lacey_series(positions, species, volume, cube_size, by="volume", origin=None):
    """Lacey index M of every frame, on one grid shared by all frames.

    Parameters
    ----------
    positions : (F, N, 3) float, m.
    species, volume, cube_size, by : as :func:`lacey_index`.
    origin : (3,) float, m, optional. Default: the minimum corner over all frames,
        so the grid does not move with the bed from frame to frame.

    Returns
    -------
    (F,) float ndarray of M.
    """
    pos = _float_array("positions", positions, ndim=3, last=3)
    sp, vol, cube_size = _lacey_inputs(species, volume, cube_size, by, pos.shape[1])
    o = pos.reshape(-1, 3).min(axis=0) if origin is None else _origin_array(origin)
    return np.array(
        [_lacey_validated(frame, sp, vol, cube_size, by, o).M for frame in pos]
    )


# --------------------------------------------------------------------------- mixing rate


def mixing_curve(time, rate, M0=0.0, t0=0.0):
    """Eq. (15) with M_f = 1: M0 + (1 − M0) erf(M_r (t − t0)); time (F,) s, rate 1/s. Returns (F,)."""
    return M0 + (1.0 - M0) * erf(rate * (np.asarray(time, dtype=np.float64) - t0))


MIXING_MODELS = {False: "erf(M_r t)", True: "M0 + (1 - M0) erf(M_r t)"}
"""The ``model`` text of a :class:`MixingFit`: Eq. (15) with M_0 = 0, or with M_0 measured."""


@dataclass(frozen=True)
class MixingFit:
    """A fit of Eq. (15) to a Lacey curve.

    rate       M_r, 1/s
    stderr     standard error of M_r, 1/s (with a measured M0, its share of M0's noise included)
    residual   RMS of M − model over the fitted frames (Lacey units): the noise plus the misfit
    M0         the unmixed index the model starts from (0, or the first frame's M)
    model      the model's formula, one of :data:`MIXING_MODELS`
    frames     number of frames fitted
    """

    rate: float
    stderr: float
    residual: float
    M0: float
    model: str
    frames: int


def fit_mixing_rate(time, M, t0=0.0, fit_m0=False):
    """Mixing rate M_r of Eq. (15), M(t) = M_0 + (1 − M_0) erf(M_r (t − t0)), M_f = 1.

    ``fit_m0=False`` (the paper's definition): M_0 = 0.  ``fit_m0=True``: M_0 is the
    measured index of the first frame at t ≥ t0 (a small drum's first frame is
    already partly mixed, where the cubes straddle the interface), and only M_r
    is fitted.

    A least-squares fit (scipy.optimize.curve_fit) over the frames with t ≥ t0 —
    before t0 the drum has not started mixing and Eq. (15) does not apply.  The
    noise level is unknown, so the covariance is scaled by the residual variance
    (``absolute_sigma=False``).  A measured M_0 carries that noise too; its
    share of the error of M_r, |∂M_r/∂M_0| σ with σ² the residual variance and
    ∂M_r/∂M_0 = −(JᵀJ)⁻¹ Jᵀ (1 − erf(M_r t)) from the normal equations, is added
    in quadrature.

    Parameters
    ----------
    time : (F,) float, s.
    M : (F,) float, Lacey index at ``time``.
    t0 : float, s. Start of rotation.
    fit_m0 : bool. Start the model from the first frame's M instead of 0.

    Returns
    -------
    MixingFit.

    Raises
    ------
    ValueError
        Mismatched or non-finite input, fewer than two frames at t > t0, a first
        frame already mixed (M_0 ≥ 1), or a fit that does not converge.
    """
    t = _float_array("time", time, ndim=1)
    m = _float_array("M", M, ndim=1)
    if t.shape != m.shape:
        raise ValueError(f"time and M must have the same shape, got {t.shape} and {m.shape}")
    t0 = float(t0)
    if not np.isfinite(t0):
        raise ValueError("t0 must be finite")
    keep = t >= t0
    t, m = t[keep], m[keep]
    if np.count_nonzero(t > t0) < 2:
        raise ValueError("fit_mixing_rate needs at least two frames after t0")
    m0 = 0.0
    if fit_m0:
        m0 = float(m[np.argmin(t)])
        if m0 >= 1.0:
            raise ValueError(f"the first frame is already mixed (M0 = {m0:.3g}): Eq. (15) has nothing to fit")

    # Start from the half-mixing time: M0 + (1 - M0) erf(M_r t_half) = (1 + M0) / 2.
    span = t.max() - t0
    above = np.nonzero(m >= 0.5 * (1.0 + m0))[0]
    t_half = t[above[0]] - t0 if above.size and t[above[0]] > t0 else span / 2.0
    guess = erfinv(0.5) / t_half
    try:
        popt, pcov = curve_fit(
            lambda tt, rate: mixing_curve(tt, rate, m0, t0),
            t,
            m,
            p0=[guess],
            bounds=(0.0, np.inf),
        )
    except RuntimeError as exc:
        raise ValueError(f"the erf fit of Eq. (15) did not converge: {exc}") from exc
    rate = float(popt[0])
    misfit = m - mixing_curve(t, rate, m0, t0)
    variance = float(np.sum(misfit ** 2)) / max(t.size - 1, 1)
    error2 = float(pcov[0, 0])
    if fit_m0:
        tau = t - t0
        jacobian = (1.0 - m0) * tau * (2.0 / np.sqrt(np.pi)) * np.exp(-(rate * tau) ** 2)
        normal = float(jacobian @ jacobian)
        if normal > 0.0:
            sensitivity = -float(jacobian @ (1.0 - erf(rate * tau))) / normal
            error2 += sensitivity ** 2 * variance
    stderr = float(np.sqrt(error2)) if np.isfinite(error2) else float("nan")
    return MixingFit(rate, stderr, float(np.sqrt(np.mean(misfit ** 2))), m0, MIXING_MODELS[bool(fit_m0)],
                     int(t.size))


# --------------------------------------------------------------------------- angle of repose


@dataclass(frozen=True)
class ReposeResult:
    """Dynamic angle of repose of one frame.

    angle_deg   degrees(atan(|slope|)) of the fitted free-surface line
    slope       dy/dx of the line (its sign gives the sense of the incline)
    intercept   y of the line at x = 0, m
    surface_x   (K,) m, x of the surface points used in the fit
    surface_y   (K,) m, y of those points (top of the highest particle per column)
    """

    angle_deg: float
    slope: float
    intercept: float
    surface_x: np.ndarray
    surface_y: np.ndarray


_MIN_FIT_COLUMNS = 3


def _surface_columns(x, top, radius, column_width):
    """Highest particle per x-column: its x, its top y + r and its r, each (C,)."""
    lo = x.min()
    col = np.floor((x - lo) / column_width).astype(np.int64)
    # Sort by column, then by top, so the last entry of each column is its highest.
    order = np.lexsort((top, col))
    col_sorted = col[order]
    last = np.nonzero(np.diff(col_sorted, append=col_sorted[-1] + 1))[0]
    pick = order[last]
    return x[pick], top[pick], radius[pick]


def _chord_from_line(slope, intercept, drum_radius):
    """x-range where the line y = slope x + intercept lies inside the drum circle."""
    # (1 + s²) x² + 2 s c x + c² − R² = 0
    a = 1.0 + slope**2
    b = 2.0 * slope * intercept
    c = intercept**2 - drum_radius**2
    disc = b * b - 4.0 * a * c
    if disc <= 0.0:
        return None
    root = np.sqrt(disc)
    return (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)


def _repose_validated(pos, radius, drum_radius, column_width, central_fraction, wall_margin):
    x = pos[:, 0]
    top = pos[:, 1] + radius
    sx, sy, r_top = _surface_columns(x, top, radius, column_width)

    # A column whose top particle touches the drum is bounded by the wall, not by a
    # free surface (a bed filled past the axis, or material lifted along the rising
    # wall); it carries no slope.  The test is radial, not vertical, because near
    # x = ±R the wall is nearly vertical and a vertical gap says nothing.
    touching = np.hypot(sx, sy - r_top) + r_top >= drum_radius - wall_margin
    sx, sy = sx[~touching], sy[~touching]
    if sx.size < _MIN_FIT_COLUMNS:
        return None

    # First guess of the chord: the span of the free-surface columns.  Then use the
    # chord where the fitted line meets the drum, which does not depend on how much
    # of the surface near the walls was kept, and refit until the selection settles.
    lo, hi = sx.min(), sx.max()
    selected = None
    fit = None
    for _ in range(5):
        mid, half = 0.5 * (lo + hi), 0.5 * central_fraction * (hi - lo)
        chosen = np.abs(sx - mid) <= half
        if np.count_nonzero(chosen) < _MIN_FIT_COLUMNS:
            return None
        if selected is not None and np.array_equal(chosen, selected):
            break
        selected = chosen
        slope, intercept = np.polyfit(sx[chosen], sy[chosen], 1)
        fit = (float(slope), float(intercept))
        chord = _chord_from_line(fit[0], fit[1], drum_radius)
        if chord is None:
            return None
        lo, hi = chord
    slope, intercept = fit
    return ReposeResult(
        angle_deg=float(np.degrees(np.arctan(abs(slope)))),
        slope=slope,
        intercept=intercept,
        surface_x=sx[selected].copy(),
        surface_y=sy[selected].copy(),
    )


def _repose_options(radius, n, drum_radius, column_width, central_fraction, wall_margin):
    r = _float_array("radius", radius, ndim=1)
    if r.shape != (n,):
        raise ValueError(f"radius must have shape ({n},), got {r.shape}")
    if np.any(r < 0.0):
        raise ValueError("radius must be non-negative")
    drum_radius = positive_scalar("drum_radius", drum_radius)
    mean_d = 2.0 * float(r.mean())
    if column_width is None:
        if mean_d <= 0.0:
            raise ValueError("column_width is needed when all radii are zero")
        column_width = 2.0 * mean_d
    column_width = positive_scalar("column_width", column_width)
    central_fraction = float(central_fraction)
    if not 0.0 < central_fraction <= 1.0:
        raise ValueError(f"central_fraction must lie in (0, 1], got {central_fraction}")
    if wall_margin is None:
        wall_margin = mean_d
    wall_margin = float(wall_margin)
    if not np.isfinite(wall_margin) or wall_margin < 0.0:
        raise ValueError(f"wall_margin must be non-negative, got {wall_margin}")
    return r, drum_radius, column_width, central_fraction, wall_margin


def repose_angle(
    position,
    radius,
    drum_radius,
    column_width=None,
    central_fraction=0.6,
    wall_margin=None,
):
    """Dynamic angle of repose from the free surface in the x-y cross-section.

    Method: particles are projected on x-y (the drum axis z is flattened) and cut
    into vertical columns of width ``column_width`` in x.  In each column the
    surface point is the top of the highest particle, (x, y + r) of that particle;
    using its own x rather than the column centre keeps the points on the surface
    even where the column is much wider than a particle.  Columns whose top
    particle comes within ``wall_margin`` of the drum wall (|centre| + r ≥ R −
    margin) are bounded by the wall, not by a free surface, and are dropped.  The chord is first the x-span of the remaining columns, then the
    segment where the fitted line meets the drum circle; only the surface points
    in the central ``central_fraction`` of the chord are fitted by least squares
    (the surface bends near the walls: the S-shape of a cascading bed), and the fit
    is repeated until the selection no longer changes.

    Parameters
    ----------
    position : (N, 3) float, m. Particle centres.
    radius : (N,) float, m. Volume-equivalent radii (tops are y + r).
    drum_radius : float, m.
    column_width : float, m, optional. Default 2 mean diameters: wide enough that
        a column's top particle sits at the surface, narrow enough to resolve it.
    central_fraction : float in (0, 1]. Share of the chord kept for the fit.
    wall_margin : float, m, optional. Default 1 mean diameter.

    Returns
    -------
    ReposeResult

    Raises
    ------
    ValueError
        Bad input, or fewer than 3 surface columns in the central part of the chord.
    """
    pos = _float_array("position", position, ndim=2, last=3)
    opts = _repose_options(radius, pos.shape[0], drum_radius, column_width, central_fraction,
                           wall_margin)
    result = _repose_validated(pos, *opts)
    if result is None:
        raise ValueError(
            "no free-surface line could be fitted: fewer than "
            f"{_MIN_FIT_COLUMNS} surface columns in the central part of the chord"
        )
    return result


def repose_series(positions, radius, drum_radius, **options):
    """Angle of repose (degrees) of every frame; NaN where no line can be fitted.

    Parameters
    ----------
    positions : (F, N, 3) float, m.
    radius : (N,) float, m.
    drum_radius : float, m.
    **options : ``column_width``, ``central_fraction``, ``wall_margin`` of
        :func:`repose_angle`.

    Returns
    -------
    (F,) float ndarray, degrees.
    """
    allowed = {"column_width", "central_fraction", "wall_margin"}
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"unknown repose options {sorted(unknown)}; allowed: {sorted(allowed)}")
    pos = _float_array("positions", positions, ndim=3, last=3)
    opts = _repose_options(
        radius,
        pos.shape[1],
        drum_radius,
        options.get("column_width"),
        options.get("central_fraction", 0.6),
        options.get("wall_margin"),
    )
    out = np.full(pos.shape[0], np.nan)
    for f, frame in enumerate(pos):
        result = _repose_validated(frame, *opts)
        if result is not None:
            out[f] = result.angle_deg
    return out


# --------------------------------------------------------------------------- coordination


@dataclass(frozen=True)
class CoordinationResult:
    """Mean contacts per particle, per frame.

    particle  (F,) 2 × (distinct particle-particle pairs) / N
    wall      (F,) (distinct particle-wall pairs) / N
    """

    particle: np.ndarray
    wall: np.ndarray


def coordination_number(frame_offset, i, j, n_particles):
    """Average coordination numbers from per-frame CSR contact lists.

    A concave pair touching in two patches has two rows with the same (i, j); it
    counts as one neighbour, so pairs are de-duplicated (unordered, per frame).
    Walls (j < 0) are likewise counted once per (particle, wall id).

    Parameters
    ----------
    frame_offset : (F + 1,) int. Rows frame_offset[f]:frame_offset[f+1] belong to frame f.
    i : (M,) int, particle ids in [0, N).
    j : (M,) int, particle ids in [0, N) or negative wall ids.
    n_particles : int, N.

    Returns
    -------
    CoordinationResult
    """
    n = int(n_particles)
    if n <= 0:
        raise ValueError(f"n_particles must be positive, got {n_particles}")
    off = np.asarray(frame_offset)
    ii = np.asarray(i)
    jj = np.asarray(j)
    for name, arr in (("frame_offset", off), ("i", ii), ("j", jj)):
        if arr.ndim != 1:
            raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
        if arr.size and arr.dtype.kind not in "iu":
            raise ValueError(f"{name} must be integers, got dtype {arr.dtype}")
    if off.size < 2:
        raise ValueError("frame_offset must hold at least two entries (one frame)")
    off = off.astype(np.int64)
    ii = ii.astype(np.int64)
    jj = jj.astype(np.int64)
    if ii.shape != jj.shape:
        raise ValueError(f"i and j must have the same length, got {ii.size} and {jj.size}")
    if off[0] != 0 or off[-1] != ii.size or np.any(np.diff(off) < 0):
        raise ValueError(
            "frame_offset must start at 0, be non-decreasing and end at len(i) "
            f"= {ii.size}"
        )
    if np.any((ii < 0) | (ii >= n)):
        raise ValueError(f"i must hold particle ids in [0, {n})")
    if np.any(jj >= n):
        raise ValueError(f"j must hold particle ids < {n} or negative wall ids")
    if np.any(ii == jj):
        raise ValueError("a particle cannot be in contact with itself (i == j)")

    n_frames = off.size - 1
    frame = np.repeat(np.arange(n_frames), np.diff(off))
    pp = jj >= 0
    lo = np.minimum(ii[pp], jj[pp])
    hi = np.maximum(ii[pp], jj[pp])
    pairs = np.unique(np.stack([frame[pp], lo, hi], axis=1), axis=0)
    walls = np.unique(np.stack([frame[~pp], ii[~pp], jj[~pp]], axis=1), axis=0)
    n_pairs = np.bincount(pairs[:, 0], minlength=n_frames) if pairs.size else np.zeros(n_frames)
    n_walls = np.bincount(walls[:, 0], minlength=n_frames) if walls.size else np.zeros(n_frames)
    return CoordinationResult(
        particle=2.0 * n_pairs.astype(np.float64) / n,
        wall=n_walls.astype(np.float64) / n,
    )


# --------------------------------------------------------------------------- energies


def kinetic_energies(mass, velocity, angular_velocity, quaternion, inertia=None, radius=None):
    """Total translational and rotational kinetic energy of every frame.

    E_t = ½ Σ m |v|²;  E_r = ½ Σ_k I_k ω_body,k² with ω_body = Rᵀ ω_world, R the
    body -> world rotation of the (renormalised) quaternion and I_k the principal
    moments.  Without ``inertia`` particles are treated as solid spheres,
    I = 0.4 m r², for which the orientation does not matter.

    Parameters
    ----------
    mass : (N,) float, kg.
    velocity : (F, N, 3) float, m/s.
    angular_velocity : (F, N, 3) float, rad/s, world frame.
    quaternion : (F, N, 4) float, (w, x, y, z) body -> world; may be None when
        ``inertia`` is None.
    inertia : (N, 3) float, kg m², principal moments in the body frame, or None.
    radius : (N,) float, m; required when ``inertia`` is None.

    Returns
    -------
    (translational, rotational) : two (F,) float ndarrays, J.
    """
    m = _float_array("mass", mass, ndim=1)
    n = m.size
    if np.any(m <= 0.0):
        raise ValueError("mass must be positive")
    v = _float_array("velocity", velocity, ndim=3, last=3)
    w = _float_array("angular_velocity", angular_velocity, ndim=3, last=3)
    if v.shape[1] != n:
        raise ValueError(f"velocity must have shape (F, {n}, 3), got {v.shape}")
    if w.shape != v.shape:
        raise ValueError(
            f"angular_velocity must have the shape of velocity {v.shape}, got {w.shape}"
        )
    translational = 0.5 * np.einsum("n,fn->f", m, np.einsum("fni,fni->fn", v, v))

    if inertia is None:
        if radius is None:
            raise ValueError("kinetic_energies needs inertia or, for solid spheres, radius")
        r = _float_array("radius", radius, ndim=1)
        if r.shape != (n,):
            raise ValueError(f"radius must have shape ({n},), got {r.shape}")
        moment = 0.4 * m * r**2
        if quaternion is not None:
            q = _float_array("quaternion", quaternion, ndim=3, last=4)
            if q.shape[:2] != v.shape[:2]:
                raise ValueError(
                    f"quaternion must have shape {v.shape[:2] + (4,)}, got {q.shape}"
                )
        rotational = 0.5 * np.einsum("n,fn->f", moment, np.einsum("fni,fni->fn", w, w))
        return translational, rotational

    inert = _float_array("inertia", inertia, ndim=2, last=3)
    if inert.shape != (n, 3):
        raise ValueError(f"inertia must have shape ({n}, 3), got {inert.shape}")
    if np.any(inert < 0.0):
        raise ValueError("principal moments of inertia must be non-negative")
    if quaternion is None:
        raise ValueError("quaternion is needed to rotate omega into the principal frame")
    q = _float_array("quaternion", quaternion, ndim=3, last=4)
    if q.shape[:2] != v.shape[:2]:
        raise ValueError(f"quaternion must have shape {v.shape[:2] + (4,)}, got {q.shape}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("quaternion contains zero-length entries")
    # Stored quaternions drift off unit length slightly; an unnormalised one would
    # scale ω_body by |q|².
    w_body = rotate_inverse(q / norm, w)
    rotational = 0.5 * np.einsum("nk,fnk->f", inert, w_body**2)
    return translational, rotational


def window_mean(time, values, t0, t1):
    """Mean of ``values`` over the frames with t0 ≤ time ≤ t1.

    Parameters
    ----------
    time : (F,) float, s.
    values : (F, ...) float.
    t0, t1 : floats, s, t0 ≤ t1.

    Returns
    -------
    float when ``values`` is (F,), else an ndarray of shape values.shape[1:].
    NaN in the window propagates (use it to see that a frame had no value).
    """
    t = _float_array("time", time, ndim=1)
    vals = np.asarray(values, dtype=np.float64)
    if vals.ndim == 0 or vals.shape[0] != t.size:
        raise ValueError(f"values must have a first axis of length {t.size}, got {vals.shape}")
    t0, t1 = float(t0), float(t1)
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 < t0:
        raise ValueError(f"need finite t0 <= t1, got t0={t0}, t1={t1}")
    inside = (t >= t0) & (t <= t1)
    if not np.any(inside):
        raise ValueError(f"no frame lies in the window [{t0}, {t1}] s")
    mean = vals[inside].mean(axis=0)
    return float(mean) if np.ndim(mean) == 0 else mean


# --------------------------------------------------------------------------- force PDF


def normal_force_pdf(normal_force, bins=30, range=None):  # noqa: A002 (numpy's name)
    """Probability density of f/⟨f⟩ on log-spaced bins (paper Fig. 17).

    Zero and negative forces (rows of touching-but-unloaded or tensile records)
    are excluded before anything else, and ⟨f⟩ is the mean of the positive ones.
    Bin edges are log-spaced over [min, max] of f/⟨f⟩, or over ``range``.
    density = counts / (n · width) with n the number of positive forces, so
    Σ density · width = 1 when the bins cover all samples (with a narrower
    ``range`` it is the share of samples inside it).

    Parameters
    ----------
    normal_force : (M,) float, N.
    bins : int, number of bins B.
    range : (lo, hi) of f/⟨f⟩, 0 < lo < hi, optional.

    Returns
    -------
    (bin_centres, density) : two (B,) float ndarrays; centres are the geometric
        means of the bin edges.
    """
    f = _float_array("normal_force", normal_force, ndim=1)
    b = int(bins)
    if b != bins or b < 1:
        raise ValueError(f"bins must be a positive integer, got {bins}")
    f = f[f > 0.0]
    if f.size == 0:
        raise ValueError("normal_force holds no positive force")
    x = f / f.mean()
    if range is None:
        lo, hi = float(x.min()), float(x.max())
        if hi <= lo:
            raise ValueError("all positive forces are equal; their PDF has no width")
    else:
        lo, hi = (float(v) for v in range)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0.0 or hi <= lo:
            raise ValueError(f"range must satisfy 0 < lo < hi, got {range}")
    edges = np.geomspace(lo, hi, b + 1)
    counts, _ = np.histogram(x, bins=edges)
    density = counts / (x.size * np.diff(edges))
    centres = np.sqrt(edges[:-1] * edges[1:])
    return centres, density


# --------------------------------------------------------------------------- velocity field


@dataclass(frozen=True)
class VelocityField:
    """Binned mean speed in the drum cross-section.

    x_edges     (nx + 1,) m
    y_edges     (ny + 1,) m
    mean_speed  (nx, ny) m/s, mean |v| of the samples in each bin, NaN where empty
    count       (nx, ny) int, number of particle-frame samples per bin
    """

    x_edges: np.ndarray
    y_edges: np.ndarray
    mean_speed: np.ndarray
    count: np.ndarray


def velocity_field(position, velocity, drum_radius, bins=20):
    """Mean particle speed |v| (all three components) on an x-y grid over [−R, R]².

    Every particle in every given frame is one sample, binned by its centre's
    (x, y); samples outside the square are ignored.

    Parameters
    ----------
    position : (F, N, 3) or (N, 3) float, m.
    velocity : same shape as ``position``, m/s.
    drum_radius : float, m (R).
    bins : int, number of bins per axis (nx = ny = bins).

    Returns
    -------
    VelocityField
    """
    pos = _float_array("position", position, ndim=(2, 3), last=3)
    vel = _float_array("velocity", velocity, ndim=(2, 3), last=3)
    if pos.shape != vel.shape:
        raise ValueError(
            f"position and velocity must have the same shape, got {pos.shape} and {vel.shape}"
        )
    R = positive_scalar("drum_radius", drum_radius)
    nb = int(bins)
    if nb != bins or nb < 1:
        raise ValueError(f"bins must be a positive integer, got {bins}")
    pos = pos.reshape(-1, 3)
    speed = np.linalg.norm(vel.reshape(-1, 3), axis=1)
    edges = np.linspace(-R, R, nb + 1)
    count, _, _ = np.histogram2d(pos[:, 0], pos[:, 1], bins=[edges, edges])
    total, _, _ = np.histogram2d(pos[:, 0], pos[:, 1], bins=[edges, edges], weights=speed)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.where(count > 0, count, 1.0), np.nan)
    return VelocityField(
        x_edges=edges.copy(),
        y_edges=edges.copy(),
        mean_speed=mean,
        count=count.astype(np.int64),
    )
