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

The settling bed: cases/reference/levelset_bed_linear.toml, levelset_bed.toml's 12 spheres under
the linear law, run in lsdem and YADE, each with two twins (time steps 1 % and 2 % shorter) for
the scatter of the chaotic seating (slow: six runs, ~40 s with YADE's on the second core, which
with the impacts' ~1.5 min takes the module past 2 min); the measures of the Table 1 bed test,
and the kinetic energy's decay.
Measured 2026-12 (lsdem at 2d9692f; YADE, then lsdem's first run and its twins):

* mean centre height 5.184, 5.279, 5.143 mm against 5.385, 5.117, 5.370 mm (0.09 mm apart on
  average, 0.02 d; nothing beyond the scatter); 4 spheres on the floor in every run, YADE's
  ~30 um lower (one node each, 200 nodes), lsdem's at r;
* touching-pair coordination 2.83, 2.33, 2.67 against 2.67, 2.17, 2.67 (nothing beyond);
* energy dissipated by 30 ms 1.794, 1.823, 1.794 against 1.806, 1.806, 1.802 uJ per particle
  (0.3 % apart); at rest from 0.23, 0.23, 0.16 s against 0.15, 0.14, 0.21 s (0.024 s beyond the
  scatter, within the 0.070 s of one layer's fall and bounces).

What does not agree: mid-way through the first impacts (20 ms) YADE has dissipated 15 % less
(0.393 against 0.459 uJ, twins within 1 %), and four of the six spheres in contact spin 2-6
times faster (the floor sphere under a stack 14.9 against 2.4 rad/s; two spin alike). With zeta = 0 (ViscElPhys is then
CundallStrack, whose Coulomb cap is lsdem's) the spins are alike in size; with the dashpot,
ViscElPhys caps the shear force at tan(phi) times the total normal force, which early in an
impact (elastic force small, dashpot large) allows more tangential force than lsdem's
mu k_n d. YADE's pair normal (the small body's grid gradient at its deepest node) is also a few
degrees off the line of centres. By 30 ms the impacts are over and the dissipation agrees.
lsdem leaves 1 of its 3 runs here (2 of 5 over five time steps) with a pair of spheres
overlapping by 12 um (and 44 um) at rest without a contact (or with ~1 mN where k_n d is 44 mN),
which Table 1's bed never does (0 of 5 at the same time steps); it is not asserted here (an
open defect, recorded in the issue note, not a verdict a lucky run could flip). It is the
node resolution: the overlap's cap (radius sqrt(r d) = 0.16-0.30 mm) fits between the tested
body's nodes (~0.5 mm apart at 200 nodes); at 500 nodes none of the five linear runs leaves one.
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



PAIR_EDITS = (  # levelset_wall.toml's sphere made two, head-on at 0.5 m/s each, 3 mm clear of its wall
    ('shape = "levelset_sphere_2mm.toml"', f'shape = "{SHAPE}"'),
    ("positions = [[0.0, 0.00201, 0.0]]", "positions = [[-0.00201, 0.005, 0.0], [0.00201, 0.005, 0.0]]"),
    ("velocities = [[0.0, -1.0, 0.0]]", "velocities = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]"),
)


def impact_case(kind, folder):
    """(case path, overrides) of the wall or the pair impact under the bed's law: the pair is
    levelset_wall.toml's sphere twice (PAIR_EDITS) with 4000 nodes."""
    if kind == "wall":
        return WALL, LAW + ("time.duration=0.0015",)
    text = WALL.read_text()
    for old, new in PAIR_EDITS:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = folder / "pair.toml"
    path.write_text(text)
    return path, LAW + ("levelset.nodes=4000", "time.duration=0.0011")


def closed_form(kind):
    from lsdem import laws

    m_star = MASS if kind == "wall" else MASS / 2.0
    return laws.linear_restitution_clipped(ZETA), laws.linear_contact_time_clipped(K_N, m_star, ZETA)


_impacts = {}


def impact(engine, kind, tmp_path_factory):
    """measure_impact of the wall or pair impact run by ``engine`` (once per module)."""
    from reference.impact import measure_impact

    if (engine, kind) not in _impacts:
        out = tmp_path_factory.mktemp(f"linear_{kind}_{engine}")
        case, overrides = impact_case(kind, out)
        if engine == "lsdem":
            run = run_lsdem(case, out / "run", overrides=overrides)
        else:
            run = run_engine(case, "yade", out, model="levelset", overrides=overrides)[1]
        _impacts[engine, kind] = measure_impact(run)
    return _impacts[engine, kind]


@pytest.mark.parametrize("kind", ["wall", "pair"])
def test_yade_linear_impact_matches_the_closed_form(kind, tmp_path_factory, yade_installed):
    got, (e, t_c) = impact("yade", kind, tmp_path_factory), closed_form(kind)
    print(f"\nlinear law, level-set {kind} impact, YADE: e = {got['e']:.5f} (closed form {e:.5f}, "
          f"{got['e'] / e - 1:+.2%}), t_c = {got['duration']:.4e} s ({t_c:.4e}, {got['duration'] / t_c - 1:+.2%})")
    assert got["e"] == pytest.approx(e, rel=0.01)
    assert got["duration"] == pytest.approx(t_c, rel=0.01)


@pytest.mark.parametrize("kind", ["wall", "pair"])
def test_lsdem_linear_impact_matches_the_closed_form(kind, tmp_path_factory):
    got, (e, t_c) = impact("lsdem", kind, tmp_path_factory), closed_form(kind)
    print(f"\nlinear law, level-set {kind} impact, lsdem: e = {got['e']:.5f} (closed form {e:.5f}, "
          f"{got['e'] / e - 1:+.2%}), t_c = {got['duration']:.4e} s ({t_c:.4e}, {got['duration'] / t_c - 1:+.2%})")
    assert got["e"] == pytest.approx(e, rel=0.01)
    assert got["duration"] == pytest.approx(t_c, rel=0.01)


@pytest.mark.parametrize("kind", ["wall", "pair"])
def test_yade_and_lsdem_linear_impacts_agree(kind, tmp_path_factory, yade_installed):
    """Each within 1 % of the closed form, so within 2 % of each other."""
    ours, theirs = impact("lsdem", kind, tmp_path_factory), impact("yade", kind, tmp_path_factory)
    assert theirs["e"] == pytest.approx(ours["e"], rel=0.02)
    assert theirs["duration"] == pytest.approx(ours["duration"], rel=0.02)


# ---------------------------------------------------------------------------------------------
# the settling bed (slow): lsdem against YADE under the linear law
# ---------------------------------------------------------------------------------------------

BED_D = 4e-3
TWINS = (0.99, 0.98)  # each engine's twins of the bed: its time step 1 % and 2 % shorter


def ke_history(run_dir):
    """(time s, kinetic energy per particle J) of every frame (translation and spin; the spheres'
    principal moments are equal, so |w|^2 I / 2 is their spin energy)."""
    from pathlib import Path

    import numpy as np

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    v, w = data["frames/velocity"], data["frames/angular_velocity"]
    mass, inertia = data["particles/mass"], data["particles/inertia"]
    energy = 0.5 * (np.sum(mass[:, None] * v * v, axis=(1, 2)) + np.sum(inertia * w * w, axis=(1, 2)))
    return data["frames/time"], energy / v.shape[1]


def potential_history(run_dir):
    """Gravitational energy per particle (J) of every frame, m g y (gravity -y, g = 9.81 m/s^2)."""
    from pathlib import Path

    from lsdem.write.trajectory import read_trajectory

    data = read_trajectory(Path(run_dir) / "trajectory.h5")
    y, mass = data["frames/position"][:, :, 1], data["particles/mass"]
    return 9.81 * (y * mass).sum(axis=1) / y.shape[1]


def settle_time(time, energy, level=1e-9):
    """The first frame time after which the kinetic energy per particle stays below ``level`` (J)."""
    import numpy as np

    above = np.flatnonzero(np.asarray(energy) >= level)
    if not len(above):
        return float(time[0])
    return float(time[above[-1] + 1]) if above[-1] + 1 < len(time) else math.inf


@pytest.fixture(scope="module")
def linear_bed(tmp_path_factory, yade_installed):
    """The linear bed and its twins in both engines (YADE's in a thread, on the second core,
    while lsdem runs here); per run: bed_measures, the touching pairs and the energy history."""
    import json
    import time

    from test_levelset import bed_measures, touching_pairs

    out = tmp_path_factory.mktemp("levelset_bed_linear")
    began = time.perf_counter()
    ours = run_lsdem(BED, out / "lsdem")
    dt = json.loads((ours / "provenance.json").read_text())["dt"]
    twin = [f"time.dt={f * dt!r}" for f in TWINS]

    def yade_runs():
        return [run_engine(BED, "yade", out / name, model="levelset", overrides=over)[1]
                for name, over in (("yade", ()), *((f"yade_twin{k}", (t,)) for k, t in enumerate(twin, 1)))]

    theirs = in_background(yade_runs)
    folders = {"lsdem": ours}
    folders.update({f"lsdem_twin{k}": run_lsdem(BED, out / f"lsdem_twin{k}", overrides=(t,))
                    for k, t in enumerate(twin, 1)})
    folders.update(zip(("yade", "yade_twin1", "yade_twin2"), theirs.result()))
    print(f"\nlinear bed: 3 lsdem and 3 YADE runs in {time.perf_counter() - began:.0f} s")
    got = {}
    for name, folder in folders.items():
        measures = bed_measures(folder)
        measures["touching"], measures["near"] = touching_pairs(folder), touching_pairs(folder, slack=1e-6)
        measures["time"], measures["energy"] = ke_history(folder)
        measures["potential"] = potential_history(folder)
        measures["dissipated"] = dissipated(measures)
        measures["settled_at"] = settle_time(measures["time"], measures["energy"])
        unlisted = sorted(round(v * 1e6, 1) for k, v in measures["touching"].items() if k not in measures["pairs"])
        print(f"linear bed {name:10s}: mean centre height {measures['mean_height'] * 1e3:.3f} mm, coordination "
              f"{measures['coordination']:.3f} ({len(measures['pairs'])} pairs listed, {len(measures['touching'])} "
              f"touching, unlisted overlaps {unlisted} um), wall contacts {measures['wall_contacts']}, final KE "
              f"{measures['kinetic']:.3g} J/particle, below 1e-9 J from {measures['settled_at']:.2f} s")
        got[name] = measures
    return got


def _engine(got, engine):
    return [m for name, m in got.items() if name.split("_")[0] == engine]


def _beyond(got, value):
    """(YADE's runs, lsdem's runs, the difference beyond the scatter of twins) of value(measures)."""
    from itertools import combinations

    from reference.compare import systematic_difference

    ours, theirs = [value(m) for m in _engine(got, "lsdem")], [value(m) for m in _engine(got, "yade")]
    cross = [a - b for a in theirs for b in ours]
    within = [a - b for group in (ours, theirs) for a, b in combinations(group, 2)]
    return theirs, ours, systematic_difference(cross, within)


@pytest.mark.slow
def test_linear_bed_settles_alike_in_yade_and_lsdem(linear_bed):
    """Both engines settle the bed, 4 spheres on the floor, at one mean centre height.

    As for Table 1's bed (tests/reference/test_levelset.py): the 2 x 2 floor layer puts 4 centres
    within 5 % of r of the floor (YADE rests its spheres on one node each, ~30 um lower than
    lsdem's fitted surfaces, 1.5 % of r); every run ends at rest (kinetic energy below lsdem's
    default settle_energy, 1e-9 J per particle); the 8 upper spheres seat by a chaotic path, so the
    mean centre height is held to 0.1 d (one sphere seated a diameter lower moves it by d / 12),
    between the two engines' first runs and beyond the scatter of all six. A pair YADE lists
    must touch (centres within 2 r + 1 um).
    """
    for name, got in linear_bed.items():
        assert got["kinetic"] < 1e-9, name
        assert sum(abs(h - BED_D / 2) < 0.05 * BED_D / 2 for h in got["heights"]) == 4, name
    assert linear_bed["yade"]["mean_height"] == pytest.approx(linear_bed["lsdem"]["mean_height"], abs=0.1 * BED_D)
    theirs, ours, beyond = _beyond(linear_bed, lambda m: m["mean_height"])
    print(f"\nmean centre height (mm): YADE {', '.join(f'{h * 1e3:.3f}' for h in theirs)}; lsdem "
          f"{', '.join(f'{h * 1e3:.3f}' for h in ours)}; beyond the scatter {beyond * 1e3:.3f} mm")
    assert beyond <= 0.1 * BED_D
    for got in _engine(linear_bed, "yade"):
        assert got["pairs"] <= set(got["near"])


@pytest.mark.slow
def test_linear_bed_coordination_alike_in_yade_and_lsdem(linear_bed):
    """The coordination number of the touching pairs (centres closer than 2 r, counted alike for
    both engines, since YADE's deepest-node contact misses overlaps between its nodes) within 0.5
    (3 of ~15 contacts) beyond the scatter of the twins, as for Table 1's bed."""
    from test_levelset import geometric_coordination

    theirs, ours, beyond = _beyond(linear_bed, geometric_coordination)
    print(f"\ntouching-pair coordination: YADE {', '.join(f'{z:.3f}' for z in theirs)}; lsdem "
          f"{', '.join(f'{z:.3f}' for z in ours)}; beyond the scatter {beyond:.3f}")
    assert beyond <= 0.5


E_LAW = 0.4231  # the bed law's restitution (clipped closed form of zeta = 0.3286)
FIRST_IMPACTS = 0.03  # s: by then the floor layer has landed (0.5 and 2.8 mm falls: 10.1 and 23.9 ms)
LAYER_TIME = math.sqrt(2.0 * BED_D / 9.81) * (1.0 + E_LAW) / (1.0 - E_LAW)  # 0.070 s


def dissipated(measures):
    """Mechanical energy lost per particle (J) by each frame: E(0) - E(t), E = kinetic + m g y."""
    return measures["energy"][0] + measures["potential"][0] - (measures["energy"] + measures["potential"])


@pytest.mark.slow
def test_linear_bed_energy_decays_alike_in_yade_and_lsdem(linear_bed):
    """The kinetic energy's decay: what the first impacts dissipate, and when the bed comes to rest.

    * Energy dissipated by 30 ms (kinetic plus potential lost, per particle): the floor layer has
      landed from its free falls and the stacks above it have hit it, nearly head-on; what these
      impacts dissipate is the law's (1 - e^2 per head-on impact), and each engine's e is within
      1 % of the closed form (the impact tests above), so within 2 % of each other (beyond the
      twins' scatter), which bounds the dissipation more than enough (1 % of e is 0.45 % of 1 - e^2).
    * The time the kinetic energy falls below 1e-9 J per particle for good: set by the last sphere
      to seat, chaotic; held beyond the twins' scatter to one layer's fall and bounces,
      sqrt(2 d / g) (1 + e) / (1 - e) = 0.070 s (a sphere seated one layer lower or later).
    """
    import numpy as np

    def lost_by(m):
        return float(np.interp(FIRST_IMPACTS, m["time"], m["dissipated"]))

    theirs, ours, beyond = _beyond(linear_bed, lost_by)
    print(f"\nenergy dissipated by {FIRST_IMPACTS * 1e3:.0f} ms (uJ per particle): YADE "
          f"{', '.join(f'{x * 1e6:.4f}' for x in theirs)}; lsdem {', '.join(f'{x * 1e6:.4f}' for x in ours)}; "
          f"beyond the scatter {beyond / np.mean(ours):.2%}")
    assert beyond <= 0.02 * float(np.mean(ours))
    theirs, ours, beyond = _beyond(linear_bed, lambda m: m["settled_at"])
    print(f"at rest (KE < 1e-9 J) from (s): YADE {', '.join(f'{t:.2f}' for t in theirs)}; lsdem "
          f"{', '.join(f'{t:.2f}' for t in ours)}; beyond the scatter {beyond:.3f} s (tolerance {LAYER_TIME:.3f} s)")
    assert beyond <= LAYER_TIME


@pytest.mark.parametrize("engine, model", [("liggghts", "sphere"), ("yade", "sphere"), ("yade", "multisphere")])
def test_the_decks_without_the_linear_law_refuse_it(tmp_path, engine, model):
    """Only YADE's level-set deck writes the linear law: the others say so, and write nothing."""
    from reference.engines import write_deck
    from reference.errors import ReferenceError

    with pytest.raises(ReferenceError, match=f"--engine yade --model levelset only, not --engine {engine}"):
        write_deck(BED, engine, model, tmp_path / "deck")
    assert not (tmp_path / "deck").exists()
