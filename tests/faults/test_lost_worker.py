"""A Dask worker lost in the middle of a case: the study completes with the undisturbed study's results.

A study of two cases runs on a ``distributed.LocalCluster`` of two worker
processes. Every `lsdem run` sleeps three seconds right after its second
checkpoint (an LSDEM_FAULT rule in the workers' environment, in both
studies); in that window the test SIGKILLs the worker process running one
case. Then:

* the case's `lsdem run` child dies with its worker (run_case has it ask for
  SIGKILL when the worker goes), so nothing goes on writing the run folder;
* the scheduler reschedules the task on a live worker (Dask gives a task up,
  as KilledWorker, only when more workers than its allowed-failures, 3 by
  default, died running it) and run_case resumes the run from the checkpoint
  the worker died after, as the case's log shows;
* results.csv equals the undisturbed study's in every column but the two
  wall-clock ones (wall_seconds, run_wall_seconds: the time a case took
  differs from run to run by nature), each case's metrics.json is equal as a
  whole, and each run folder is bit-identical to the undisturbed one.

The same runs with the children left alive after their worker (as where
PR_SET_PDEATHSIG is missing): the orphaned run holds the folder's lock, the
rescheduled case waits for it, and the results are the same.

A second test checks the run folder's lock: while one `lsdem run` writes a
folder, a second one on it refuses with one line and changes nothing.
"""

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import distributed
import pandas as pd
import pytest

import faultkit
from tinycases import STUDY_DRUM


CASE = STUDY_DRUM
STUDY = """name = "lost"
case = "base.toml"
threads = 1
[sweep]
"drum.rpm" = [30.0, 60.0]
[analysis]
plots = false
"""
WINDOW = "checkpoint.renamed@2=sleep:3"  # every launch: a kill after the second checkpoint lands here
WALL_CLOCK = ("wall_seconds", "run_wall_seconds")
VICTIM = "rpm=30"


def write_study(folder):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(CASE)
    (folder / "study.toml").write_text(STUDY)
    return folder / "study.toml"


def study_in_thread(study_file, out, address):
    """`lsdem study` on the cluster in a thread; returns (thread, result dict with "status")."""
    from lsdem import cli

    result = {}

    def target():
        result["status"] = cli.main(["study", str(study_file), "--out", str(out), "--scheduler", address])

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, result


