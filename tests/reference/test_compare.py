"""reference.compare on hand-made metrics.json files: differences, verdicts, report, plots."""

import json
import math

import numpy as np
import pytest

from reference import cli
from reference.compare import compare_metrics, compare_runs, lacey_rms
from reference.errors import ReferenceError


def metrics(repose=30.0, lacey_shift=0.0, cn=4.0, ke=(1e-3, 2e-4), rate=0.5):
    t = np.linspace(0, 3, 61)
    m = np.clip(1 - np.exp(-rate * t * 2), 0, 1) + lacey_shift
    f = np.linspace(0.05, 4, 40)
    return {"lacey": {"time": t.tolist(), "M": m.tolist()}, "mixing_rate": rate, "mixing_rate_stderr": 0.01,
            "repose_angle_deg": repose, "coordination_number": {"time": t.tolist(), "value": [cn] * len(t)},
            "mean_coordination_number": cn,
            "kinetic_energy": {"time": t.tolist(), "translational": [ke[0]] * len(t), "rotational": [ke[1]] * len(t)},
            "mean_kinetic_energy": {"translational": ke[0], "rotational": ke[1]},
            "normal_force_pdf": {"bin_centres": f.tolist(), "density": np.exp(-f).tolist()}}


def run_folder(tmp_path, name, m):
    run = tmp_path / name
    (run / "analysis").mkdir(parents=True)
    (run / "analysis" / "metrics.json").write_text(json.dumps(m))
    return run


def verdicts(rows):
    return {r["measure"]: r["passed"] for r in rows}


def test_identical_runs_pass_with_zero_differences():
    rows = compare_metrics(metrics(), metrics())
    v = verdicts(rows)
    assert v["angle of repose"] and v["Lacey curve (RMS)"] and v["coordination number"] and v["mean kinetic energy"]
    assert all(r["difference"] in (0.0, None) for r in rows)


@pytest.mark.parametrize("change, measure, inside, outside", [
    ("repose", "angle of repose", 31.9, 32.1),
    ("lacey_shift", "Lacey curve (RMS)", 0.049, 0.051),
    ("cn", "coordination number", 4.39, 4.41),
])
def test_each_tolerance_is_applied_at_its_edge(change, measure, inside, outside):
    base = metrics()
    assert verdicts(compare_metrics(base, metrics(**{change: inside})))[measure] is True
    assert verdicts(compare_metrics(base, metrics(**{change: outside})))[measure] is False


def test_kinetic_energy_is_judged_on_the_total():
    base = metrics(ke=(1e-3, 0.0))
    assert verdicts(compare_metrics(base, metrics(ke=(0.95e-3, 0.14e-3))))["mean kinetic energy"] is True
    assert verdicts(compare_metrics(base, metrics(ke=(0.95e-3, 0.16e-3))))["mean kinetic energy"] is False


def test_lacey_rms_interpolates_on_the_common_times():
    t = np.linspace(0, 2, 21)
    coarse = np.linspace(0, 3, 7)
    assert lacey_rms((t, t / 2), (coarse, coarse / 2)) == pytest.approx(0.0, abs=1e-12)
    assert lacey_rms((t, t / 2), (coarse, coarse / 2 + 0.1)) == pytest.approx(0.1)


def test_compare_runs_writes_report_json_and_plots(tmp_path):
    a = run_folder(tmp_path, "lsdem", metrics())
    b = run_folder(tmp_path, "liggghts", metrics(repose=33.0))
    c = run_folder(tmp_path, "yade", metrics(cn=4.1))
    result = compare_runs([a, b, c], tmp_path / "cmp", labels=["lsdem", "liggghts", "yade"])
    assert result["passed"] is False and "liggghts: angle of repose" in result["summary"]
    record = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert set(record["comparisons"]) == {"liggghts", "yade"}
    report = (tmp_path / "cmp" / "report.md").read_text()
    assert "| angle of repose (deg) | 30 | 33 | 3 |" in report and "**FAIL**" in report
    for name in ("lacey.png", "kinetic_energy.png", "coordination.png", "force_pdf.png"):
        assert (tmp_path / "cmp" / name).stat().st_size > 1000


