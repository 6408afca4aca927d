"""cases/paper_reduced: the reduced paper study loads, every case passes the case contract and
dry-runs, and its drum keeps the paper's fill, Froude numbers and twin time step."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from lsdem.physics import froude_number
from lsdem.study import combinations, load_study, run_study

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / "cases" / "paper_reduced" / "study.toml"
PAPER_RADIUS, PAPER_LENGTH, PAPER_COUNT, PAPER_RPM = 0.1, 0.05, 10_000, (10.0, 30.0, 60.0)


def _froude(rpm, radius):
    return froude_number(rpm * 2.0 * math.pi / 60.0, radius)


def test_reduced_study_dry_runs_with_the_papers_fill_speeds_and_twins():
    from lsdem.case import load_case

    study = load_study(STUDY)
    series = {s.name: s for s in study.series}
    assert sorted(series) == ["degree", "sphericity", "twin"]
    base = load_case(study.base_case)
    # the paper's solid fraction: 10,000 bodies of 4 mm in pi (0.1 m)^2 (0.05 m)
    body = math.pi / 6.0 * base.particles[0].equivalent_diameter ** 3
    paper = PAPER_COUNT * body / (math.pi * PAPER_RADIUS ** 2 * PAPER_LENGTH)
    reduced = base.particles[0].count * body / base.drum.volume
    assert reduced == pytest.approx(paper, rel=0.01)
    assert base.drum.radius / PAPER_RADIUS == pytest.approx(0.25)
    speeds = sorted(set(series["sphericity"].sweep["drum.rpm"]) | {series["degree"].fixed["drum.rpm"]}
                    | {series["twin"].fixed["drum.rpm"]})
    assert [_froude(r, base.drum.radius) for r in speeds] == pytest.approx(
        [_froude(r, PAPER_RADIUS) for r in PAPER_RPM], rel=2e-3)

    rows, failed = run_study(STUDY, dry_run=True)
    assert not failed and len(rows) == len(combinations(study)) == 28
    by_case = {row["case"]: row for row in rows}
    twins = [case_id for case_id, _, _, series in combinations(study) if series == ["twin"]]
    assert len(twins) == 2
    for twin in twins:
        original = twin.replace("rpm=60__dt=1.71349e-05__", "") + "__rpm=60"
        assert by_case[twin]["dt"] == pytest.approx(0.99 * by_case[original]["dt"], rel=1e-4)
    assert all(row["estimated_seconds"] > 0 for row in rows)


def _report():
    spec = importlib.util.spec_from_file_location("paper_reduced_report", ROOT / "cases" / "paper_reduced" / "report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_report_reads_a_pdf_tail_and_judges_against_the_twin_scatter():
    report = _report()
    # an exponential PDF of F/<F> on log bins, as lsdem analyze bins it: P(x > 3) = e^-3 up to the bin edges
    centres = np.geomspace(1e-3, 30.0, 400)
    tail = report.tail_probability({"bin_centres": centres.tolist(), "density": np.exp(-centres).tolist()})
    edge = centres[centres > 3.0][0] / math.sqrt(centres[1] / centres[0])  # the first tail bin's lower edge
    assert tail == pytest.approx(math.exp(-edge), rel=0.01)
    assert math.isnan(report.tail_probability({}))
    assert report.verdict(0.3, 0.1) == "agrees" and report.verdict(0.05, 0.1) == "agrees within scatter"
    assert report.verdict(-0.3, 0.1) == "disagrees" and report.verdict(-0.05, 0.1) == "disagrees within scatter"
    assert report.verdict(0.15, 0.1, flat=True) == "agrees" and report.verdict(0.25, 0.1, flat=True) == "disagrees"
    assert report.verdict(math.nan, 0.1) == "pending" and report.verdict(0.1, math.nan, flat=True) == "pending"
