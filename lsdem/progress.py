"""One live status line for long commands (``lsdem study``, ``lsdem reference run``, the fill of a bed).

On a terminal the line is drawn by rich and redrawn in place (at most every
``refresh`` seconds); permanent lines printed through :meth:`LiveLine.print`
appear above it. When the stream is not a terminal (a log file, a pipe, CI)
:meth:`LiveLine.update` writes the line as a plain line, at most once every
``interval`` seconds and only when its text changed, so that a log holds a
readable trace rather than a line a second.
"""

import math
import sys
import time


def seconds_text(value):
    """A wall-clock duration (s) for a person: "42 s", "12 min", "3.4 h"; "?" when not finite."""
    if not math.isfinite(value):
        return "?"
    if value < 120:
        return f"{value:.0f} s"
    if value < 7200:
        return f"{value / 60:.0f} min"
    return f"{value / 3600:.1f} h"


class LiveLine:
    """A status line on ``stream`` (default sys.stderr); use as a context manager or call close().

    interval : seconds (wall clock) between two plain lines when the stream is not a terminal.
    tty : draw a live line (True) or plain lines (False); default: whether ``stream`` is a terminal.
    write : how a plain line is written (a function of the text; default: print to ``stream``, flushed).
    clock : the wall clock the rate limits read (seconds; tests pass their own).
    refresh : seconds between two redraws of the live line on a terminal.
    """

    def __init__(self, stream=None, interval=30.0, tty=None, write=None, clock=time.monotonic, refresh=0.25):
        self.stream = sys.stderr if stream is None else stream
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.interval = float(interval)
        self.refresh = float(refresh)
        self.clock = clock
        self._write = write if write is not None else self._print_plain
        self._live = self._console = None
        self._written = None  # the text of the last plain line
        # the first plain line comes one interval in: a command that ends sooner prints none
        self._shown_at = None if tty else clock()
        if tty:
            from rich.console import Console

            self._console = Console(file=self.stream, force_terminal=True, highlight=False, markup=False,
                                    emoji=False)

    def _print_plain(self, text):
        print(text, file=self.stream, flush=True)

    def due(self):
        """Whether an update now would be shown (callers may skip building the text when it would not)."""
        if self._shown_at is None:
            return True
        wait = self.refresh if self.tty else self.interval
        return self.clock() - self._shown_at >= wait

    def update(self, text, force=False):
        """Set the line to ``text``; shown now when due (or ``force``), else at a later update."""
        if not (force or self.due()):
            return
        if self._console is not None:
            from rich.text import Text

            line = Text(text, no_wrap=True, overflow="ellipsis")
            if self._live is None:
                from rich.live import Live

                # only this object draws: the caller's own prints (numba, Dask's logging) are left alone
                self._live = Live(line, console=self._console, auto_refresh=False, transient=True,
                                  redirect_stdout=False, redirect_stderr=False)
                self._live.start(refresh=True)
            else:
                self._live.update(line, refresh=True)
            self._shown_at = self.clock()
        elif text != self._written:
            self._write(text)
            self._written = text
            self._shown_at = self.clock()

    def print(self, text):
        """A permanent line (above the live line on a terminal)."""
        if self._console is not None:
            self._console.print(text, soft_wrap=True)
        else:
            self._write(text)

    def close(self, text=None):
        """Remove the live line; ``text``, if given, is printed as a permanent last line."""
        if self._live is not None:
            self._live.stop()
            self._live = None
        if text is not None:
            if self._console is not None:
                self._console.print(text, soft_wrap=True)
            else:
                self._write(text)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
