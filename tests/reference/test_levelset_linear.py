"""lsdem's linear law against YADE's ViscElPhys on level-set spheres (``--engine yade --model levelset``).

The deck (reference/yade/levelset.py, reference.mapping.yade_linear_mapping) writes lsdem's
``law = "linear"`` as ``ViscElMat`` with ``Ip2_ViscElMat_ViscElMat_ViscElPhys`` +
``Law2_ScGeom_ViscElPhys_Basic``, stiffness and dashpots given per material: a contact's value
is the series sum of its two materials', so the particles' carry twice lsdem's pair k_n, k_s,
c_n, c_s and a Wall's the value whose series sum with the particles' is lsdem's wall contact
(c = 2 zeta sqrt(k m*), m* = m/2 for a pair, m at a wall).

Impacts (default tier): a level-set sphere of levelset_wall.toml (1000 nodes) on a Wall at
1 m/s, and two level-set spheres (4000 nodes) head-on at 0.5 m/s each, under the law of
cases/reference/levelset_bed_linear.toml (k_n = 1000 N/m, zeta = 0.3286). Restitution and
contact duration within 1 % of the clipped closed forms (lsdem.laws: e = 0.4231 in both,
t_c = 0.948 ms at the wall, 0.670 ms for the pair), as for Table 1's law (tests/reference/
test_levelset.py). With k_n given YADE reads no contact radius; what is left is its one-point
contact at the deepest node. At the wall the normal is the wall's and the node's offset from
the impact axis is a constant shift of the overlap. Between two spheres the normal is the
small body's grid gradient at its node, which at 30 cells per diameter is 2.7 degrees off the
line of centres (measured: (-0.9989, -0.033, 0.033)): the spheres leave with a sideways
0.03 m/s each and spin at ~30 rad/s, and as they spin the deepest node changes; with 1000
nodes that lengthened the contact by 1.5 %, with 4000 (nodes ~1.6 degrees apart) by none.
Measured 2026-12, YADE: wall e = 0.4202 (-0.70 %), t_c = 0.946 ms (-0.19 %); pair (4000
nodes) e = 0.4211 (-0.49 %), t_c = 0.669 ms (-0.18 %); pair at 1000 nodes t_c +1.47 %.

The settling bed (slow): cases/reference/levelset_bed_linear.toml, levelset_bed.toml's 12 spheres
under the linear law, run in lsdem and YADE, each with twins (time steps 1 % and 2 % shorter) for
the scatter of the chaotic seating; the measures of the Table 1 bed test.
"""

import math

import pytest

from refharness import CASES, in_background, run_engine, run_lsdem
from reference import mapping
from reference.engines import write_deck
from reference.errors import ReferenceError

BED = CASES / "levelset_bed_linear.toml"
WALL = CASES / "levelset_wall.toml"
SHAPE = CASES / "levelset_sphere_2mm.toml"
R, RHO = 2e-3, 2500.0
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3
K_N, K_S, ZETA = 1000.0, 823.5, 0.3286  # the bed case's law
LAW = ('material.law="linear"', f"material.normal_stiffness={K_N!r}", f"material.shear_stiffness={K_S!r}",
       f"material.damping_ratio={ZETA!r}", f"material.damping_ratio_tangential={ZETA!r}")


def series(a, b):
    """YADE's contactParameterCalculation: a b / (a + b), a 0 counting as absent."""
    if a == 0.0 or b == 0.0:
        return a or b
    return a * b / (a + b)


def constants(script):
    """The mapped constants of a deck's script (its ``NAME = value`` lines before the simulation)."""
    import ast

    head = script.split("# ---- the simulation ----")[0]
    out = {}
    for line in head.splitlines():
        if line and not line.startswith("#") and " = " in line:
            name, value = line.split(" = ", 1)
            out[name] = ast.literal_eval(value)
    return out


# ---------------------------------------------------------------------------------------------
# the deck
# ---------------------------------------------------------------------------------------------

