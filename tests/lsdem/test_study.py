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