def lsdem_runs_of(run_dir):
    """(pid, parent pid) of each live `lsdem run` process whose command line names ``run_dir``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            status = (entry / "status").read_text()
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if "lsdem.cli" in words and "run" in words and str(run_dir) in words and alive(int(entry.name)):
            parent = int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))
            found.append((int(entry.name), parent))
    return found


def alive(pid):
    """True while ``pid`` runs (a zombie, dead but not yet reaped, counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def wait_until(condition, timeout, what, log=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    tail = log.read_text()[-1500:] if log is not None and log.exists() else ""
    processes = subprocess.run(["ps", "-eo", "pid,ppid,stat,etime,args"], capture_output=True, text=True).stdout
    lsdem = "\n".join(line for line in processes.splitlines() if "lsdem" in line or "PID" in line)
    pytest.fail(f"timed out after {timeout} s waiting for {what}\nlog:\n{tail}\nprocesses:\n{lsdem}")


# a worker preload for the variant where the case's children outlive their worker, as they do
# where PR_SET_PDEATHSIG is missing (not Linux): only the run folder's lock guards the folder then
OUTLIVE = """\
import lsdem.study
lsdem.study._die_with_worker = lambda: None
"""


@pytest.fixture(params=["children die with the worker", "children outlive the worker"])
def cluster(request, monkeypatch, tmp_path):
    monkeypatch.setenv("LSDEM_FAULT", WINDOW)  # the workers (and their `lsdem run` children) inherit it
    preload = []
    if request.param == "children outlive the worker":
        (tmp_path / "outlive.py").write_text(OUTLIVE)
        preload = [str(tmp_path / "outlive.py")]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  preload=preload) as cluster:
        yield cluster, request.param == "children die with the worker"


def comparable(table):
    return table.drop(columns=[c for c in WALL_CLOCK if c in table.columns]).to_csv(index=False)


def test_a_worker_killed_in_a_case_leaves_the_results_of_an_undisturbed_study(tmp_path, cluster):
    cluster, children_die = cluster
    address = cluster.scheduler_address
    study_file = write_study(tmp_path / "study")
    calm, lost = tmp_path / "calm", tmp_path / "lost"

    thread, result = study_in_thread(study_file, calm, address)
    thread.join(timeout=600)
    assert not thread.is_alive() and result.get("status") == 0, result

    with distributed.Client(address) as client:
        workers = set(client.run(os.getpid).values())
    assert len(workers) == 2
    victim_dir = lost / "runs" / VICTIM
    thread, result = study_in_thread(study_file, lost, address)
    # the victim's run sleeps right after its second checkpoint: kill its worker there
    # (minutes only when numba must compile first: a kernel changed since the cache was written)
    wait_until(lambda: len(list((victim_dir / "checkpoints").glob("step_*.h5"))) >= 2, 600,
               "the second checkpoint of the victim's run", lost / "logs" / f"{VICTIM}.log")
    (child, worker), = wait_until(lambda: lsdem_runs_of(victim_dir), 10, "the victim's lsdem run process")
    assert worker in workers, "the victim's lsdem run is not a child of a Dask worker"
    newest = lambda: sorted(int(p.stem.split("_")[1]) for p in (victim_dir / "checkpoints").glob("step_*.h5"))[-1]
    killed_at = newest()
    os.kill(worker, signal.SIGKILL)
    if children_die:
        wait_until(lambda: not alive(child), 5, "the lost worker's lsdem run to die with it")
        assert newest() == killed_at, (f"the lost worker's lsdem run went on writing its folder after the kill, "
                                       f"from step {killed_at} to step {newest()}")
    else:  # the orphan is held stopped (its lock held) until the rescheduled case says it waits for it
        os.kill(child, signal.SIGSTOP)
        try:
            assert alive(child), "the variant meant to keep the lost worker's lsdem run alive did not"
            log = lost / "logs" / f"{VICTIM}.log"
            wait_until(lambda: f"waiting for pid {child}, " in log.read_text(), 120,
                       "the rescheduled case to wait for the orphan's lock", log)
        except BaseException:
            os.kill(child, signal.SIGKILL)  # no orphan outlives a failed test
            raise
        os.kill(child, signal.SIGCONT)

    thread.join(timeout=600)
    assert not thread.is_alive(), "the study did not end after the lost worker"
    assert result.get("status") == 0, result

    log = (lost / "logs" / f"{VICTIM}.log").read_text()
    launches = [line for line in log.splitlines() if line.startswith("$ ") and " run " in line]
    assert "--resume" not in launches[0], launches
    if children_die:  # the rescheduled case resumes the run from the checkpoint its worker died after
        assert len(launches) == 2 and "--resume" in launches[1], launches
        assert f"resuming {victim_dir} at step {killed_at} " in log, log[-2000:]
    else:  # it waited for the orphan's lock, found the run completed by it and only analysed it
        assert len(launches) == 1, launches
        assert not alive(child)

    a, b = pd.read_csv(calm / "results.csv"), pd.read_csv(lost / "results.csv")
    assert list(a["status"]) == list(b["status"]) == ["completed", "completed"]
    assert comparable(a) == comparable(b)
    assert set(WALL_CLOCK) <= set(a.columns)  # the only columns left out
    for case in a["case"]:
        metrics = [json.loads((root / "runs" / case / "analysis" / "metrics.json").read_text())
                   for root in (calm, lost)]
        assert metrics[0] == metrics[1], case
        faultkit.assert_same_run(calm / "runs" / case, lost / "runs" / case)


def test_a_second_run_on_a_folder_being_written_refuses_and_changes_nothing(tmp_path, tiny_reference):
    case_path, reference_dir = tiny_reference
    run_dir = tmp_path / "run"
    first = faultkit.popen(faultkit.start_command(case_path, run_dir), fault="checkpoint.renamed@2=sleep:30")
    try:
        wait_until(lambda: len(list((run_dir / "checkpoints").glob("step_*.h5"))) >= 2, 120,
                   "the first run's second checkpoint")
        before = {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}
        second = faultkit.run_lsdem("run", "--resume", run_dir, "--threads", "1")
        lines = [line for line in second.stderr.splitlines() if line.strip()]
        assert second.returncode == 2 and len(lines) == 1, second.stderr
        assert "being written by another lsdem run" in lines[0] and f"pid {first.pid} " in lines[0], lines[0]
        assert str(run_dir / "run.lock") in lines[0], lines[0]
        after = {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}
        assert after == before
    finally:
        first.kill()
        first.wait()
    # the lock dies with its holder: the folder resumes at once
    done = faultkit.run_lsdem("run", "--resume", run_dir, "--threads", "1")
    assert done.returncode == 0, done.stderr
    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)
