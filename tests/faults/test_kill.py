"""Kill `lsdem run` at any moment, resume it, lose nothing (issue 6, point 1).

A seeded plan of SIGKILLs: some at named write windows through the
LSDEM_FAULT hook (inside a trajectory frame, between a checkpoint's temporary
file and its rename, half-way through a thermo row, ...), the rest after a
random delay (during start-up, stepping or writing). After each kill the run
is resumed with ``lsdem run --resume`` (or started again if it died before
writing its case.toml), until it completes. The result must be the schedule's
every frame, once, readable, and bit-identical to an uninterrupted run.
"""

import subprocess
import time

import numpy as np
import pytest

import faultkit
from lsdem.write import faults

# points reached on every launch that makes progress (a frame or a checkpoint)
STEADY = ("run.frame", "trajectory.frame", "trajectory.flushed", "trajectory.committed", "thermo.row",
          "paraview.frame", "paraview.pvd", "checkpoint.write", "checkpoint.tmp", "checkpoint.renamed")
SIGKILL_STATUS = -9


def kill_plan(rng, kills):
    """(kind, detail) per kill: ("point", (name, n)) or ("timer", seconds); every point at least once."""
    names = list(faults.POINTS)
    plan = [("point", (name, 1)) for name in names]
    while len(plan) < kills:
        if rng.random() < 0.55:
            plan.append(("point", (str(rng.choice(STEADY)), int(rng.integers(1, 4)))))
        else:
            plan.append(("timer", float(rng.uniform(0.3, 4.0))))
    order = rng.permutation(len(plan))
    return [plan[k] for k in order]


def fault_rules(name, n, fresh):
    """LSDEM_FAULT text: the planned point, and a fallback so the launch dies even if that point is not
    reached (run.start only on a fresh start, trajectory.truncate only on a resume)."""
    if (name == "run.start" and not fresh) or (name == "trajectory.truncate" and fresh):
        name, n = "trajectory.committed", 1
    return f"{name}@{n}=kill,checkpoint.renamed@3=kill"  # the fallback


def kill_and_resume(case_path, run_dir, plan, deadline):
    """Apply the plan; returns the log of (launch kind, planned kill, exit status)."""
    log = []
    for kind, detail in plan + [(None, None)]:
        fresh = not (run_dir / "case.toml").exists()
        command = faultkit.start_command(case_path, run_dir) if fresh else faultkit.resume_command(run_dir)
        # a timer launch also dies at its third checkpoint at the latest: a late timer cannot let it finish
        fault = fault_rules(*detail, fresh) if kind == "point" else ("checkpoint.renamed@3=kill" if kind else None)
        process = faultkit.popen(command, fault)
        if kind == "timer":
            try:
                process.wait(timeout=detail)
            except subprocess.TimeoutExpired:
                process.kill()
        try:
            _, err = process.communicate(timeout=max(10.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            pytest.fail("a launch hung")
        log.append(("start" if fresh else "resume", kind, detail, process.returncode))
        if kind is None:
            assert process.returncode == 0, f"the final resume failed: {err}"
            return log
        assert process.returncode in (0, SIGKILL_STATUS), f"{kind} {detail}: exit {process.returncode}: {err}"
        if process.returncode == 0:
            pytest.fail(f"the run completed after {len(log)} launches, before its plan of {len(plan)} kills "
                        f"was used up; lengthen the case (log: {log})")
    return log


def survive(tmp_path, reference, kills, seed):
    case_path, reference_dir = reference
    rng = np.random.default_rng(seed)
    plan = kill_plan(rng, kills)
    run_dir = tmp_path / "killed"
    log = kill_and_resume(case_path, run_dir, plan, time.monotonic() + 60 * kills)
    killed = [entry for entry in log if entry[3] == SIGKILL_STATUS]
    assert len(killed) >= kills
    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)
    return log


def test_twenty_kills_lose_nothing(tmp_path, tiny_reference):
    log = survive(tmp_path, tiny_reference, kills=20, seed=20240611)
    print(f"{len(log) - 1} kills survived:", *log, sep="\n  ")


@pytest.mark.slow
def test_a_hundred_kills_lose_nothing(tmp_path_factory, tmp_path):
    reference = faultkit.reference_run(tmp_path_factory.mktemp("long_reference"), count=30, settle=0.05,
                                       duration=0.25, frame=0.002, checkpoint=0.004)
    log = survive(tmp_path, reference, kills=100, seed=7)
    print(f"{len(log) - 1} kills survived")
