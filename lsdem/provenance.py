"""RUN/provenance.json: what ran, where, with which versions, and how long each phase took.

::

    record = provenance.collect(sys.argv, threads=8)
    with provenance.phase(record, "fill"):
        ...
    provenance.finish(record)
    provenance.write(run_dir, record)

Keys: format ("lsdem-provenance"), version, versions {python, numpy, numba,
h5py, hdf5, lsdem}, command_line (list of str), threads, host, platform, pid,
cpu_count, environment (the threading variables that are set), source
{commit, dirty} of the lsdem checkout when it is a git worktree (else null),
start_time and end_time (ISO 8601, UTC), wall_seconds, phases {name:
seconds}, status; then whatever ``extra`` adds.
"""

import json
import os
import platform
import shlex
import socket
import subprocess
import time
from contextlib import contextmanager
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

FORMAT = "lsdem-provenance"
VERSION = 1
FILE_NAME = "provenance.json"
_ENVIRONMENT = ("NUMBA_NUM_THREADS", "NUMBA_THREADING_LAYER", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                "OPENBLAS_NUM_THREADS", "NUMBA_DISABLE_JIT", "NUMBA_BOUNDSCHECK")


def _now():
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


def _version(distribution):
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def versions():
    """Versions of Python and the packages a run depends on (without importing numba)."""
    import h5py
    import numpy

    from . import __version__

    return {"python": platform.python_version(), "numpy": numpy.__version__, "numba": _version("numba"),
            "h5py": h5py.version.version, "hdf5": h5py.version.hdf5_version, "lsdem": __version__}


def source_revision():
    """{commit, dirty} of the git worktree holding this package, or None."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5)
        if commit.returncode != 0:
            return None
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip()) if status.returncode == 0 else None}


def collect(command_line, threads, extra=None):
    """A provenance record for a run starting now.

    command_line : the argument list (``sys.argv``) or a shell string.
    threads : the number of worker threads the run uses.
    extra : more keys to add (they may not replace the standard ones).
    """
    if isinstance(command_line, str):
        command_line = shlex.split(command_line)
    record = {
        "format": FORMAT,
        "version": VERSION,
        "versions": versions(),
        "command_line": [str(a) for a in command_line],
        "threads": int(threads),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "pid": os.getpid(),
        "cpu_count": os.cpu_count(),
        "environment": {k: os.environ[k] for k in _ENVIRONMENT if k in os.environ},
        "source": source_revision(),
        "start_time": _now(),
        "end_time": None,
        "wall_seconds": None,
        "phases": {},
        "status": "running",
    }
    clash = sorted(set(extra or {}) & set(record))
    if clash:
        raise ValueError(f"provenance extra may not replace the standard key(s) {', '.join(clash)}")
    record.update(extra or {})
    return record


@contextmanager
def phase(record, name):
    """Add the wall time of the ``with`` block to ``record["phases"][name]`` (seconds, cumulative)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        phases = record.setdefault("phases", {})
        phases[name] = phases.get(name, 0.0) + (time.perf_counter() - start)


def finish(record, status="completed"):
    """Stamp the end time, total wall seconds and final status onto ``record``; returns it."""
    record["end_time"] = _now()
    start = datetime.fromisoformat(record["start_time"])
    record["wall_seconds"] = (datetime.fromisoformat(record["end_time"]) - start).total_seconds()
    record["status"] = status
    return record


def _default(value):
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if np is not None and isinstance(value, np.generic):
        return value.item()
    if np is not None and isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write(run_dir, record):
    """Write ``record`` to RUN/provenance.json atomically; returns the path."""
    from shtools import atomic

    path = Path(run_dir) / FILE_NAME
    atomic.write_json(path, record, indent=2, default=_default)
    return path


def read(run_dir):
    path = Path(run_dir) / FILE_NAME
    return json.loads(path.read_text())
