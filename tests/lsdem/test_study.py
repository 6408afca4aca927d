"""`lsdem study`: sweep expansion, a local pool with a failing case, a rerun that skips, and Dask."""

import json
from pathlib import Path

import distributed
import pandas as pd
import pytest

from lsdem import cli
from lsdem.study import StudyError, expand, load_study
from tinycases import STUDY_DRUM

BASE = STUDY_DRUM


def _study(folder, sweep, extra=""):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(BASE)
    (folder / "study.toml").write_text(f'name = "tiny"\ncase = "base.toml"\nthreads = 1\n{extra}\n[sweep]\n{sweep}\n'
                                       "[analysis]\nplots = false\n")
    return folder / "study.toml"


def test_expansion_is_the_cartesian_product_and_checks_every_case(tmp_path):
    path = _study(tmp_path, '"drum.rpm" = [10.0, 20.0, 30.0]\n"particles.0.count" = [20, 30]')
    specs = expand(load_study(path), tmp_path / "out")
    assert len(specs) == 6
    ids = [spec.case_id for spec, _ in specs]
    assert len(set(ids)) == 6 and ids[0] == "rpm=10__count=20"
    assert all("rpm = 10.0" in text or "rpm = 20.0" in text or "rpm = 30.0" in text for _, text in specs)
    bad = _study(tmp_path / "bad", '"drum.rpm" = [10.0]\n"material.poisson_ratio" = [0.6]')
    with pytest.raises(StudyError, match=r"poisson_ratio"):
        expand(load_study(bad), tmp_path / "out2")
    with pytest.raises(StudyError, match="unknown key 'sweeps'"):
        (tmp_path / "typo.toml").write_text('case = "base.toml"\n[sweeps]\n"drum.rpm" = [1.0]\n')
        load_study(tmp_path / "typo.toml")


def test_local_study_reports_a_failed_case_goes_on_and_reruns_skip_finished(tmp_path, capsys):
    # 70 spheres pass the case check (volume) but not the fill of this drum: that case fails at run time
    path = _study(tmp_path, '"particles.0.count" = [40, 70]')
    out = tmp_path / "out"
    assert cli.main(["study", str(path), "--out", str(out), "--workers", "2"]) == 1
    captured = capsys.readouterr()
    assert "count=70" in captured.err and "fit" in captured.err
    table = pd.read_csv(out / "results.csv")
    assert list(table["status"]) == ["completed", "failed"]
    good = table.iloc[0]
    assert 0.0 < good["final_lacey"] <= 1.2 and good["mean_coordination_number"] > 0
    metrics = json.loads((out / "runs" / good["case"] / "analysis" / "metrics.json").read_text())
    assert metrics["mixing_rate"] == pytest.approx(good["mixing_rate"], rel=1e-5)
    coordination = metrics["coordination_number"]
    assert coordination["time"][0] == pytest.approx(0.0, abs=0.021)  # the first frame of rotation
    assert good["start_coordination_number"] == pytest.approx(coordination["value"][0], rel=1e-5)
    assert good["end_coordination_number"] == pytest.approx(coordination["value"][-1], rel=1e-5)
    assert good["froude"] == pytest.approx((60.0 * 2 * 3.141592653589793 / 60) ** 2 * 0.015 / 9.81, rel=1e-5)
    stamp = (out / "runs" / good["case"] / "trajectory.h5").stat().st_mtime_ns
    assert cli.main(["study", str(path), "--out", str(out), "--workers", "2"]) == 1
    table = pd.read_csv(out / "results.csv")
    assert list(table["status"]) == ["done", "failed"]
    assert (out / "runs" / good["case"] / "trajectory.h5").stat().st_mtime_ns == stamp  # not run again


def test_study_on_a_local_dask_cluster_of_two_worker_processes(tmp_path, capsys):
    path = _study(tmp_path, '"drum.rpm" = [30.0, 60.0]')
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert cli.main(["study", str(path), "--out", str(out), "--scheduler", cluster.scheduler_address]) == 0
    table = pd.read_csv(out / "results.csv")
    assert list(table["status"]) == ["completed", "completed"] and list(table["rpm"]) == [30.0, 60.0]
    assert (out / "figures" / "lacey_curves.png").stat().st_size > 0
    assert (out / "figures" / "mixing_rate_vs_rpm.png").exists()


