"""Restitution and contact duration of a one- or two-body impact read from a run folder.

Works on any run folder (lsdem's or a parsed engine run), so every engine is
measured by the same code:

* restitution e = -(v_rel,after . u) / (v_rel,before . u), u the unit relative velocity
  of the first frame (two bodies: v_1 - v_0; one body: its velocity against a wall);
* duration t_c = (number of frames holding a contact) x (frame interval): with a frame
  every step this is the time some contact exists, as in tests/lsdem/test_impact.py.
"""

from pathlib import Path

import numpy as np

from .errors import ReferenceError


def measure_impact(run_dir):
    """dict e, duration (s), frames, contact_frames, frame_interval (s) of the run's impact."""
    from lsdem.write.trajectory import read_trajectory

    path = Path(run_dir) / "trajectory.h5"
    data = read_trajectory(path)
    v = data["frames/velocity"]
    t = data["frames/time"]
    n = v.shape[1]
    if n == 2:
        rel = v[:, 1] - v[:, 0]
    elif n == 1:
        rel = v[:, 0]
    else:
        raise ReferenceError(f"{path}: an impact needs one or two particles, the run has {n}")
    if len(t) < 3:
        raise ReferenceError(f"{path}: too few frames ({len(t)}) for an impact")
    u = rel[0] / np.linalg.norm(rel[0])
    before, after = float(rel[0] @ u), float(rel[-1] @ u)
    counts = np.diff(data["contacts/frame_offset"])
    touching = counts > 0
    if not touching.any():
        raise ReferenceError(f"{path}: no frame holds a contact: the bodies never met")
    if touching[-1]:
        raise ReferenceError(f"{path}: the bodies are still in contact at the last frame: run longer")
    interval = float(np.median(np.diff(t)))
    return {"e": -after / before, "duration": int(touching.sum()) * interval, "frames": int(len(t)),
            "contact_frames": int(touching.sum()), "frame_interval": interval}
