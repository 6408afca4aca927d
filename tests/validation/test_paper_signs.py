"""Slow: the signs of the paper's shape effect, rerun in a small drum (issue 22, part 4).

A sphere and the real particle's S_r = 0.77 member (cases/shapes/ottawa-20002) in the
reduced study's drum (cases/paper_reduced/drum.toml) scaled down to R = 25 mm, L = 16 mm,
the paper's fill (167 bodies) and the Froude number of its 30 rpm (60 rpm here), 3 s of
rotation. The demo study (160 bodies, S_r 0.80) found spheres mixing faster, with a lower
repose angle and a lower coordination number than concave bodies, each by far more than
its twin scatter; this test checks those three signs. The reduced study's twins
(docs/reproduction/README.md) say which signs are robust at the paper's fill: keep only
those here. ~10 min on 2 cores.

Run with ``python -m pytest -m slow tests/validation/test_paper_signs.py``.
"""

from pathlib import Path

import pandas as pd
import pytest

from lsdem.study import run_study

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def test_spheres_mix_faster_pile_lower_and_touch_fewer_than_concave_bodies(tmp_path):
    base = ROOT / "cases" / "paper_reduced" / "drum.toml"
    shape = ROOT / "cases" / "shapes" / "ottawa-20002" / "sphericity" / "S0.77_N10.anm"
    study = tmp_path / "study.toml"
    study.write_text(
        f'name = "signs"\ncase = "{base}"\nthreads = 1\n'
        '[set]\n"drum.radius" = 0.025\n"drum.length" = 0.016\n"particles.0.count" = 167\n'
        '"drum.rpm" = 60.0\n"time.duration" = 3.0\n"time.settle" = 0.4\n'
        f'[sweep]\n"particles.0.shape" = ["{shape}", "sphere"]\n'
        '[analysis]\nwindow = [1.0, 3.0]\nplots = false\n')
    rows, failed = run_study(study, out=tmp_path / "out", workers=2)
    assert not failed, failed
    table = pd.read_csv(tmp_path / "out" / "results.csv").set_index("shape")
    sphere, concave = table.loc["sphere"], table.loc["S0.77_N10"]
    assert sphere["mixing_rate"] > concave["mixing_rate"]
    assert sphere["repose_angle_deg"] < concave["repose_angle_deg"]
    assert sphere["mean_coordination_number"] < concave["mean_coordination_number"]
