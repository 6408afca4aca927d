"""RUN/thermo.csv: one row of run-wide scalars per thermo output.

Columns (SI units): step, time (s), kinetic_translational (J),
kinetic_rotational (J), contacts (particle-particle and wall, all),
wall_contacts, max_overlap_ratio (largest overlap / volume-equivalent radius),
steps_per_second (wall-clock throughput since the previous row).

Rows are written whole and flushed one by one, so a killed run loses at
most the row being written; a partial last line is dropped on reopening.
Floats are written with ``repr`` (shortest exact round trip).
"""

import math
import os
from pathlib import Path

from shtools import atomic

from . import faults

COLUMNS = ("step", "time", "kinetic_translational", "kinetic_rotational", "contacts", "wall_contacts",
           "max_overlap_ratio", "steps_per_second")
INTEGER_COLUMNS = frozenset({"step", "contacts", "wall_contacts"})


def _format(key, value):
    if key in INTEGER_COLUMNS:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f"thermo column {key!r} takes an integer, got {value!r}")
        return str(int(value))
    value = float(value)
    return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))


class ThermoWriter:
    """Append rows to ``path``; an existing file with the same header is continued.

    columns : the column names (default :data:`COLUMNS`); the first must be "step".
    """

    def __init__(self, path, columns=COLUMNS):
        self.path = Path(path)
        self.columns = tuple(columns)
        if not self.columns or self.columns[0] != "step":
            raise ValueError("the first thermo column must be 'step'")
        self.header = ",".join(self.columns)
        self._handle = None
        lines = self._read_lines()
        if lines is not None and lines and lines[0] != self.header:
            raise ValueError(f"{self.path}: existing header {lines[0]!r} differs from {self.header!r}")
        if lines is None or not lines:
            atomic.write_text(self.path, self.header + "\n")
        elif not self._complete:
            atomic.write_text(self.path, "".join(line + "\n" for line in lines))
        self._open()

    def _read_lines(self):
        """Whole lines of the file (a partial last line, without newline, left out); None if absent."""
        self._complete = True
        if not self.path.exists():
            return None
        text = self.path.read_text()
        lines = text.split("\n")
        tail = lines.pop()  # "" when the text ends with a newline
        if tail:
            self._complete = False
        return lines

    def _open(self):
        self._handle = open(self.path, "a", buffering=1)  # line-buffered

    def write(self, row=None, **values):
        """Append one row, given as a dict and/or keywords over exactly the columns."""
        row = dict(row or {}, **values)
        missing = [c for c in self.columns if c not in row]
        extra = [c for c in row if c not in self.columns]
        if missing or extra:
            raise ValueError(f"thermo row: missing {missing}, unknown {extra}")
        line = ",".join(_format(c, row[c]) for c in self.columns) + "\n"
        if faults.active():  # expose a half-written row to the fault tests
            half = len(line) // 2
            self._handle.write(line[:half])
            self._handle.flush()
            faults.point("thermo.row", self.path)
            line = line[half:]
        self._handle.write(line)
        self._handle.flush()

    append = write

    def truncate(self, after_step):
        """Drop every row with step > after_step (for a run resumed from that step)."""
        self._handle.close()
        lines = self._read_lines() or [self.header]
        kept = [lines[0]]
        for line in lines[1:]:
            try:
                step = int(line.split(",", 1)[0])
            except ValueError:
                continue
            if step <= after_step:
                kept.append(line)
        atomic.write_text(self.path, "".join(line + "\n" for line in kept))
        self._open()

    def sync(self):
        """Flush and fsync the rows written so far."""
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self):
        if self._handle is not None and not self._handle.closed:
            self._handle.flush()
            os.fsync(self._handle.fileno())
            self._handle.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