def test_compare_cli_reports_bad_metrics_with_the_file(tmp_path, capsys):
    a = run_folder(tmp_path, "a", metrics())
    b = tmp_path / "b"
    (b / "analysis").mkdir(parents=True)
    (b / "analysis" / "metrics.json").write_text('{"lacey": {"time": [0, 1]}}')
    assert cli.main(["compare", str(a), str(b), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "metrics.json" not in err or "lacey" in err
    assert "key 'lacey' must hold time, M" in err
    (b / "analysis" / "metrics.json").write_text('{"lacey": ')
    assert cli.main(["compare", str(a), str(b), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    assert "metrics.json:1: not readable JSON" in capsys.readouterr().err


def test_twin_gives_each_row_the_references_own_scatter_and_leaves_verdicts_alone():
    base = metrics()
    twin = metrics(repose=31.5, lacey_shift=0.03, cn=4.08)  # the reference's own scatter: 1.5 deg, 0.03, 2 %
    other = metrics(repose=31.0, lacey_shift=0.06, cn=4.2)  # 1 deg (inside it), 0.06 (outside), 5 % (outside)
    plain = compare_metrics(base, other)
    from reference.compare import add_scatter

    rows = {r["measure"]: r for r in add_scatter(compare_metrics(base, other), compare_metrics(base, twin))}
    assert rows["angle of repose"]["scatter"] == pytest.approx(1.5)
    assert rows["angle of repose"]["within_scatter"] is True
    assert rows["Lacey curve (RMS)"]["scatter"] == pytest.approx(0.03)
    assert rows["Lacey curve (RMS)"]["passed"] is False and rows["Lacey curve (RMS)"]["within_scatter"] is False
    assert rows["coordination number"]["scatter"] == pytest.approx(0.02)  # relative, as its tolerance
    assert rows["coordination number"]["passed"] is True and rows["coordination number"]["within_scatter"] is False
    assert rows["mixing rate M_r"]["within_scatter"] is True  # same rate in all three: 0 <= 0
    assert verdicts(plain) == {m: r["passed"] for m, r in rows.items()}


def test_compare_cli_twin_adds_the_scatter_columns(tmp_path, capsys):
    a = run_folder(tmp_path, "lsdem", metrics())
    b = run_folder(tmp_path, "liggghts", metrics(lacey_shift=0.07))
    twin = run_folder(tmp_path, "lsdem_twin", metrics(lacey_shift=-0.08))
    out = tmp_path / "cmp"
    assert cli.main(["compare", str(a), str(b), "--out", str(out), "--no-plots", "--twin", str(twin)]) == 0
    summary = capsys.readouterr().out
    assert "1 out of tolerance" in summary and "1 of them within the reference's own scatter" in summary
    report = (out / "report.md").read_text()
    assert "| own scatter | within it |" in report and "| 0.08 | yes |" in report
    record = json.loads((out / "comparison.json").read_text())
    assert record["twin"]["run"] == str(twin)
    lacey = next(r for r in record["comparisons"]["liggghts"] if r["measure"] == "Lacey curve (RMS)")
    assert lacey["passed"] is False and lacey["scatter"] == pytest.approx(0.08) and lacey["within_scatter"] is True


def test_systematic_difference_by_hand():
    from reference.compare import systematic_difference

    # mean(cross^2) = (0.0025 + 0.0049) / 2 = 0.0037, mean(within^2) = 0.0025: sqrt(0.0012)
    assert systematic_difference([0.05, -0.07], [0.05]) == pytest.approx(math.sqrt(0.0012), rel=1e-12)
    assert systematic_difference([0.04], [0.05, 0.06]) == 0.0  # all of it is scatter
    with pytest.raises(ReferenceError):
        systematic_difference([0.05], [])


def test_judge_systematic_sees_through_the_scatter_and_not_past_an_offset():
    from reference.compare import judge_systematic

    ours = [metrics(lacey_shift=0.0, repose=30.0), metrics(lacey_shift=0.04, repose=31.0)]  # twins
    within = [compare_metrics(ours[0], ours[1])]
    near = metrics(lacey_shift=0.06, repose=32.5)  # one pair 0.06 RMS and 2.5 deg apart: out of tolerance
    assert verdicts(compare_metrics(ours[0], near))["Lacey curve (RMS)"] is False
    verdict = judge_systematic([compare_metrics(a, near) for a in ours], within)
    # Lacey: cross 0.06, 0.02 -> sqrt(0.002 - 0.0016) = 0.02; repose: 2.5, 1.5 -> sqrt(4.25 - 1) = 1.80 deg
    assert verdict["Lacey curve (RMS)"]["systematic"] == pytest.approx(0.02, rel=1e-9)
    assert verdict["angle of repose"]["systematic"] == pytest.approx(math.sqrt(3.25), rel=1e-9)
    assert verdict["Lacey curve (RMS)"]["passed"] is True and verdict["angle of repose"]["passed"] is True
    assert verdict["coordination number"]["systematic"] == 0.0  # the same in every run
    assert "mixing rate M_r" not in verdict  # no tolerance, no verdict
    far = metrics(lacey_shift=0.12, repose=34.0)  # cross 0.12, 0.08 -> 0.094; 4, 3 -> 3.2 deg
    verdict = judge_systematic([compare_metrics(a, far) for a in ours], within)
    assert verdict["Lacey curve (RMS)"]["systematic"] == pytest.approx(math.sqrt(0.0088), rel=1e-9)
    assert verdict["Lacey curve (RMS)"]["passed"] is False and verdict["angle of repose"]["passed"] is False


def test_judge_systematic_leaves_a_measure_no_run_gave_unjudged():
    from reference.compare import judge_systematic

    ours = [metrics(), metrics(repose=30.5)]
    other = metrics()
    del other["repose_angle_deg"]
    verdict = judge_systematic([compare_metrics(a, other) for a in ours], [compare_metrics(*ours)])
    assert verdict["angle of repose"]["systematic"] is None and verdict["angle of repose"]["passed"] is None
    assert verdict["Lacey curve (RMS)"]["passed"] is True
