"""Contact laws on the Python side: their parameters, a registry, and the linear law's own impact ODE.

A case chooses its law with ``[material] law = "hertz-mindlin" | "linear"``
(:data:`LAWS`); each law is a frozen dataclass of the ``[material]`` keys it reads,
checked on construction (:class:`LawError` names the key). The compiled kernels of
the laws are ``lsdem.kernels.laws`` (Table 1's Hertz-Mindlin, the default) and
``lsdem.kernels.linear_law`` (the linear spring-dashpot with Coulomb friction).

The linear law's impact ODE: two bodies meeting head-on at approach speed v0 (m/s),
overlap x(t) (m), x(0) = 0, x'(0) = v0, obey

    m* x'' = -max(0, k_n x + c x'),   c = 2 zeta sqrt(k_n m*),

until the overlap ends (x = 0 again). :func:`linear_impact` integrates it; the
closed forms are :func:`linear_restitution` and :func:`linear_contact_time` for the
law without the clip at zero (the damped oscillator, zeta < 1), and
:func:`linear_restitution_clipped` and :func:`linear_contact_time_clipped` with it
(Schwager & Pöschel, Granular Matter 9, 465 (2007); YADE's ``get_en_from_cn``).
Clipping makes the restitution larger: near the end of an unclipped contact the dashpot
outweighs the spring and pulls the bodies back together, taking energy the clipped law leaves
with them (it only stops pushing).
"""

import math
from dataclasses import dataclass, fields
from typing import Mapping

import numpy as np
from scipy.integrate import solve_ivp


DEFAULT_LAW = "hertz-mindlin"
LAW_KEY = "law"


class LawError(ValueError):
    """A law parameter that cannot be used; ``key`` is the case key as printed, e.g.
    ``"[material] normal_stiffness"``, and the message names it too."""

    def __init__(self, key, message):
        self.key = key
        self.detail = message
        super().__init__(message)


def _case_key(name):
    return f"[material] {name}"


