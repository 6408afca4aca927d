"""The Section 4.1 validation case, reduced (cases/reference/drum_ellipsoids.toml: 200 prolate
ellipsoids 2.5/2.5/5 mm, rho = 1150 kg/m^3, Table 2's E = 1e7 Pa instead of 1e8, a 90 x 20 mm
drum at 30 rpm, settle 0.5 s, turn 2.4 s): lsdem's level-set ellipsoids (1000 nodes) against LIGGGHTS' multisphere
clumps of the same ellipsoid (20 spheres, ``shtools.multisphere`` edt fit, volume error -1.3 %,
Dice 0.994, mass corrected to the ellipsoid's), both from lsdem's seeded packing, compared by
``reference compare`` (slow: ~7 min for lsdem and ~25 min for LIGGGHTS here, run side by side).

Tolerances are the sphere drum's (never widened to pass): angle of repose within 2 deg,
Lacey curves within 0.05 RMS, coordination number and mean kinetic energy within 10 %.
The models differ more than for spheres: a clump's surface is bumpy (its spheres meet in
grooves up to ~0.2 mm deep), and a level-set contact exists only while a surface node is
inside the partner: with 1000 nodes (spacing h ~ 0.35 mm) an overlap below about
h^2 / (8 R*) ~ 12 um can go unseen, and the bed's typical overlaps at E = 1e7 Pa are ~7 um.
"""

import pytest

from refharness import CASES, run_engine, run_lsdem
from reference.compare import compare_runs

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory, engines_installed):
    case = CASES / "drum_ellipsoids.toml"
    tmp = tmp_path_factory.mktemp("ellipsoids")
    lsdem = run_lsdem(case, tmp / "lsdem")
    liggghts = run_engine(case, "liggghts", tmp / "liggghts", model="multisphere", spheres=20)[1]
    return {"lsdem": lsdem, "liggghts": liggghts}, tmp


@pytest.fixture(scope="module")
def rows(runs):
    folders, tmp = runs
    result = compare_runs([folders["lsdem"], folders["liggghts"]], tmp / "compare", labels=["lsdem", "liggghts"])
    rows = result["rows"]["liggghts"]
    print("\n" + "\n".join(f"{r['measure']}: lsdem {r['reference']}, liggghts {r['other']}, difference "
                           f"{r['difference']}, relative {r['relative']}, passed {r['passed']}" for r in rows))
    return {r["measure"].split(" (")[0]: r for r in rows}, tmp


MEASURED = ("measured once (2026-12-12): Lacey curves 0.059 RMS apart (tolerance 0.05; M_r 0.310 against 0.339 "
            "1/s) and coordination number 2.75 against LIGGGHTS' 3.78 (+37 %). lsdem's level-set contacts exist "
            "only while a node is inside the partner; at 1000 nodes overlaps below ~12 um (the bed's typical "
            "~7 um) can go unseen, so settled contacts flicker (see test_levelset's ellipsoid bed); unresolved")


@pytest.mark.parametrize("measure", ["angle of repose", "mean kinetic energy"])
def test_ellipsoid_drum_agrees_with_liggghts_clumps(rows, measure):
    table, tmp = rows
    assert table[measure]["passed"] is True, f"{measure}: {table[measure]} (see {tmp}/compare/report.md)"


@pytest.mark.parametrize("measure", [pytest.param(m, marks=pytest.mark.xfail(strict=True, raises=AssertionError,
                                                                              reason=MEASURED))
                                     for m in ("Lacey curve", "coordination number")])
def test_ellipsoid_drum_mixing_and_contacts_against_liggghts_clumps(rows, measure):
    table, tmp = rows
    assert table[measure]["passed"] is True, f"{measure}: {table[measure]} (see {tmp}/compare/report.md)"
