"""SIGINT and SIGTERM write a checkpoint and exit cleanly, saying how to resume (issue 6, point 2).

Each signal is sent at moments held open by an LSDEM_FAULT sleep: while the
run folder is being set up, in the middle of writing a trajectory frame, and
while a checkpoint sits in its temporary file. Each time the run must
finish the write it was in, checkpoint the step it reached, exit with status
130 and one last line naming the signal, the step and the resume command;
resuming must then give the uninterrupted run, bit for bit.
"""

import signal
import time

import pytest

import faultkit
from lsdem.write.checkpoint import list_checkpoints, load_checkpoint
from lsdem.write.trajectory import read_trajectory


def _frames(run_dir):
    try:
        return read_trajectory(run_dir / "trajectory.h5", contacts=False)["frames_complete"]
    except (OSError, ValueError):
        return 0


MOMENTS = {
    # fault rule, and when the test knows the process is inside it
    "setup": ("run.start=sleep:1.2", lambda d: (d / "template_0.h5").exists()),
    "frame": ("trajectory.frame@4=sleep:1.2", lambda d: _frames(d) >= 3),
    "checkpoint": ("checkpoint.tmp@2=sleep:1.2",
                   lambda d: (d / "checkpoints").is_dir() and any(p.name.endswith(".tmp") for p in (d / "checkpoints").iterdir())),
}


# both signals at the set-up, one each in the middle of a frame and of a checkpoint; the other two
# pairings in the slow tier
PAIRS = [pytest.param(signal.SIGINT, "setup", id="SIGINT-setup"),
         pytest.param(signal.SIGTERM, "setup", id="SIGTERM-setup"),
         pytest.param(signal.SIGINT, "frame", id="SIGINT-frame"),
         pytest.param(signal.SIGTERM, "checkpoint", id="SIGTERM-checkpoint"),
         pytest.param(signal.SIGTERM, "frame", id="SIGTERM-frame", marks=pytest.mark.slow),
         pytest.param(signal.SIGINT, "checkpoint", id="SIGINT-checkpoint", marks=pytest.mark.slow)]


@pytest.mark.parametrize("signum, moment", PAIRS)
def test_signal_checkpoints_and_says_how_to_resume(signum, moment, tmp_path, tiny_reference):
    case_path, reference_dir = tiny_reference
    run_dir = tmp_path / "run"
    rule, inside = MOMENTS[moment]
    process = faultkit.popen(faultkit.start_command(case_path, run_dir), fault=rule)
    deadline = time.monotonic() + 120
    while not inside(run_dir):
        assert process.poll() is None, f"the run ended before the {moment} window: {process.stderr.read()}"
        assert time.monotonic() < deadline, f"the {moment} window never opened"
        time.sleep(0.02)
    process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    name = signal.Signals(signum).name
    assert process.returncode == 130, f"exit {process.returncode}: {err}"
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"lsdem: {name} at step "), last
    assert f"Resume with: lsdem run --resume {run_dir}" in last, last
    step = int(last.split(" at step ")[1].split()[0])
    found = list_checkpoints(run_dir)
    assert found and found[-1][0] == step, (found, step)
    clock = load_checkpoint(found[-1][1])[0]
    assert clock.step == step
    # the frame (or checkpoint) being written when the signal came was finished, not cut short
    assert _frames(run_dir) == clock.frames
    done = faultkit.run_lsdem(*faultkit.resume_command(run_dir)[3:])
    assert done.returncode == 0, done.stderr
    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)
