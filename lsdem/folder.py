"""The run folder on disk: can it be written, is it new, does its disk have room, what a killed run left.

``Run.start`` checks all of this before anything is written, so a case that
cannot run leaves no run folder behind; ``Run.resume`` checks that the folder
can be written and removes the temporary files of a killed run (their targets
were never replaced).
"""

import os
import re
import tempfile
from pathlib import Path

import numpy as np

from .setup import RunError
from .write import checkpoint as checkpoints


def existing_ancestor(path):
    """The nearest folder of ``path`` (itself or an ancestor) that exists."""
    probe = Path(os.path.abspath(path))
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def check_writable(folder, what="the folder"):
    """RunError unless a file can be created in ``folder`` (a real probe: root ignores permission bits,
    not read-only mounts)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".lsdem-probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as error:
        raise RunError(f"{folder}: cannot write in {what} ({error.strerror or error})") from None


def check_new_run_folder(run_dir):
    """RunError, before anything is written, unless ``run_dir`` can become a new run folder."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunError(f"--out {run_dir} exists and is not a folder")
    if run_dir.is_dir() and ((run_dir / "trajectory.h5").exists() or (run_dir / "checkpoints").exists()):
        raise RunError(f"{run_dir} already holds a run; resume it with `lsdem run --resume {run_dir}` "
                       "or choose another --out")
    probe = existing_ancestor(run_dir)
    if not probe.is_dir():
        raise RunError(f"--out {run_dir}: {probe} is a file, not a folder")
    check_writable(probe, "the folder" if probe == Path(os.path.abspath(run_dir)) else f"{probe}, where --out {run_dir} would be made")


_TEMPORARY = (re.compile(r"^\.(case\.toml|thermo\.csv|trajectory\.pvd|trajectory\.h5|provenance\.json)\..+\.tmp$"),
              re.compile(r"^\.template_\d+\.h5\.tmp$"), re.compile(r"^\.lsdem-probe-"))


def remove_temporaries(run_dir):
    """Temporary files a killed run left behind (their targets were never replaced)."""
    run_dir = Path(run_dir)
    for item in run_dir.iterdir():
        if item.is_file() and any(p.match(item.name) for p in _TEMPORARY):
            item.unlink(missing_ok=True)
    folder = checkpoints.checkpoint_dir(run_dir)
    if folder.is_dir():
        for item in folder.iterdir():
            if item.name.startswith(".step_") and item.name.endswith(".tmp"):
                item.unlink(missing_ok=True)


def check_space(run_dir, templates, state, sim, schedule, checkpoints_kept):
    """RunError when the disk of ``run_dir`` cannot hold the start of the run; a warning (one line)
    when it cannot hold it all; None when it can (or its free space cannot be read)."""
    probe = existing_ancestor(run_dir)
    try:
        stats = os.statvfs(probe)
    except OSError:
        return None
    free = stats.f_bavail * stats.f_frsize
    n = len(state.position)
    template_bytes = sum(_template_bytes(t) for t in templates)
    state_bytes = sum(np.asarray(getattr(state, k)).nbytes for k in state.__dataclass_fields__)
    checkpoint = state_bytes + sum(np.asarray(v).nbytes for v in sim.contact_arrays().values())
    frame = n * 13 * 8 + 4 * 8 * 8 * n  # trajectory arrays plus a few contacts a particle
    picture = n * 162 * 12 + n * 320 * 4 * 8  # a VTP frame, uncompressed
    start = template_bytes + 2 * checkpoint + 2 * (frame + picture)
    s = schedule
    frames = (s.settle_steps + s.rotation_steps) // s.frame_every + 2
    whole = template_bytes + (checkpoints_kept + 1) * checkpoint + frames * (frame + picture)
    if free < start:
        raise RunError(f"--out {run_dir}: {_megabytes(free)} free on its disk, and the run needs about "
                       f"{_megabytes(start)} to start (about {_megabytes(whole)} in all); free some space "
                       "or choose another --out")
    if free < whole:
        return (f"warning: {_megabytes(free)} free on the disk of {run_dir}, and the run may write about "
                f"{_megabytes(whole)}; it stops with its last checkpoint kept if the disk fills")
    return None


def _template_bytes(template):
    arrays = (template.vertices, template.faces, template.nodes, template.node_areas, template.node_normals,
              template.grid.values)
    return sum(a.nbytes for a in arrays) + 4096


def _megabytes(n):
    return f"{n / 1e6:.3g} MB"