def _check_number(name, value, *, gt=None, ge=None, optional=False):
    """Return value as a float, or raise LawError naming [material] name."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise LawError(_case_key(name), f"{_case_key(name)} = {value!r} must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise LawError(_case_key(name), f"{_case_key(name)} = {value!r} must be finite")
    if gt is not None and not value > gt:
        raise LawError(_case_key(name), f"{_case_key(name)} = {value!r} must be > {gt}")
    if ge is not None and not value >= ge:
        raise LawError(_case_key(name), f"{_case_key(name)} = {value!r} must be >= {ge}")
    return value


@dataclass(frozen=True)
class HertzMindlinLaw:
    """Table 1's Hertz-Mindlin law (lsdem.kernels.laws), the default; Table 2's values.

    youngs_modulus E (Pa) and poisson_ratio nu give E* = E / (2 (1 - nu^2));
    damping_normal C_n and damping_tangential C_t (dimensionless); friction mu_s and
    rolling_friction mu_r (dimensionless).
    """

    name = "hertz-mindlin"

    youngs_modulus: float = 1e7
    poisson_ratio: float = 0.3
    damping_normal: float = 0.3
    damping_tangential: float = 0.3
    friction: float = 0.3
    rolling_friction: float = 0.002

    def __post_init__(self):
        for key, value in (
            ("youngs_modulus", _check_number("youngs_modulus", self.youngs_modulus, gt=0)),
            ("poisson_ratio", _check_number("poisson_ratio", self.poisson_ratio, ge=0)),
            ("damping_normal", _check_number("damping_normal", self.damping_normal, ge=0)),
            ("damping_tangential", _check_number("damping_tangential", self.damping_tangential, ge=0)),
            ("friction", _check_number("friction", self.friction, ge=0)),
            ("rolling_friction", _check_number("rolling_friction", self.rolling_friction, ge=0)),
        ):
            object.__setattr__(self, key, value)
        if not self.poisson_ratio < 0.5:
            key = _case_key("poisson_ratio")
            raise LawError(key, f"{key} = {self.poisson_ratio!r} must be < 0.5")


@dataclass(frozen=True)
class LinearLaw:
    """The linear spring-dashpot law with Coulomb friction (lsdem.kernels.linear_law).

    Stiffness, one of two ways per direction:

    * normal_stiffness k_n (N/m) given, the same for every contact (Kawamoto's LS-DEM); or
      left out, derived per contact from youngs_modulus E (Pa) and the radii as YADE does:
      k_n = 2 E R_a R_b / (R_a + R_b), E R at a wall (linear_law.stiffness);
    * shear_stiffness k_s (N/m) given, or stiffness_ratio k_s / k_n (YADE's FrictMat.poisson)
      given; exactly one of the two.

    damping_ratio zeta and damping_ratio_tangential zeta_t (dimensionless, 1 is critical):
    c = 2 zeta sqrt(k m*) in each direction, default 0 (CundallStrack has no dashpot).
    friction mu (the Coulomb limit mu F_n^e) and rolling_friction mu_r (dimensionless).
    """

    name = "linear"

    youngs_modulus: float = 1e7
    normal_stiffness: float | None = None
    shear_stiffness: float | None = None
    stiffness_ratio: float | None = None
    damping_ratio: float = 0.0
    damping_ratio_tangential: float = 0.0
    friction: float = 0.3
    rolling_friction: float = 0.002

    def __post_init__(self):
        checked = {
            "youngs_modulus": _check_number("youngs_modulus", self.youngs_modulus, gt=0),
            "normal_stiffness": _check_number("normal_stiffness", self.normal_stiffness, gt=0, optional=True),
            "shear_stiffness": _check_number("shear_stiffness", self.shear_stiffness, ge=0, optional=True),
            "stiffness_ratio": _check_number("stiffness_ratio", self.stiffness_ratio, ge=0, optional=True),
            "damping_ratio": _check_number("damping_ratio", self.damping_ratio, ge=0),
            "damping_ratio_tangential": _check_number("damping_ratio_tangential", self.damping_ratio_tangential,
                                                      ge=0),
            "friction": _check_number("friction", self.friction, ge=0),
            "rolling_friction": _check_number("rolling_friction", self.rolling_friction, ge=0),
        }
        for key, value in checked.items():
            object.__setattr__(self, key, value)
        shear, ratio = _case_key("shear_stiffness"), _case_key("stiffness_ratio")
        if self.shear_stiffness is not None and self.stiffness_ratio is not None:
            raise LawError(shear, f"the linear law takes {shear} (N/m) or {ratio} (k_s / k_n), not both")
        if self.shear_stiffness is None and self.stiffness_ratio is None:
            raise LawError(shear, f"the linear law needs {shear} (N/m) or {ratio} (k_s / k_n)")
        if self.shear_stiffness is not None and self.normal_stiffness is None:
            raise LawError(_case_key("normal_stiffness"),
                           f"{shear} is given in N/m, so {_case_key('normal_stiffness')} (N/m) must be too "
                           f"(or give {ratio} to derive both from youngs_modulus)")

    def stiffness(self, radius_a, radius_b=math.inf):
        """(k_n, k_s) (N/m) of a contact between bodies of radii radius_a and radius_b (m);
        radius_b infinite (the default) is a wall."""
        if self.normal_stiffness is not None:
            k_n = self.normal_stiffness
            k_s = self.shear_stiffness if self.shear_stiffness is not None else self.stiffness_ratio * k_n
            return k_n, k_s
        from .kernels import linear_law  # here, not at the top: lsdem.case reads laws without numba

        return linear_law.stiffness.py_func(self.youngs_modulus, self.stiffness_ratio, float(radius_a),
                                                 float(radius_b))

    def contact_time(self, m_star, radius_a, radius_b=math.inf):
        """Duration (s) of a head-on impact of bodies of effective mass m_star (kg) and radii
        radius_a, radius_b (m) under this law (the clipped closed form; independent of speed)."""
        k_n, _ = self.stiffness(radius_a, radius_b)
        return linear_contact_time_clipped(k_n, m_star, self.damping_ratio)

    @property
    def restitution(self):
        """Normal restitution coefficient of a head-on impact (the clipped closed form)."""
        return linear_restitution_clipped(self.damping_ratio)

    def vector(self):
        """The kernels' material vector of this law (``material_vector``). The narrow phase's
        Hertz scale is E / 2 (E* at nu = 0): the equivalent overlap it finds does not depend on
        it, and the law scales the contact's force to its own."""
        return material_vector(0.5 * self.youngs_modulus, 0.0, self.friction, self.rolling_friction, 0.0, 0.0,
                               linear=self)


LAWS = {HertzMindlinLaw.name: HertzMindlinLaw, LinearLaw.name: LinearLaw}


def material_vector(effective_modulus, poisson_ratio, friction, rolling_friction, damping_normal,
                    damping_tangential, linear=None):
    """The kernels' material vector (kernels.contact_law.MATERIAL_COLUMNS,): Table 1's columns,
    then the law. ``linear`` (a LinearLaw) chooses the linear law; its Table 1 columns then serve
    only friction, rolling friction and the narrow phase's Hertz scale E* (Pa)."""
    from .kernels import contact_law as columns  # here: lsdem.case reads this module without numba

    vector = np.zeros(columns.MATERIAL_COLUMNS)
    vector[[columns.E_STAR, columns.POISSON, columns.FRICTION, columns.ROLLING, columns.DAMP_N,
            columns.DAMP_T]] = (effective_modulus, poisson_ratio, friction, rolling_friction, damping_normal,
                                damping_tangential)
    vector[columns.LAW] = columns.HERTZ_MINDLIN
    if linear is not None:
        vector[columns.LAW] = columns.LINEAR
        if linear.normal_stiffness is not None:
            k_n, k_s = linear.stiffness(1.0)  # given directly: the same for every radius
            vector[columns.NORMAL_STIFFNESS], vector[columns.SHEAR_STIFFNESS] = k_n, k_s
        vector[columns.YOUNGS_MODULUS] = linear.youngs_modulus
        vector[columns.STIFFNESS_RATIO] = linear.stiffness_ratio if linear.stiffness_ratio is not None else 0.0
        vector[columns.DAMPING_RATIO] = linear.damping_ratio
        vector[columns.DAMPING_RATIO_TANGENTIAL] = linear.damping_ratio_tangential
    return vector


def law_keys(name):
    """The [material] keys the law ``name`` reads."""
    return tuple(f.name for f in fields(law_class(name)))


def law_class(name):
    """The parameter class of the law ``name``, or LawError naming [material] law."""
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        key = _case_key(LAW_KEY)
        known = " | ".join(f'"{n}"' for n in LAWS)
        raise LawError(key, f"{key} = {name!r} must be one of {known}") from None


def make_law(name, values: Mapping):
    """The law ``name`` with the [material] values it reads (absent keys take its defaults).

    A key another law reads but this one does not (e.g. ``normal_stiffness`` with
    ``law = "hertz-mindlin"``) is an error, since it would silently do nothing; keys of
    no law (density) are left to the caller.
    """
    cls = law_class(name)
    own = law_keys(name)
    for other in LAWS:
        for key in law_keys(other):
            if key in values and key not in own:
                raise LawError(_case_key(key), f'{_case_key(key)} is a parameter of law = "{other}", '
                                               f'not of {_case_key(LAW_KEY)} = "{name}"')
    return cls(**{key: values[key] for key in own if key in values})


# --------------------------------------------------------------------------- the linear law's impact ODE

def _check_positive(what, value):
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{what} = {value!r} must be finite and > 0")


def _check_damping(value):
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"damping_ratio = {value!r} must be finite and >= 0")


def linear_impact(k_n, m_star, damping_ratio, v0, clip=True):
    """(restitution, contact duration (s)) of a head-on impact under the linear law, integrated.

    Integrates m* x'' = -max(0, k_n x + c x'), c = 2 zeta sqrt(k_n m*), from x = 0, x' = v0
    (k_n in N/m, m_star in kg, v0 > 0 the approach speed in m/s) with scipy's solve_ivp until
    the overlap x returns to zero (an event); restitution = -x'(end) / v0, duration = t(end).
    Once the clipped force is zero (k_n x + c x' = 0, a second event) it stays zero (x falls,
    x' < 0 stays), so the rest is free flight, done in closed form: t += x / |x'|.

    clip=False drops the clip (the force may pull): the damped oscillator, which for
    zeta >= 1 never returns to x = 0, so it needs zeta < 1.
    """
    _check_positive("k_n", k_n)
    _check_positive("m_star", m_star)
    _check_positive("v0", v0)
    _check_damping(damping_ratio)
    if not clip and not damping_ratio < 1.0:
        raise ValueError(f"damping_ratio = {damping_ratio!r}: an unclipped impact needs < 1 (it never ends)")
    omega0 = math.sqrt(k_n / m_star)
    c = 2.0 * damping_ratio * math.sqrt(k_n * m_star)

    def push(x, v):
        force = k_n * x + c * v
        return max(force, 0.0) if clip else force

    def rhs(t, y):
        return (y[1], -push(y[0], y[1]) / m_star)

    def separated(t, y):
        return y[0]

    separated.terminal = True
    separated.direction = -1

    def released(t, y):
        return k_n * y[0] + c * y[1]

    released.terminal = True
    released.direction = -1

    # clipped, the force reaches zero (or, at zeta = 0, the overlap ends) by pi / omega0; unclipped,
    # the overlap ends at pi / omega_d: the horizon is a few times that, to leave the events inside it
    horizon = 4.0 * math.pi / omega0 if clip else 2.0 * math.pi / (omega0 * math.sqrt(1.0 - damping_ratio ** 2))
    events = [separated, released] if clip and damping_ratio > 0.0 else [separated]
    scale = v0 / omega0  # the overlap's scale (m), for the absolute tolerance
    solution = solve_ivp(rhs, (0.0, horizon), (0.0, v0), method="DOP853", events=events,
                         rtol=1e-12, atol=(1e-14 * scale, 1e-14 * v0))
    if solution.status != 1:
        raise RuntimeError(f"the impact did not end within {horizon:.3g} s ({solution.message})")
    if solution.t_events[0].size:
        t_end = solution.t_events[0][0]
        v_end = solution.y_events[0][0][1]
        return -v_end / v0, t_end
    t_release = solution.t_events[1][0]
    x_release, v_release = solution.y_events[1][0]
    return -v_release / v0, t_release + x_release / -v_release


def linear_restitution(damping_ratio):
    """Restitution of the unclipped linear law, exp(-pi zeta / sqrt(1 - zeta^2)) for zeta < 1;
    0 for zeta >= 1 (an overdamped oscillator never comes back out)."""
    _check_damping(damping_ratio)
    if damping_ratio >= 1.0:
        return 0.0
    return math.exp(-math.pi * damping_ratio / math.sqrt(1.0 - damping_ratio ** 2))


def linear_contact_time(k_n, m_star, damping_ratio):
    """Contact duration (s) of the unclipped linear law, pi / (omega_0 sqrt(1 - zeta^2)),
    omega_0 = sqrt(k_n / m*) (k_n in N/m, m_star in kg); infinite for zeta >= 1."""
    _check_positive("k_n", k_n)
    _check_positive("m_star", m_star)
    _check_damping(damping_ratio)
    if damping_ratio >= 1.0:
        return math.inf
    return math.pi / (math.sqrt(k_n / m_star) * math.sqrt(1.0 - damping_ratio ** 2))


def damping_ratio_for_restitution(restitution):
    """zeta of the unclipped linear law for a restitution 0 < e <= 1: -ln e / sqrt(pi^2 + ln^2 e)."""
    if not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution = {restitution!r} must be in (0, 1]")
    log = math.log(restitution)
    return -log / math.sqrt(math.pi ** 2 + log ** 2)


def _release_phase(damping_ratio):
    """omega_0 t_r (dimensionless): when the clipped force reaches zero, k_n x + c x' = 0."""
    z = damping_ratio
    if z < 1.0:
        # the oscillator's phase omega_d t_r = pi - 2 asin zeta
        return (math.pi - 2.0 * math.asin(z)) / math.sqrt(1.0 - z * z)
    if z == 1.0:
        return 2.0  # the limit of both neighbouring forms
    root = math.sqrt(z * z - 1.0)
    return math.log((z + root) / (z - root)) / root


def linear_restitution_clipped(damping_ratio):
    """Restitution of the linear law clipped at zero force, exp(-zeta omega_0 t_r), for any zeta >= 0.

    t_r is the time the force reaches zero: omega_0 t_r = (pi - 2 asin zeta) / sqrt(1 - zeta^2)
    for zeta < 1, 2 at zeta = 1, ln((zeta + r) / (zeta - r)) / r with r = sqrt(zeta^2 - 1) beyond;
    the speed then is v0 exp(-zeta omega_0 t_r) and stays (Schwager & Pöschel 2007).
    """
    _check_damping(damping_ratio)
    return math.exp(-damping_ratio * _release_phase(damping_ratio))


def linear_contact_time_clipped(k_n, m_star, damping_ratio):
    """Duration (s) of a clipped linear impact until the overlap ends: t_r + 2 zeta / omega_0.

    After the force reaches zero at t_r the bodies fly apart freely; at that moment
    x / |x'| = c / k_n = 2 zeta / omega_0, which is the time left (k_n in N/m, m_star in kg).
    """
    _check_positive("k_n", k_n)
    _check_positive("m_star", m_star)
    _check_damping(damping_ratio)
    omega0 = math.sqrt(k_n / m_star)
    return (_release_phase(damping_ratio) + 2.0 * damping_ratio) / omega0