def test_linear_deck_writes_viscelphys_with_lsdem_contact_values(tmp_path):
    """The linear bed's deck: ViscElMat, Ip2_ViscElMat_ViscElMat_ViscElPhys and
    Law2_ScGeom_ViscElPhys_Basic, no Mindlin functor, and materials whose series sums are lsdem's
    pair and wall contacts (k_n, k_s as given; c = 2 zeta sqrt(k m*), m* = m/2 and m)."""
    from lsdem import laws

    record = write_deck(BED, "yade", "levelset", tmp_path / "deck")
    script = (tmp_path / "deck" / "script.py").read_text()
    assert "Ip2_ViscElMat_ViscElMat_ViscElPhys()" in script and "Law2_ScGeom_ViscElPhys_Basic()" in script
    assert 'ViscElMat(label="particles", **PARTICLE_MATERIAL)' in script
    assert 'ViscElMat(label="walls", **WALL_MATERIAL)' in script
    assert "Mindlin" not in script and "FrictMat" not in script
    got = constants(script)
    assert not {"BETAN", "BETAS", "ETA", "KROT"} & set(got)
    p, w = got["PARTICLE_MATERIAL"], got["WALL_MATERIAL"]
    values = record["mapping"]["values"]
    mass = 2.0 * values["pair"]["m_star"]  # lsdem's particle mass (its template's volume)
    assert mass == pytest.approx(MASS, rel=1e-3) and values["wall"]["m_star"] == mass
    c_pair = 2.0 * ZETA * math.sqrt(K_N * mass / 2.0)
    c_wall = 2.0 * ZETA * math.sqrt(K_N * mass)
    cs_pair = 2.0 * ZETA * math.sqrt(K_S * mass / 2.0)
    cs_wall = 2.0 * ZETA * math.sqrt(K_S * mass)
    # pairs: the series sum of two particle materials
    for key, want in (("kn", K_N), ("ks", K_S), ("cn", c_pair), ("cs", cs_pair)):
        assert series(p[key], p[key]) == pytest.approx(want, rel=1e-9), key
    # walls: the series sum of the particles' and the Wall's
    for key, want in (("kn", K_N), ("ks", K_S), ("cn", c_wall), ("cs", cs_wall)):
        assert series(p[key], w[key]) == pytest.approx(want, rel=1e-9), key
    for material in (p, w):
        assert material["frictionAngle"] == pytest.approx(math.atan(0.3))
        assert material["density"] == RHO
    # the mapping's restitution is the law's, and Table 2's
    assert values["restitution_clipped"] == pytest.approx(laws.linear_restitution_clipped(ZETA))
    assert values["restitution_clipped"] == pytest.approx(mapping.restitution(0.3), abs=1e-4)  # Table 2's e
    assert "contact law" in script and "ViscElMat.kn (particles)" in script


def test_linear_deck_derives_stiffness_from_youngs_modulus_as_lsdem(tmp_path):
    """Without normal_stiffness lsdem derives k_n = 2 E R_a R_b / (R_a + R_b) from the volume-
    equivalent radii (E r for equal spheres and at a wall); the deck writes that value, not
    YADE's own derivation from its contact radii."""
    overrides = ('material.law="linear"', "material.youngs_modulus=1e6", "material.stiffness_ratio=0.5")
    record = write_deck(WALL, "yade", "levelset", tmp_path / "deck", overrides=overrides)
    got = constants((tmp_path / "deck" / "script.py").read_text())
    p, w = got["PARTICLE_MATERIAL"], got["WALL_MATERIAL"]
    assert series(p["kn"], p["kn"]) == pytest.approx(1e6 * R, rel=1e-3)
    assert series(p["kn"], w["kn"]) == pytest.approx(1e6 * R, rel=1e-3)
    assert series(p["ks"], w["ks"]) == pytest.approx(0.5e6 * R, rel=1e-3)
    # zeta = 0 (the linear law's default): no dashpot, CundallStrack's law
    assert p["cn"] == p["cs"] == w["cn"] == w["cs"] == 0.0
    assert record["mapping"]["values"]["restitution_clipped"] == 1.0


