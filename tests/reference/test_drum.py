"""The reduced sphere drum (cases/reference/drum_spheres.toml: 1500 spheres of 4 mm, a bed of
~35 % of the drum, 30 rpm, settle 0.8 s, turn 3 s, dt 2e-5 s) in lsdem, LIGGGHTS and YADE,
all from lsdem's seeded packing, compared by ``reference compare`` (slow: ~15 min on 2 cores),
and the same drum without rolling friction in lsdem and YADE (another ~25 min).

Tolerances (never widened to pass): angle of repose within 2 deg, Lacey curves within 0.05
RMS, coordination number and mean kinetic energy within 10 %. Known model differences
the engines bring (reference/mapping.py): linear tangential springs (Table 1 softens),
LIGGGHTS' cdt rolling torque uses the elastic normal force, YADE's rolling moment is
elastic-plastic and 1.5 x lsdem's at a facet, YADE counts a contact twice near facet edges
(test_impact.py), both engines' drums are polygons of the cylinder.
"""

import pytest

from refharness import CASES, run_engine, run_lsdem
from reference.compare import compare_runs

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory, engines_installed):
    case = CASES / "drum_spheres.toml"
    tmp = tmp_path_factory.mktemp("drum")
    out = {"lsdem": run_lsdem(case, tmp / "lsdem")}
    for engine in ("liggghts", "yade"):
        out[engine] = run_engine(case, engine, tmp / engine)[1]
    return out, tmp


YADE_REPOSE = ("measured once (2026-12-12): YADE's angle of repose 39.16 deg against lsdem's 36.53 (+2.63 > 2 deg); "
               "Lacey, coordination and kinetic energy pass. YADE's spheres spin 2.6 x less (rotational energy "
               "0.039 against 0.102 mJ). With rolling friction off the two agree in every measure (repose 35.89 "
               "against 35.45 deg, test_drum_measures_agree_with_yade_without_rolling_friction), so the gap is "
               "YADE's rolling resistance (the known difference: its cap eta R_mean |F_n| is 1.5 x lsdem's "
               "mu_r r |F_n| at a facet (R_mean = 1.5 r), and one Ip2 eta serves pairs and facets alike, so the "
               "mapping cannot match both)")


@pytest.mark.parametrize("engine", ["liggghts",
                                    pytest.param("yade", marks=pytest.mark.xfail(strict=True, raises=AssertionError,
                                                                                 reason=YADE_REPOSE))])
def test_drum_measures_agree_with_lsdem(runs, engine):
    folders, tmp = runs
    result = compare_runs([folders["lsdem"], folders[engine]], tmp / f"compare_{engine}", labels=["lsdem", engine])
    rows = result["rows"][engine]
    print("\n" + "\n".join(f"{r['measure']}: lsdem {r['reference']}, {engine} {r['other']}, difference "
                           f"{r['difference']}, relative {r['relative']}, passed {r['passed']}" for r in rows))
    failed = [r["measure"] for r in rows if r["passed"] is False]
    assert not failed, f"{engine} differs from lsdem beyond tolerance in {failed}: see {tmp}/compare_{engine}/report.md"


def test_drum_measures_agree_with_yade_without_rolling_friction(tmp_path, engines_installed):
    """The same drum with rolling friction off (mu_r = 0): the facets' double contacts, the
    polygonal drum and the damping mapping are all still there, only the rolling models are
    gone. Measured once (2026-12-12, ~28 min on 2 cores): repose lsdem 35.45, YADE 35.89 deg;
    Lacey RMS 0.031; coordination number 3.105 / 3.073 (-1.0 %); mean kinetic energy 1.335 /
    1.340 mJ (+0.4 %)."""
    case = tmp_path / "drum_spheres_no_rolling.toml"  # the case names no files, so it may move
    case.write_text((CASES / "drum_spheres.toml").read_text() + "\n[material]\nrolling_friction = 0.0\n")
    lsdem_run = run_lsdem(case, tmp_path / "lsdem")
    yade_run = run_engine(case, "yade", tmp_path / "yade")[1]
    result = compare_runs([lsdem_run, yade_run], tmp_path / "compare", labels=["lsdem", "yade"])
    rows = result["rows"]["yade"]
    print("\n" + "\n".join(f"{r['measure']}: lsdem {r['reference']}, yade {r['other']}, difference "
                           f"{r['difference']}, passed {r['passed']}" for r in rows))
    failed = [r["measure"] for r in rows if r["passed"] is False]
    assert not failed, f"yade differs from lsdem beyond tolerance in {failed}: see {tmp_path}/compare/report.md"
