"""Long-run stability: a million steps of a small turning drum (issue 6, point 9; slow).

A subprocess runs 30 spheres for 10^6 time steps while this test samples its
memory (VmHWM and VmRSS of /proc/PID/status) twice a second. Checks:

* the run completes: the health checks (non-finite values, escapes, overlaps,
  and the energy balance between every two checks: no rise beyond what the
  drum can supply) passed at every advance call;
* energy: once the bed turns steadily, its mechanical energy (kinetic +
  gravitational, from the frames) shows no drift: a straight-line fit over the
  second half of the rotation changes by less than the frame-to-frame spread
  over that span, and the kinetic energy stays within the range seen early on;
* memory: the high-water mark stops growing after warm-up (the first tenth of
  the run): it grows by less than 2% (or 4 MiB) over the remaining nine tenths.
"""

import subprocess
import time

import numpy as np
import pandas as pd
import pytest

import faultkit
from lsdem.write.trajectory import read_trajectory

STEPS = 10 ** 6


def memory(pid):
    """(VmHWM, VmRSS) in kB of a live process, or None once it is gone."""
    try:
        text = open(f"/proc/{pid}/status").read()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    try:
        return int(fields["VmHWM"].split()[0]), int(fields["VmRSS"].split()[0])
    except (KeyError, ValueError):
        return None


@pytest.mark.slow
def test_a_million_steps_stay_stable(tmp_path):
    from lsdem.case import load_case
    from lsdem.run import build_templates, time_step

    probe = faultkit.write_case(tmp_path, name="probe.toml", count=30)
    case = load_case(probe)
    dt = time_step(case, build_templates(case)[0])[0]
    settle = 0.3
    duration = (STEPS - round(settle / dt)) * dt
    case_path = faultkit.write_case(tmp_path, count=30, settle=settle, duration=duration, frame=0.02,
                                    checkpoint=1.0)
    run_dir = tmp_path / "run"
    began = time.monotonic()
    process = subprocess.Popen(faultkit.start_command(case_path, run_dir), env=faultkit.lsdem_env(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=faultkit.REPO)
    samples = []  # (seconds since start, VmHWM kB, VmRSS kB)
    while process.poll() is None:
        found = memory(process.pid)
        if found:
            samples.append((time.monotonic() - began, *found))
        time.sleep(0.5)
    err = process.stderr.read()
    wall = time.monotonic() - began
    assert process.returncode == 0, err

    thermo = pd.read_csv(run_dir / "thermo.csv")
    assert thermo["step"].iloc[-1] >= STEPS
    data = read_trajectory(run_dir / "trajectory.h5", contacts=False)
    start = data["attrs"]["rotation_start_time"]
    times = data["frames/time"]
    mass = data["particles/mass"]
    g = np.asarray(case.time.gravity)
    kinetic = 0.5 * np.sum(mass[None, :] * np.sum(data["frames/velocity"] ** 2, axis=2), axis=1)
    potential = -np.sum(mass[None, :] * (data["frames/position"] @ g), axis=1)
    energy = kinetic + potential  # rotational and elastic parts are small and bounded
    turning = times >= start + 0.5 * (times[-1] - start)
    t, e = times[turning], energy[turning]
    slope, intercept = np.polyfit(t, e, 1)
    drift = abs(slope) * (t[-1] - t[0])
    spread = np.std(e - (slope * t + intercept))
    early = kinetic[(times >= start + 1.0) & (times < start + 3.0)]
    late = kinetic[turning]

    rss = np.array(samples)
    warm = rss[rss[:, 0] >= 0.1 * rss[-1, 0]]
    hwm_growth = warm[-1, 1] - warm[0, 1]
    report = (f"{STEPS} steps of {len(mass)} spheres in {wall:.0f} s; mechanical energy over the second half of "
              f"the rotation: mean {e.mean():.4e} J, drift {drift:.3e} J, spread {spread:.3e} J; kinetic energy "
              f"early {early.min():.3e}..{early.max():.3e} J, late {late.min():.3e}..{late.max():.3e} J; "
              f"VmHWM {warm[0, 1] / 1024:.1f} MiB after warm-up -> {warm[-1, 1] / 1024:.1f} MiB at the end, "
              f"VmRSS {warm[0, 2] / 1024:.1f} -> {warm[-1, 2] / 1024:.1f} MiB ({len(samples)} samples)")
    print(report)
    assert drift < spread, report
    assert late.max() < 2.0 * early.max() and late.mean() < 2.0 * early.mean(), report
    assert hwm_growth < max(4096, 0.02 * warm[0, 1]), report
