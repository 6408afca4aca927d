"""lsdem's contact parameters (Table 1, Table 2) mapped onto LIGGGHTS' and YADE's.

Everything an engine deck needs besides geometry and particles, with the reason
for each value, so a deck header can print the table and a test can check it.

The damping map
---------------
lsdem's normal law (lsdem/kernels/laws.py) is Table 1 with the force clipped at
zero::

    F_n = max(0, 4/3 E* sqrt(R*) d^1.5 + C_n sqrt(8 m* E* sqrt(R* d)) d')

Its restitution coefficient depends on C_n only (not on E*, R*, m* or the
impact speed: the law is scale free); :func:`restitution` integrates it as an ODE
(:func:`impact_ode`, also the reference of the solver's impact tests; checked against
a two-body ODE and the closed-form Hertz duration in tests/reference/test_impact.py):
C_n = 0.3 gives e = 0.4231 clipped and 0.3352 unclipped.

* LIGGGHTS ``model hertz`` takes a restitution coefficient e_L and damps with
  gamma_n = 2 sqrt(5/6) beta sqrt(m* S_n), S_n = 2 Y* sqrt(R* d),
  beta = -ln e_L / sqrt(ln^2 e_L + pi^2); Table 1's damping is
  2 C_n sqrt(m* S_n), so the same force needs sqrt(5/6) beta = C_n, i.e.
  e_L = :func:`liggghts_restitution` (0.33516 for C_n = 0.3 -- the *unclipped*
  restitution of the law, by the Tsuji/Antypov result). With ``limitForce on``
  LIGGGHTS clips the force at zero as lsdem does, so the normal law is the same
  function and the measured restitution is the clipped ODE value (0.4231).
* YADE's ``Ip2_FrictMat_FrictMat_MindlinPhys(betan=...)`` damps with
  c_n = 2 betan sqrt(m* k_n), k_n = 3/2 k_no sqrt(d), k_no = 4/3 E* sqrt(R*):
  exactly Table 1's damping with betan = C_n; YADE clips at zero too.

Tangential: Table 1's no-slip stiffness at zero tangential displacement is
dF_t/dd_t = 3/2 mu_s F_n^e / d_t,max = 4 (1 - nu) / (2 - nu) E* sqrt(R* d) =
8 G* sqrt(R* d) (Mindlin), which is what LIGGGHTS (``tangential history``) and
YADE (k_so = 4 G sqrt(R*) / (2 - nu)) use, but both keep it linear in d_t up to
the Coulomb limit, where Table 1 softens as (1 - d_t/d_t,max)^1.5. Table 1's
tangential damping at d_t = 0 is 2 C_t sqrt(m* k_t): YADE ``betas = C_t``;
LIGGGHTS damps the tangential direction with the normal e_L (zeta_t = C_n),
so it can follow only C_t = C_n (Table 2 has both 0.3).

Walls: lsdem's wall contact has R* = r, m* = m and the particles' E*.
LIGGGHTS' mesh walls do the same with the wall's material equal to the
particles'. YADE facets have R* = 2r/3 (the facet counts as a sphere of radius
2r) and ``Wall`` has R* = r/2: :func:`yade_wall_material` solves for the
wall's Young's modulus and Poisson ratio that restore both k_no = 4/3 E* sqrt(r)
and k_so = 8 G* sqrt(r) (hence the damping as well).

Rolling friction: lsdem's torque is mu_r R_i |F_n| against the relative spin
(R_i the particle's radius, pairs and walls alike). LIGGGHTS ``cdt`` gives
mu_L R* F_n^e with R* = r/2 for equal spheres and r at a wall: mu_L = 2 mu_r for
particle pairs, mu_r for particle-wall (a per-type-pair table). YADE's Mindlin
moment law (``includeMoment``) is elastic with stiffness ``krot`` up to the cap
eta R_mean |F_n| (R_mean = (R_1 + R_2)/2): eta = mu_r gives the same cap for
equal spheres; at a facet R_mean = (2r + r)/2 = 1.5 r, so the cap there is 1.5
times lsdem's (a single ``eta`` per Ip2 functor cannot fix it; noted in the deck).

Friction: LIGGGHTS ``coefficientFriction`` mu_s, YADE ``frictionAngle`` atan(mu_s).

The linear law (``[material] law = "linear"``, YADE only)
--------------------------------------------------------
lsdem's linear spring-dashpot (lsdem/kernels/linear_law.py) maps onto YADE's
``ViscElMat`` with ``Ip2_ViscElMat_ViscElMat_ViscElPhys`` + ``Law2_ScGeom_ViscElPhys_Basic``
(:func:`yade_linear_mapping`): F_n = k_n d + c_n d' clipped at zero, an incremental shear
spring k_s with a dashpot c_s while it sticks, Coulomb's cap. At zeta = zeta_t = 0 that is
``FrictPhys`` + ``Law2_ScGeom_FrictPhys_CundallStrack``; ViscElPhys carries the dashpots
CundallStrack lacks (NewtonIntegrator's damping, its only damping, acts on every body's motion,
not on contacts), so the decks write ViscElPhys for every zeta.

Stiffness and damping are given per material (ViscElMat kn, ks, cn, cs; YADE then reads
neither young nor the contact radii, and no masses): the contact's value is the series sum
x_1 x_2 / (x_1 + x_2) of the two materials' (ViscoelasticPM.cpp, contactParameterCalculation).
So the particles' material carries twice lsdem's pair values, and a wall's material the value
whose series sum with the particles' is lsdem's wall value (:func:`series_partner`):

* k_n, k_s: lsdem's, given (normal_stiffness, shear_stiffness or stiffness_ratio) or derived
  from E and the volume-equivalent radii (LinearLaw.stiffness: E r for a pair of equal spheres
  and at a wall). YADE's own derivation from young would use its refR radii (centre to contact
  node for level-set bodies), which the explicit values leave out;
* c_n = 2 zeta sqrt(k_n m*), c_s = 2 zeta_t sqrt(k_s m*): m* = m/2 for a pair of equal masses,
  m at a wall (lsdem's; YADE's own en mode would take a wall's mass as the particle's, m/2).

Per-material constants hold one value per contact type, so the map needs one particle mass (and
one radius where k_n is derived): monodisperse beds. What differs and stays: ViscElPhys caps
the shear force at tan(phi) |F_n| with F_n the total (damped, clipped) normal force where lsdem
caps at mu k_n d (CundallStrack's); its dashpot force is added without a second cap, and
ViscElPhys's rolling resistance (mR: -mR |F_n| times the relative angular velocity, not a unit
vector) is not lsdem's constant torque, so the deck writes mR = 0 and warns when
rolling_friction > 0.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from lsdem.physics import effective_modulus, shear_modulus

from .errors import ReferenceError

SQRT_5_6 = math.sqrt(5.0 / 6.0)
FACET_RADIUS_FACTOR = 2.0 / 3.0  # YADE R* of a sphere-facet contact / r
WALL_RADIUS_FACTOR = 0.5  # YADE R* of a sphere-Wall contact / r
FACET_MEAN_RADIUS_FACTOR = 1.5  # YADE R_mean of a sphere-facet contact / r


# ----------------------------------------------------------------------------- the ODE map
def impact_ode(e_star, r_star, m_star, c_n, v0=1.0, clip=True):
    """Head-on collision under Table 1's normal law, from first touch at approach speed v0.

    m* d'' = -F(d, d'), F = 4/3 E* sqrt(R*) d^1.5 + C_n sqrt(8 m* E* sqrt(R* d)) d'
    (clipped at zero when ``clip``), integrated by DOP853 (rtol 1e-12) until the
    overlap is zero again. The reference of every impact test (lsdem's and the engines').

    e_star (Pa), r_star (m), m_star (kg), c_n (-), v0 (m/s) > 0.
    Returns (restitution, contact duration s, largest overlap m).
    """
    from scipy.integrate import solve_ivp

    if not (e_star > 0 and r_star > 0 and m_star > 0 and v0 > 0 and c_n >= 0):
        raise ValueError("impact_ode needs E*, R*, m*, v0 > 0 and C_n >= 0")
    hertz = 4.0 / 3.0 * e_star * math.sqrt(r_star)

    def rhs(t, y):
        d, rate = y
        if d <= 0:
            return [rate, 0.0]
        force = hertz * d ** 1.5 + c_n * math.sqrt(8.0 * m_star * e_star * math.sqrt(r_star * d)) * rate
        if clip:
            force = max(force, 0.0)
        return [rate, -force / m_star]

    def separated(t, y):
        return y[0]

    separated.terminal = True
    separated.direction = -1
    scale = (m_star ** 2 / (e_star ** 2 * r_star * v0)) ** 0.2
    sol = solve_ivp(rhs, (0.0, 100 * scale), [0.0, v0], method="DOP853", events=separated, rtol=1e-12,
                    atol=1e-18 * max(1.0, v0), dense_output=True, first_step=1e-6 * scale)
    if not len(sol.t_events[0]):
        raise ValueError(f"the impact did not end (C_n = {c_n} too large: the bodies stick)")
    t_end = float(sol.t_events[0][-1])
    rate_end = float(sol.y_events[0][-1][1])
    grid = np.linspace(0.0, t_end, 2001)
    return -rate_end / v0, t_end, float(np.max(sol.sol(grid)[0]))


def restitution(c_n, clip=True):
    """Restitution coefficient of Table 1's normal law for damping C_n (scale free, so any
    E*, R*, m*, v0 give the same value; computed at unit values)."""
    return impact_ode(1.0, 1.0, 1.0, float(c_n), 1.0, clip=clip)[0]


def liggghts_restitution(c_n):
    """LIGGGHTS ``coefficientRestitution`` e_L whose ``hertz`` damping equals Table 1's for C_n:
    sqrt(5/6) beta(e_L) = C_n, beta = -ln e / sqrt(ln^2 e + pi^2). C_n = 0 gives 1."""
    c_n = float(c_n)
    if c_n < 0:
        raise ReferenceError(f"damping_normal = {c_n} must be >= 0")
    if c_n == 0:
        return 1.0
    beta = c_n / SQRT_5_6
    if beta >= 1.0:
        raise ReferenceError(f"damping_normal = {c_n} >= sqrt(5/6) = {SQRT_5_6:.4f} has no LIGGGHTS restitution "
                             "coefficient (the hertz model's damping ratio is sqrt(5/6) beta with beta < 1)")
    return math.exp(-math.pi * beta / math.sqrt(1.0 - beta * beta))


def damping_from_liggghts_restitution(e):
    """The inverse of :func:`liggghts_restitution`: C_n = sqrt(5/6) beta(e)."""
    if not 0 < e <= 1:
        raise ValueError("a restitution coefficient lies in (0, 1]")
    log = math.log(e)
    return SQRT_5_6 * (-log / math.sqrt(log * log + math.pi ** 2))


# ----------------------------------------------------------------------------- YADE walls
def yade_wall_material(youngs_modulus, poisson_ratio, radius_factor):
    """(E_w, nu_w) of a YADE wall whose Mindlin contact with a sphere of radius r has lsdem's
    wall stiffnesses although YADE takes R* = radius_factor r.

    YADE (Ip2_FrictMat_FrictMat_MindlinPhys): E*_Y = E E_w / ((1-nu^2) E_w + (1-nu_w^2) E),
    k_no = 4/3 E*_Y sqrt(R*), G = (G_p + G_w)/2, V = (nu + nu_w)/2, k_so = 4 G sqrt(R*) / (2 - V).
    lsdem: k_no = 4/3 E* sqrt(r), E* = E / (2 (1 - nu^2)); k_so = 4 G_p sqrt(r) / (2 - nu).
    Solves both equations (hence the damping too, which YADE derives from k_n and k_s).
    """
    from scipy.optimize import fsolve

    e, nu = float(youngs_modulus), float(poisson_ratio)
    g = shear_modulus(e, nu)
    s = math.sqrt(1.0 / radius_factor)
    want_n = effective_modulus(e, nu) * s
    want_s = 4.0 * g / (2.0 - nu) * s

    def residual(x):
        log_ew, nu_w = x
        ew = math.exp(log_ew)
        e_y = e * ew / ((1 - nu * nu) * ew + (1 - nu_w * nu_w) * e)
        g_y = 0.5 * (g + shear_modulus(ew, nu_w))
        k_s = 4.0 * g_y / (2.0 - 0.5 * (nu + nu_w))
        return [e_y / want_n - 1.0, k_s / want_s - 1.0]

    solution, info, ok, message = fsolve(residual, [math.log(2.0 * e), 0.0], full_output=True, xtol=1e-13)
    ew, nu_w = math.exp(solution[0]), float(solution[1])
    # nu_w may exceed 0.5: it is a knob of YADE's formulas here, not a material (1 - nu_w^2 > 0 is all they need)
    if ok != 1 or not -1.0 < nu_w < 1.0 or max(abs(r) for r in residual(solution)) > 1e-8:
        raise ReferenceError(f"no YADE wall material reproduces lsdem's wall stiffness for E = {e}, nu = {nu} "
                             f"(R* factor {radius_factor}): {message}")
    return ew, nu_w


# ----------------------------------------------------------------------------- the table
@dataclass
class Row:
    """One mapped value: the quantity, lsdem's value, the engine's keyword and value, and why."""

    quantity: str
    lsdem: object
    keyword: str
    value: object
    note: str = ""


@dataclass
class Mapping:
    """All mapped values of one case for one engine (``rows``) and the raw numbers
    the deck writers use (``values``)."""

    engine: str
    rows: list = field(default_factory=list)
    values: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    def add(self, quantity, lsdem, keyword, value, note=""):
        self.rows.append(Row(quantity, lsdem, keyword, value, note))

    def header(self, comment="#"):
        """The table as comment lines for a deck."""
        lines = [f"{comment} parameter mapping lsdem -> {self.engine} (reference/mapping.py):"]
        width = max(len(r.quantity) for r in self.rows)
        for r in self.rows:
            lines.append(f"{comment}   {r.quantity:<{width}}  lsdem {_fmt(r.lsdem)}  ->  {r.keyword} = {_fmt(r.value)}"
                         + (f"   ({r.note})" if r.note else ""))
        for w in self.warnings:
            lines.append(f"{comment}   WARNING: {w}")
        return lines

    def to_dict(self):
        return {"engine": self.engine, "values": self.values, "warnings": list(self.warnings),
                "rows": [{"quantity": r.quantity, "lsdem": r.lsdem, "keyword": r.keyword, "value": r.value,
                          "note": r.note} for r in self.rows]}


def _fmt(value):
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def _common(mapping, case, dt):
    m = case.material
    mapping.add("density", m.density, "density", m.density, "kg/m^3")
    mapping.add("time step", dt, "timestep", dt, "s, lsdem's dt for the case")
    e_clip = restitution(m.damping_normal, clip=True)
    e_free = restitution(m.damping_normal, clip=False)
    mapping.values.update(restitution_clipped=e_clip, restitution_unclipped=e_free, dt=dt)
    return m, e_clip, e_free


def liggghts_mapping(case, dt):
    """The LIGGGHTS values for ``case`` at time step ``dt`` (s)."""
    mapping = Mapping("liggghts")
    m, e_clip, e_free = _common(mapping, case, dt)
    e_l = liggghts_restitution(m.damping_normal)
    mapping.add("Young's modulus", m.youngs_modulus, "youngsModulus (particles, wall)", m.youngs_modulus,
                "Pa; Y* = E/(2(1-nu^2)) = lsdem's E*")
    mapping.add("Poisson ratio", m.poisson_ratio, "poissonsRatio (particles, wall)", m.poisson_ratio)
    mapping.add("normal damping C_n", m.damping_normal, "coefficientRestitution", e_l,
                f"sqrt(5/6) beta(e) = C_n; limitForce on clips like lsdem: ODE restitution {e_clip:.4f} "
                f"(unclipped {e_free:.4f})")
    mapping.add("tangential damping C_t", m.damping_tangential, "(same coefficientRestitution)", e_l,
                "LIGGGHTS damps the tangential direction with zeta_t = C_n")
    if not math.isclose(m.damping_tangential, m.damping_normal, rel_tol=1e-12):
        mapping.warnings.append(f"damping_tangential = {m.damping_tangential} differs from damping_normal = "
                                f"{m.damping_normal}: LIGGGHTS uses C_n for both")
    mapping.add("sliding friction mu_s", m.friction, "coefficientFriction", m.friction, "pairs and walls")
    mapping.add("rolling friction mu_r (pairs)", m.rolling_friction, "coefficientRollingFriction 1-1",
                2.0 * m.rolling_friction, "cdt torque mu R* F_n with R* = r/2")
    mapping.add("rolling friction mu_r (walls)", m.rolling_friction, "coefficientRollingFriction 1-2",
                m.rolling_friction, "cdt torque mu R* F_n with R* = r at a wall")
    mapping.add("wall stiffness", "E*, R* = r, m* = m", "wall material = particle material", 1.0,
                "LIGGGHTS mesh walls: R* = r, m* = m; no scaling needed")
    mapping.values.update(restitution=e_l, youngs_modulus=m.youngs_modulus, poisson_ratio=m.poisson_ratio,
                          friction=m.friction, rolling_pair=2.0 * m.rolling_friction,
                          rolling_wall=m.rolling_friction, density=m.density)
    return mapping


def yade_mapping(case, dt, wall_kind="facet", inertia=None):
    """The YADE values for ``case`` at ``dt``; ``wall_kind`` "facet" (sphere drums),
    "wall" (plane walls, level-set end plates) or "levelset" (the level-set drum body).
    ``inertia`` (kg m^2, the smallest principal moment) sizes the rolling stiffness."""
    mapping = Mapping("yade")
    m, e_clip, e_free = _common(mapping, case, dt)
    mapping.add("Young's modulus", m.youngs_modulus, "FrictMat.young (particles)", m.youngs_modulus, "Pa")
    mapping.add("Poisson ratio", m.poisson_ratio, "FrictMat.poisson (particles)", m.poisson_ratio)
    mapping.add("normal damping C_n", m.damping_normal, "MindlinPhys betan", m.damping_normal,
                f"c_n = 2 betan sqrt(m* k_n) is Table 1's damping; clipped at 0: restitution {e_clip:.4f}")
    mapping.add("tangential damping C_t", m.damping_tangential, "MindlinPhys betas", m.damping_tangential,
                "2 betas sqrt(m* k_s), Table 1's at d_t = 0")
    mapping.add("sliding friction mu_s", m.friction, "FrictMat.frictionAngle", math.atan(m.friction), "rad, atan(mu_s)")
    mapping.add("rolling friction mu_r", m.rolling_friction, "Ip2 eta (includeMoment)", m.rolling_friction,
                "cap eta R_mean |F_n|, R_mean = r for equal spheres")
    values = dict(youngs_modulus=m.youngs_modulus, poisson_ratio=m.poisson_ratio, density=m.density,
                  betan=m.damping_normal, betas=m.damping_tangential, friction_angle=math.atan(m.friction),
                  eta=m.rolling_friction)
    for kind, factor in (("facet", FACET_RADIUS_FACTOR), ("wall", WALL_RADIUS_FACTOR)):
        ew, nuw = yade_wall_material(m.youngs_modulus, m.poisson_ratio, factor)
        values[f"{kind}_young"], values[f"{kind}_poisson"] = ew, nuw
        mapping.add(f"{kind} material", f"E = {m.youngs_modulus:.4g}, nu = {m.poisson_ratio}",
                    f"{'facet' if kind == 'facet' else 'Wall'} FrictMat young, poisson", [ew, nuw],
                    f"x{ew / m.youngs_modulus:.3f} E: YADE's R* = {factor:.3g} r; k_no and k_so match lsdem's")
    if wall_kind == "facet" and m.rolling_friction > 0:
        mapping.warnings.append(f"YADE's rolling cap at a facet is eta R_mean |F_n| with R_mean = 1.5 r: "
                                f"1.5 x lsdem's mu_r r |F_n| at the drum wall")
    if inertia is not None and m.rolling_friction > 0:
        krot = 0.05 * float(inertia) / dt ** 2
        values["krot"] = krot
        mapping.add("rolling stiffness", "(none: constant torque)", "Ip2 krot", krot,
                    "N m/rad, 0.05 I/dt^2: stiff (the cap is reached within ~1e-6 rad), stable")
    mapping.values.update(values)
    return mapping


# ----------------------------------------------------------------------------- the linear law (YADE)
def series_partner(total, own):
    """The value x of a second material whose series sum own x / (own + x) with ``own`` is
    ``total`` (YADE's contactParameterCalculation, where a 0 counts as absent: own = 0 gives
    total itself). ReferenceError when none exists (total >= own > 0, or total 0 with own > 0)."""
    if own == 0.0:
        return float(total)
    if not 0.0 < total < own:
        raise ReferenceError(f"no YADE ViscElMat value puts {total:.6g} in series with {own:.6g}: the series sum "
                             f"is below both (a wall's value must be below twice the pair's)")
    return 1.0 / (1.0 / total - 1.0 / own)


def yade_linear_mapping(case, dt, mass, radius):
    """The YADE ViscElMat values of ``case``'s linear law at ``dt`` (s) for particles of one
    ``mass`` (kg) and one volume-equivalent ``radius`` (m): ``values`` has ``particle_material``
    and ``wall_material`` (kn, ks N/m; cn, cs N s/m), ``density``, ``friction_angle`` and lsdem's
    contact values (``pair``, ``wall``: k_n, k_s, c_n, c_s, m*)."""
    m = case.material
    law = m.contact_law()
    mapping = Mapping("yade")
    mapping.add("density", m.density, "density", m.density, "kg/m^3")
    mapping.add("time step", dt, "timestep", dt, "s, lsdem's dt for the case")
    mapping.add("contact law", law.name, "Ip2, Law2",
                "Ip2_ViscElMat_ViscElMat_ViscElPhys, Law2_ScGeom_ViscElPhys_Basic",
                "linear spring-dashpot, clipped at 0; CundallStrack's law at zeta = 0")
    contacts = {}
    for kind, m_star, radii in (("pair", 0.5 * mass, (radius, radius)), ("wall", mass, (radius,))):
        k_n, k_s = law.stiffness(*radii)
        contacts[kind] = {"k_n": float(k_n), "k_s": float(k_s), "m_star": float(m_star),
                          "c_n": 2.0 * law.damping_ratio * math.sqrt(k_n * m_star),
                          "c_s": 2.0 * law.damping_ratio_tangential * math.sqrt(k_s * m_star)}
    pair, wall = contacts["pair"], contacts["wall"]
    particle = {"kn": 2.0 * pair["k_n"], "ks": 2.0 * pair["k_s"], "cn": 2.0 * pair["c_n"], "cs": 2.0 * pair["c_s"]}
    walls = {key: series_partner(wall[name], particle[key])
             for key, name in (("kn", "k_n"), ("ks", "k_s"), ("cn", "c_n"), ("cs", "c_s"))}
    source = ("given" if law.normal_stiffness is not None else
              f"2 E R_a R_b / (R_a + R_b) = E r, E = {law.youngs_modulus:.4g} Pa, r = {radius:.6g} m")
    mapping.add("normal stiffness k_n", pair["k_n"], "ViscElMat.kn (particles)", particle["kn"],
                f"N/m ({source}); a contact's kn is kn_1 kn_2 / (kn_1 + kn_2): twice lsdem's on each side")
    mapping.add("shear stiffness k_s", pair["k_s"], "ViscElMat.ks (particles)", particle["ks"],
                "N/m" + (f", stiffness_ratio {law.stiffness_ratio} k_n" if law.shear_stiffness is None else "")
                + "; twice lsdem's, as kn")
    mapping.add("normal damping ratio zeta", law.damping_ratio, "ViscElMat.cn (particles)", particle["cn"],
                f"N s/m, twice c_n = 2 zeta sqrt(k_n m*), m* = m/2 = {pair['m_star']:.6g} kg; clipped at 0: "
                f"restitution {law.restitution:.4f}")
    mapping.add("tangential damping ratio zeta_t", law.damping_ratio_tangential, "ViscElMat.cs (particles)",
                particle["cs"], "N s/m, twice c_s = 2 zeta_t sqrt(k_s m*), while the contact sticks")
    mapping.add("wall material", f"k_n = {wall['k_n']:.6g}, k_s = {wall['k_s']:.6g}, m* = m = {mass:.6g}",
                "Wall ViscElMat kn, ks, cn, cs", [walls["kn"], walls["ks"], walls["cn"], walls["cs"]],
                f"in series with the particles' they give lsdem's wall k_n, k_s and c_n = {wall['c_n']:.6g}, "
                f"c_s = {wall['c_s']:.6g} N s/m (m* = m)")
    mapping.add("sliding friction mu", law.friction, "ViscElMat.frictionAngle", math.atan(law.friction),
                "rad, atan(mu); YADE caps at tan(phi) times the total normal force, lsdem at mu k_n d")
    mapping.add("rolling friction mu_r", law.rolling_friction, "ViscElMat.mR", 0.0,
                "ViscElPhys's mR torque is not lsdem's constant torque: left out")
    if law.rolling_friction > 0:
        mapping.warnings.append(f"rolling_friction = {law.rolling_friction} is not written: YADE's ViscElPhys "
                                "rolling resistance (mR) scales with the relative angular velocity, lsdem's torque "
                                "mu_r R |F_n| does not (mR = 0)")
    mapping.values.update(dt=dt, law=law.name, density=m.density, friction_angle=math.atan(law.friction),
                          restitution_clipped=law.restitution, pair=pair, wall=wall,
                          particle_material=particle, wall_material=walls)
    return mapping
