"""Kill a run of concave level-set bodies at seeded points, resume it, get the uninterrupted run bit for bit.

The sphere runs of test_kill.py never hold more than one patch a pair. Here
20 S_r 0.80 bodies (SH degree 10) fall into a small drum and turn; pairs then
touch at two or more patches, each with its own tangential spring, and a
resumed run must carry every patch's history on exactly. A seeded plan kills
`lsdem run` (SIGKILL through LSDEM_FAULT) at named write windows; one kill
is aimed at the first checkpoint, after the run's progress so far, whose state
holds a pair of two or more patches with tangential history, and the test
checks from the checkpoints the resumes start from that at least one such
state was resumed (so it cannot pass on a run that never held one). The
result must be the uninterrupted run: trajectory frames, contacts, thermo rows,
ParaView frames and the final checkpoint's state and contact arrays.
"""

import subprocess
import time

import numpy as np
import pytest

import faultkit
from lsdem.write.checkpoint import list_checkpoints, load_checkpoint

KILLS = 6
SEED = 20250219
# write windows reached on every launch that makes progress (as in test_kill.py)
STEADY = ("run.frame", "trajectory.frame", "trajectory.flushed", "trajectory.committed", "thermo.row",
          "paraview.frame", "paraview.pvd", "checkpoint.write", "checkpoint.tmp", "checkpoint.renamed")
FALLBACK = "checkpoint.renamed@4=kill"  # a launch whose planned point comes late still dies before the end
SIGKILL_STATUS = -9


@pytest.fixture(scope="module")
def levelset_reference(tmp_path_factory):
    """(case path, run folder, checkpoint interval in steps) of an uninterrupted level-set run."""
    folder = tmp_path_factory.mktemp("levelset_reference")
    case_path = faultkit.write_levelset_case(folder)
    done = subprocess.run(faultkit.start_command(case_path, folder / "run"), env=faultkit.lsdem_env(),
                          capture_output=True, text=True, timeout=600, cwd=faultkit.REPO)
    assert done.returncode == 0, done.stderr
    _, steps = faultkit.expected_times(case_path)
    from lsdem.case import load_case
    from lsdem.run import Schedule, build_templates, time_step

    case = load_case(case_path)
    every = Schedule(case, time_step(case, build_templates(case)[0])[0]).checkpoint_every
    return case_path, folder / "run", every, int(steps[-1])


def newest_checkpoint(run_dir):
    found = list_checkpoints(run_dir)
    return found[-1] if found else (0, None)


def test_levelset_run_killed_at_seeded_points_resumes_bit_identically(tmp_path, levelset_reference):
    case_path, reference_dir, every, last_step = levelset_reference
    history = [step for step, path in list_checkpoints(reference_dir)
               if step < last_step and faultkit.multi_patch_pairs(path)]
    assert history, ("no checkpoint of the reference run holds a pair touching at >= 2 patches with tangential "
                     "history: the case no longer tests what it is for (make the bed denser or longer)")
    rng = np.random.default_rng(SEED)
    plan = [(str(rng.choice(STEADY)), int(rng.integers(1, 5))) for _ in range(KILLS)]
    aimed = int(rng.integers(1, KILLS))  # this kill waits for a multi-patch state
    run_dir = tmp_path / "killed"
    log = []  # (launch, fault rule, exit status, step resumed from next, multi-patch pairs there)
    deadline = time.monotonic() + 120 * (KILLS + 1)
    for number, planned in enumerate(plan + [None]):
        fresh = not (run_dir / "case.toml").exists()
        command = faultkit.start_command(case_path, run_dir) if fresh else faultkit.resume_command(run_dir)
        fault = None
        if planned is not None:
            name, n = planned
            if name == "trajectory.committed" and fresh:
                n += 1  # frame 0 is committed before the loop starts: make the fresh launch step at least once
            fault = f"{name}@{n}=kill,{FALLBACK}"
            if number == aimed:
                start, _ = newest_checkpoint(run_dir)
                later = [step for step in history if step > start]
                if later:  # the checkpoint of that step is written, renamed, then the run dies
                    fault = f"checkpoint.renamed@{(later[0] - start) // every}=kill"
        process = faultkit.popen(command, fault)
        try:
            _, err = process.communicate(timeout=max(10.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            pytest.fail(f"a launch hung (log: {log})")
        step, path = newest_checkpoint(run_dir)
        pairs = faultkit.multi_patch_pairs(path) if path is not None else 0
        log.append(("start" if fresh else "resume", fault, process.returncode, step, pairs))
        if planned is None:
            assert process.returncode == 0, f"the final resume failed: {err}"
            break
        assert process.returncode == SIGKILL_STATUS, f"{fault}: exit {process.returncode}: {err} (log: {log})"
    print(f"\n{KILLS} kills of a level-set run:", *log, sep="\n  ")
    kills = log[:-1]
    assert len(kills) >= 5 and all(entry[2] == SIGKILL_STATUS for entry in kills)
    with_history = [entry for entry in kills if entry[4] > 0]
    assert with_history, f"no resume started from a state with multi-patch tangential history (log: {log})"
    assert len({entry[3] for entry in kills}) >= 3, f"the kills did not spread over the run (log: {log})"

    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)
    final_a = load_checkpoint(list_checkpoints(reference_dir)[-1][1])
    final_b = load_checkpoint(list_checkpoints(run_dir)[-1][1])
    assert final_a[0] == final_b[0]  # the clock: step, time, frames, drum angle, RNG state
    for name in ("position", "velocity", "quaternion", "angular_momentum", "force", "torque"):
        assert np.array_equal(getattr(final_a[1], name), getattr(final_b[1], name)), name
    assert sorted(final_a[2]) == sorted(final_b[2])  # the contact store
    for key, value in final_a[2].items():
        assert value.dtype == final_b[2][key].dtype and np.array_equal(value, final_b[2][key]), key
    assert sorted(final_a[3]) == sorted(final_b[3])
    for key, value in final_a[3].items():
        if isinstance(value, np.ndarray):
            assert value.dtype == final_b[3][key].dtype and np.array_equal(value, final_b[3][key]), key
        else:
            assert value == final_b[3][key], key
