"""The reduced sphere drum (cases/reference/drum_spheres.toml: 1500 spheres of 4 mm, a bed of
~35 % of the drum, 30 rpm, settle 0.8 s, turn 3 s, dt 2e-5 s) in lsdem, LIGGGHTS and YADE,
all from lsdem's seeded packing, compared by ``reference compare`` (slow: ~15 min on 2 cores).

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
               "0.039 against 0.102 mJ). Flat-wall impacts and rolling agree exactly, so the suspects are YADE's "
               "double contacts near facet edges and its 1.5 x rolling cap at facets; unresolved")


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
