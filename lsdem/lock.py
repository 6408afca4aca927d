"""RUN/run.lock: at most one `lsdem run` writes a run folder at a time.

A run holds an exclusive ``flock`` on ``RUN/run.lock`` from the moment it
creates or resumes the folder until it closes; the operating system drops the
lock when the process dies, a SIGKILL included, so a lock is never left
stale. The file holds the holder's "pid host" (for the message of the one
refused), and it stays in the folder (deleting a lock file races with the
next process that opens it).

Where ``fcntl`` is missing (Windows) the lock is a no-op. On a network file
system flock works where the server supports it (NFSv4; Linux maps it to a
POSIX lock).
"""

import os
import socket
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

    @property
    def held(self):
        return self._handle is not None

    def acquire(self, wait=0.0, poll=0.1):
        """Take the lock, waiting up to ``wait`` s for its holder to end; True when taken.

        The folder must exist; the lock file is created if it is missing.
        """
        if self._handle is not None:
            return True
        if fcntl is None:
            self._handle = False  # held, in the only sense available
            return True
        handle = open(self.path, "a+")  # never truncated before the lock is held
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
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()} {socket.gethostname()}\n")
        handle.flush()
        self._handle = handle
        return True

    def holder(self):
        """"pid N on HOST" of the process the lock file names (best effort; "" when unknown)."""
        try:
            fields = self.path.read_text().split()
        except OSError:
            return ""
        return f"pid {fields[0]} on {fields[1]}" if len(fields) == 2 else ""

    def release(self):
        handle, self._handle = self._handle, None
        if handle:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
            finally:
                handle.close()
