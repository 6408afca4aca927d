"""The Section 4.1 validation case, reduced (cases/reference/drum_ellipsoids.toml: 200 prolate
ellipsoids 2.5/2.5/5 mm, rho = 1150 kg/m^3, Table 2's E = 1e7 Pa instead of 1e8, a 90 x 20 mm
drum at 30 rpm, settle 0.5 s, turn 2.4 s): lsdem's level-set ellipsoids (1000 nodes) against LIGGGHTS' multisphere
clumps of the same ellipsoid (20 spheres, ``shtools.multisphere`` edt fit, volume error -1.3 %,
Dice 0.994, mass corrected to the ellipsoid's), both from lsdem's seeded packing (slow: two
lsdem runs of ~9 min each while LIGGGHTS' ~25 min run takes the other core).

Tolerances are the sphere drum's (never widened to pass): angle of repose within 2 deg,
Lacey curves within 0.05 RMS, coordination number and mean kinetic energy within 10 %.
200 particles cannot resolve 0.05 RMS with one run each: lsdem against itself at a time step
1 % shorter (its twin) gives Lacey curves 0.051-0.059 RMS apart, LIGGGHTS against its twin
0.051, and single lsdem-LIGGGHTS pairs 0.052-0.074 (measured 2026-12-13), so a verdict on one
pair flips by chance. The test runs lsdem and its twin (dt 1.83e-5 s against the auto
1.849e-5 s) and judges the part of each difference beyond the twins' scatter
(reference.compare.judge_systematic: sqrt(mean cross^2 - mean twin^2)); with those runs the
Lacey curves' part was ~0.023 RMS (mean squares 0.00358 across the engines, 0.00304 within
one). A measure that could not be computed fails.

The models differ more than for spheres: a clump's surface is bumpy (its spheres meet in
grooves up to ~0.2 mm deep). lsdem's fitted contact sees the surfaces' overlap between nodes
(the bed's typical overlaps at E = 1e7 Pa, ~7 um, are below the ~12 um a node-based contact
can miss at 1000 nodes): with the law on the penetrating nodes alone the coordination number
was 2.75 against LIGGGHTS' 3.78, with the fitted law 3.86.
"""

import pytest

from refharness import CASES, assert_agreement, in_background, judge_drum, run_engine, run_lsdem

pytestmark = pytest.mark.slow

CASE = CASES / "drum_ellipsoids.toml"
TWIN = ("time.dt=1.83e-5",)  # lsdem's twin: the time step 1 % shorter than the auto 1.849e-5 s


@pytest.fixture(scope="module")
def verdict(tmp_path_factory, liggghts_installed):
    tmp = tmp_path_factory.mktemp("ellipsoids")
    liggghts = in_background(run_engine, CASE, "liggghts", tmp / "liggghts", model="multisphere", spheres=20)
    ours = [run_lsdem(CASE, tmp / "lsdem"), run_lsdem(CASE, tmp / "lsdem_twin", overrides=TWIN)]
    theirs = [liggghts.result()[1]]
    return judge_drum(ours, theirs, tmp / "compare", labels=("lsdem", "liggghts")), tmp / "compare" / "report.md"


def test_ellipsoid_drum_agrees_with_liggghts_clumps(verdict):
    assert_agreement(*verdict)
