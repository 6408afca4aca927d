"""Fault injection for the fault tests: inert unless the environment variable LSDEM_FAULT is set.

The writers call :func:`point` at named moments (inside a frame write, between
a checkpoint's temporary file and its rename, ...). With ``LSDEM_FAULT``
unset this is one dictionary lookup and nothing else. Set, it holds
comma-separated rules ``NAME[@N]=ACTION``:

    NAME    a point name (see POINTS), or a prefix ending in "*" (``trajectory.*``)
    N       act on the N-th time the process reaches a matching point (default 1)
    ACTION  kill        SIGKILL this process there (no cleanup, no flush)
            exit        os._exit(EXIT_STATUS) there (the same, without the signal)
            sleep:S     sleep S seconds there (a window for an outside kill or signal)
            enospc      raise OSError(ENOSPC) there, as a full disk would
            eio         raise OSError(EIO) there

e.g. ``LSDEM_FAULT="checkpoint.tmp@2=kill"`` kills the run between writing its
second checkpoint and renaming it into place. Counts are per process (a
resumed run counts afresh).
"""

import errno
import os
import signal
import time

ENV = "LSDEM_FAULT"
EXIT_STATUS = 86
POINTS = (
    "run.start",             # case.toml and templates written, trajectory not yet created
    "run.frame",             # a frame is in trajectory.h5, not yet in ParaView or thermo.csv
    "trajectory.frame",      # inside a frame: positions written, the other datasets not
    "trajectory.flushed",    # a frame written and flushed, the 'complete' counter not raised
    "trajectory.committed",  # the counter raised and flushed
    "trajectory.truncate",   # resuming: the counter lowered, the datasets not yet cut
    "thermo.row",            # half of a thermo.csv row written
    "paraview.frame",        # a VTP frame in its temporary file, not renamed
    "paraview.pvd",          # the VTP frame in place, the PVD not yet rewritten
    "checkpoint.write",      # a checkpoint's temporary file created, nothing in it yet
    "checkpoint.tmp",        # the temporary file complete and fsynced, not renamed
    "checkpoint.renamed",    # renamed into place, older checkpoints not yet pruned
)

_rules_for = {}  # LSDEM_FAULT text -> parsed rules
_hits = {}       # rule index -> matching points reached


def _parse(text):
    rules = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise ValueError(f"{ENV}: {item!r} is not NAME[@N]=ACTION")
        where, action = item.split("=", 1)
        name, _, count = where.partition("@")
        count = int(count) if count else 1
        kind, _, argument = action.partition(":")
        if kind not in ("kill", "exit", "sleep", "enospc", "eio"):
            raise ValueError(f"{ENV}: unknown action {action!r}")
        rules.append((name.strip(), count, kind, float(argument) if kind == "sleep" else None))
    return rules


def active():
    """True when LSDEM_FAULT is set (writers may then split a write to expose a point)."""
    return bool(os.environ.get(ENV))


def point(name, path=None):
    """A named moment in a writer; does what a matching LSDEM_FAULT rule says, else nothing."""
    text = os.environ.get(ENV)
    if not text:
        return
    rules = _rules_for.get(text)
    if rules is None:
        rules = _rules_for[text] = _parse(text)
    for index, (pattern, count, kind, argument) in enumerate(rules):
        if not (pattern == name or (pattern.endswith("*") and name.startswith(pattern[:-1]))):
            continue
        key = (text, index)
        _hits[key] = _hits.get(key, 0) + 1
        if _hits[key] != count:
            continue
        if kind == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
            time.sleep(60)  # the signal is delivered at once; never go on writing
        elif kind == "exit":
            os._exit(EXIT_STATUS)
        elif kind == "sleep":
            time.sleep(argument)
        elif kind == "enospc":
            raise OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)} (injected by {ENV} at {name})",
                          None if path is None else str(path))
        else:
            raise OSError(errno.EIO, f"{os.strerror(errno.EIO)} (injected by {ENV} at {name})",
                          None if path is None else str(path))
