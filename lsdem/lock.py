"""RUN/run.lock: at most one `lsdem run` writes a run folder at a time.

A run holds an exclusive ``flock`` on the empty file ``RUN/run.lock`` from
the moment it creates or resumes the folder until it closes; the operating
system drops the lock when the process dies, a SIGKILL included, so a lock is
never left stale. Taking the lock writes nothing (a run that then refuses to
resume leaves the folder as it was), and the file stays in the folder
(deleting a lock file races with the next process that opens it). The holder
is found, where Linux lists it, in /proc/locks.

Where ``fcntl`` is missing (Windows) the lock is a no-op. On a network file
system flock works where the server supports it (NFSv4; Linux maps it to a
POSIX lock).
"""

import os
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX
    fcntl = None

NAME = "run.lock"


class RunLock:
    """The lock of one run folder: ``acquire``, then ``release`` (or let the process end)."""

    def __init__(self, run_dir):
        self.path = Path(run_dir) / NAME
        self._handle = None

    def acquire(self, wait=0.0, poll=0.1):
        """Take the lock, waiting up to ``wait`` s for its holder to end; True when taken.

        The folder must exist; the (empty) lock file is created if it is missing.
        """
        if self._handle is not None:
            return True
        if fcntl is None:
            self._handle = False  # held, in the only sense available
            return True
        handle = open(self.path, "a")
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    handle.close()
                    return False
                time.sleep(poll)
            except OSError:
                handle.close()
                raise
        self._handle = handle
        return True

    def holder(self):
        """"pid N" of the process holding the lock where /proc/locks says (Linux, this machine), else ""."""
        try:
            info = os.stat(self.path)
            device = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
            with open("/proc/locks") as table:
                for line in table:  # "1: FLOCK  ADVISORY  WRITE 1670 fe:00:2155098 0 EOF"
                    fields = line.split()
                    if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == device:
                        return f"pid {fields[4]}"
        except (OSError, ValueError):
            pass
        return ""

    def release(self):
        handle, self._handle = self._handle, None
        if handle:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
            finally:
                handle.close()
