"""The Section 4.1 validation case, reduced (cases/reference/drum_ellipsoids.toml: 200 prolate
ellipsoids 2.5/2.5/5 mm, rho = 1150 kg/m^3, Table 2's E = 1e7 Pa instead of 1e8, a 90 x 20 mm
drum at 30 rpm, settle 0.5 s, turn 2.4 s): lsdem's level-set ellipsoids (1000 nodes) against LIGGGHTS' multisphere
clumps of the same ellipsoid (20 spheres, ``shtools.multisphere`` edt fit, volume error -1.3 %,
Dice 0.994, mass corrected to the ellipsoid's), both from lsdem's seeded packing, compared by
``reference compare`` (slow: ~40 min on 2 cores).

Tolerances are the sphere drum's (never widened to pass): angle of repose within 2 deg,
Lacey curves within 0.05 RMS, coordination number and mean kinetic energy within 10 %.
The models differ more than for spheres: a clump's surface is bumpy (its spheres meet in
grooves up to ~0.2 mm deep), it touches with several spheres where the level-set body
touches in one patch, and LIGGGHTS' coordination number counts clump pairs once only after
parse merges member contacts.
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


def test_ellipsoid_drum_liggghts_multisphere_against_lsdem_levelset(runs):
    folders, tmp = runs
    result = compare_runs([folders["lsdem"], folders["liggghts"]], tmp / "compare", labels=["lsdem", "liggghts"])
    rows = result["rows"]["liggghts"]
    print("\n" + "\n".join(f"{r['measure']}: lsdem {r['reference']}, liggghts {r['other']}, difference "
                           f"{r['difference']}, relative {r['relative']}, passed {r['passed']}" for r in rows))
    failed = [r["measure"] for r in rows if r["passed"] is False]
    assert not failed, f"LIGGGHTS clumps differ from lsdem beyond tolerance in {failed}: see {tmp}/compare/report.md"
