"""The reduced sphere drum (cases/reference/drum_spheres.toml: 1500 spheres of 4 mm, a bed of
~35 % of the drum, 30 rpm, settle 0.8 s, turn 3 s, dt 2e-5 s) in lsdem and LIGGGHTS, and the
same drum without rolling friction in lsdem and YADE, all from lsdem's seeded packing (slow).

Tolerances (never widened to pass): angle of repose within 2 deg, Lacey curves within 0.05
RMS, coordination number and mean kinetic energy within 10 %. A drum bed is chaotic: lsdem
against itself at a time step 1 % shorter (its twin) gives Lacey curves 0.041 RMS apart, so a
single pair of runs passes or fails the 0.05 by chance. Each comparison therefore runs two
twins of lsdem too (time steps 1 % and 2 % shorter; ~5 min a run on one thread while the engine
runs on the other core) and judges the part of each difference beyond their scatter
(reference.compare.judge_systematic: sqrt(mean cross^2 - mean twin^2) over the three lsdem
runs against the engine's); a measure that could not be computed fails.

Known model differences the engines bring (reference/mapping.py): linear tangential springs
(Table 1 softens), LIGGGHTS' cdt rolling torque uses the elastic normal force, YADE counts a
contact twice near facet edges (test_impact.py), both engines' drums are polygons of the
cylinder. YADE's rolling moment is elastic-plastic with the cap eta R_mean |F_n|, 1.5 x lsdem's
mu_r r |F_n| at a facet (R_mean = 1.5 r), and one Ip2 eta serves pairs and facets alike, so no
mapping matches both: with rolling friction YADE's repose was 39.16 deg against lsdem's 36.53
(measured 2026-12-12; its spheres spun 2.6 x less). YADE is therefore compared with rolling
friction off, where the rolling models are gone and the rest (facets, polygonal drum, damping
map) is still there: repose 35.89 against 35.45 deg, Lacey 0.031 RMS, coordination -1.0 %,
kinetic energy +0.4 % (measured 2026-12-12, single pair).
"""

import pytest

from refharness import CASES, assert_agreement, in_background, judge_drum, run_engine, run_lsdem

pytestmark = pytest.mark.slow

CASE = CASES / "drum_spheres.toml"
TWINS = (("time.dt=1.98e-5",), ("time.dt=1.96e-5",))  # lsdem's twins: time steps 1 % and 2 % shorter


def runs(case, engine, tmp):
    """The engine's run (in the background), lsdem's run and its twins; returns (ours, theirs)."""
    theirs = in_background(run_engine, case, engine, tmp / engine)
    ours = [run_lsdem(case, tmp / "lsdem")]
    ours += [run_lsdem(case, tmp / f"lsdem_twin{k}", overrides=twin) for k, twin in enumerate(TWINS, 1)]
    return ours, [theirs.result()[1]]


def test_drum_measures_agree_with_liggghts(tmp_path, liggghts_installed):
    ours, theirs = runs(CASE, "liggghts", tmp_path)
    verdict = judge_drum(ours, theirs, tmp_path / "compare", labels=("lsdem", "liggghts"))
    assert_agreement(verdict, tmp_path / "compare" / "report.md")


def test_drum_measures_agree_with_yade_without_rolling_friction(tmp_path, yade_installed):
    case = tmp_path / "drum_spheres_no_rolling.toml"  # the case names no files, so it may move
    case.write_text(CASE.read_text() + "\n[material]\nrolling_friction = 0.0\n")
    ours, theirs = runs(case, "yade", tmp_path)
    verdict = judge_drum(ours, theirs, tmp_path / "compare", labels=("lsdem", "yade"))
    assert_agreement(verdict, tmp_path / "compare" / "report.md")