def test_linear_deck_warns_of_rolling_friction_and_refuses_two_sizes(tmp_path):
    """ViscElPhys's rolling resistance is not lsdem's: mR = 0 and a warning in the header. Per-
    material dashpots need one particle mass: a bed of two sizes is refused in one line."""
    from types import SimpleNamespace

    import numpy as np

    from reference.yade.levelset import linear_particle

    write_deck(WALL, "yade", "levelset", tmp_path / "deck", overrides=LAW + ("material.rolling_friction=0.002",))
    script = (tmp_path / "deck" / "script.py").read_text()
    assert "WARNING: rolling_friction = 0.002 is not written" in script
    assert linear_particle(SimpleNamespace(mass=np.full(3, MASS), radius=np.full(3, R))) == (MASS, R)
    with pytest.raises(ReferenceError) as error:
        linear_particle(SimpleNamespace(mass=np.array([MASS, 2 * MASS]), radius=np.array([R, R * 2 ** (1 / 3)])))
    assert "\n" not in str(error.value) and "one particle size" in str(error.value)
    with pytest.raises(ReferenceError):
        mapping.series_partner(2.0, 1.0)  # a wall value above the particles' has no partner
    assert mapping.series_partner(1.0, 0.0) == 1.0 and series(3.0, mapping.series_partner(1.0, 3.0)) == pytest.approx(1.0)


def test_default_law_deck_keeps_mindlin(tmp_path):
    """The Table 1 bed's deck is the Mindlin deck (its bytes were checked unchanged by the law switch)."""
    from reference.yade import levelset

    write_deck(CASES / "levelset_bed.toml", "yade", "levelset", tmp_path / "deck")
    script = (tmp_path / "deck" / "script.py").read_text()
    assert script.endswith(levelset.SCRIPT + "\n")
    assert "Ip2_FrictMat_FrictMat_MindlinPhys(betan=BETAN" in script and "ViscElMat" not in script


# ---------------------------------------------------------------------------------------------
# impacts: the law in YADE against its closed forms
# ---------------------------------------------------------------------------------------------

PAIR_CASE = f'''# two level-set spheres (d = 4 mm, 4000 nodes, 30 cells per d) head-on at 0.5 m/s each, the linear bed's law
seed = 1
[[particles]]
shape = "{SHAPE}"
equivalent_diameter = 0.004
positions = [[-0.00201, 0.0, 0.0], [0.00201, 0.0, 0.0]]
velocities = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]
[material]
law = "linear"
normal_stiffness = {K_N!r}
shear_stiffness = {K_S!r}
damping_ratio = {ZETA!r}
friction = 0.0
rolling_friction = 0.0
[levelset]
nodes = 4000
cells_per_diameter = 30
[time]
dt = 1e-6
gravity = [0.0, 0.0, 0.0]
settle = 0.0
duration = 0.0011
[output]
frame_interval = 1e-6
checkpoint_interval = 0.0
'''


def impact_case(kind, folder):
    """(case path, overrides) of the wall or the pair impact under the bed's law."""
    if kind == "wall":
        return WALL, LAW + ("time.duration=0.0015",)
    path = folder / "pair.toml"
    path.write_text(PAIR_CASE)
    return path, ()


def closed_form(kind):
    from lsdem import laws

    m_star = MASS if kind == "wall" else MASS / 2.0
    return laws.linear_restitution_clipped(ZETA), laws.linear_contact_time_clipped(K_N, m_star, ZETA)


@pytest.mark.parametrize("kind", ["wall", "pair"])
def test_yade_linear_impact_matches_the_closed_form(kind, tmp_path, yade_installed):
    from reference.impact import measure_impact

    case, overrides = impact_case(kind, tmp_path)
    got = measure_impact(run_engine(case, "yade", tmp_path / "yade", model="levelset", overrides=overrides)[1])
    e, t_c = closed_form(kind)
    print(f"\nlinear law, level-set {kind} impact, YADE: e = {got['e']:.5f} (closed form {e:.5f}, "
          f"{got['e'] / e - 1:+.2%}), t_c = {got['duration']:.4e} s ({t_c:.4e}, {got['duration'] / t_c - 1:+.2%})")
    assert got["e"] == pytest.approx(e, rel=0.01)
    assert got["duration"] == pytest.approx(t_c, rel=0.01)