def test_dry_run_reports_steps_and_estimates_without_running(tmp_path, capsys):
    path = _study(tmp_path, '"drum.rpm" = [30.0, 60.0]')
    assert cli.main(["study", str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["cases"]) == 2
    case = report["cases"][0]
    assert case["total_steps"] == case["settle_steps"] + case["rotation_steps"] == round(0.4 / 3e-5)
    assert case["estimated_seconds"] > 0
    assert not (tmp_path / "out").exists()


def test_series_are_the_union_of_their_products_and_share_a_common_case(tmp_path):
    text = ('name = "multi"\ncase = "base.toml"\n[set]\n"time.duration" = 0.2\n'
            '[[series]]\nname = "speed"\n[series.sweep]\n"drum.rpm" = [30.0, 60.0]\n"particles.0.count" = [20, 30]\n'
            '[[series]]\nname = "twin"\n[series.set]\n"time.dt" = 2.97e-5\n[series.sweep]\n"particles.0.count" = [20]\n'
            '[[series]]\nname = "again"\n[series.set]\n"drum.rpm" = 30.0\n[series.sweep]\n"particles.0.count" = [30, 40]\n')
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "study.toml").write_text(text)
    study = load_study(tmp_path / "study.toml")
    assert [s.name for s in study.series] == ["speed", "twin", "again"]
    specs = [spec for spec, _ in expand(study, tmp_path / "out")]
    ids = [spec.case_id for spec in specs]
    # 4 + 1 + 2 cases, of which "again"'s rpm 30, count 30 is "speed"'s case: run once, listed in both
    assert ids == ["rpm=30__count=20", "rpm=30__count=30", "rpm=60__count=20", "rpm=60__count=30",
                   "dt=2.97e-05__count=20", "rpm=30__count=40"]
    series = {spec.case_id: spec.descriptors["series"] for spec in specs}
    assert series["rpm=30__count=30"] == "speed+again" and series["dt=2.97e-05__count=20"] == "twin"
    twin = next(spec for spec in specs if spec.case_id.startswith("dt="))
    assert "time.dt=2.97e-05" in twin.overrides and "time.duration=0.2" in twin.overrides
    froude = {spec.case_id: spec.descriptors["froude"] for spec in specs}
    assert froude["rpm=60__count=20"] == pytest.approx(4 * froude["rpm=30__count=20"], rel=1e-12)
    assert froude["dt=2.97e-05__count=20"] == pytest.approx(froude["rpm=60__count=20"], rel=1e-12)
    for bad, message in (('[[series]]\nname = "a"\n[series.sweep]\n"drum.rpm" = [1.0]\n'
                          '[[series]]\nname = "a"\n[series.sweep]\n"drum.rpm" = [2.0]\n', "second series named 'a'"),
                         ('[[series]]\nname = "a b"\n[series.sweep]\n"drum.rpm" = [1.0]\n', "name = 'a b'"),
                         ('[[series]]\nname = "a"\n', r"\[series.sweep\] is empty"),
                         ('[[series]]\nname = "a"\nsweeps = 1\n', "unknown key 'sweeps'")):
        (tmp_path / "bad.toml").write_text('case = "base.toml"\n' + bad)
        with pytest.raises(StudyError, match=message):
            load_study(tmp_path / "bad.toml")


def test_a_study_of_series_runs_each_case_once_and_draws_each_series(tmp_path):
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "study.toml").write_text(
        'name = "series"\ncase = "base.toml"\nthreads = 1\n'
        '[[series]]\nname = "speed"\n[series.sweep]\n"drum.rpm" = [30.0, 60.0]\n'
        '[[series]]\nname = "twin"\n[series.set]\n"time.dt" = 2.97e-5\n[series.sweep]\n"drum.rpm" = [60.0]\n'
        '[[series]]\nname = "again"\n[series.sweep]\n"drum.rpm" = [30.0]\n'
        '[analysis]\nplots = false\n')
    out = tmp_path / "out"
    assert cli.main(["study", str(tmp_path / "study.toml"), "--out", str(out), "--workers", "2"]) == 0
    table = pd.read_csv(out / "results.csv")
    assert list(table["case"]) == ["rpm=30", "rpm=60", "dt=2.97e-05__rpm=60"]
    assert list(table["series"]) == ["speed+again", "speed", "twin"]
    assert list(table["status"]) == ["completed"] * 3
    assert len(list((out / "runs").iterdir())) == 3  # "again"'s one case is "speed"'s, run once
    # the twin differs from its original only in dt: the same bed, a different (chaotic) history
    twin, original = table.iloc[2], table.iloc[1]
    assert twin["froude"] == original["froude"]
    assert twin["mean_translational_energy"] != original["mean_translational_energy"]
    for series in ("speed", "twin", "again"):
        assert (out / "figures" / series / "lacey_curves.png").stat().st_size > 0
    assert (out / "figures" / "speed" / "mixing_rate_vs_rpm.png").exists()
