"""Strict readers of the engines' text dumps: a bad file is reported with its file and line.

LAMMPS/LIGGGHTS dumps (``dump custom`` and ``dump local``) are a sequence of frames::

    ITEM: TIMESTEP
    <step>
    ITEM: NUMBER OF ATOMS          (or ENTRIES for a local dump)
    <n>
    ITEM: BOX BOUNDS ff ff ff
    <lo> <hi>   (three lines)
    ITEM: ATOMS <columns>          (or ENTRIES <columns>)
    <n rows of len(columns) numbers>

The YADE frame file written by our YADE script (reference/yade/deck.py) is::

    # lsdem-reference yade frames 1
    FRAME <step> <time> <n particles> <n contacts>
    P <id> <13 numbers: x y z qw qx qy qz vx vy vz wx wy wz>      (n particles rows)
    C <i> <j> <4 numbers: fn nx ny nz>                           (n contacts rows)
    END <step>

Either reader checks every header, the column names, the row counts and that every
number is finite, and raises :class:`DumpError` (a ReferenceError) naming
``file:line`` for the first thing wrong: a file cut mid-frame, a corrupt number, a
wrong column header, a foreign file.
"""

import math
from pathlib import Path

import numpy as np

from .errors import ReferenceError


class DumpError(ReferenceError):
    """A dump that is truncated, corrupt or not what the deck asked for."""

    def __init__(self, path, line, message):
        self.path, self.line = str(path), line
        super().__init__(f"{path}:{line}: {message}" if line else f"{path}: {message}")


class _Lines:
    """Numbered lines of a text file (1-based ``number`` of the line last read)."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self.handle = open(self.path, "r", errors="strict")
        except OSError as error:
            raise DumpError(path, 0, f"cannot open ({error.strerror or error})") from None
        self.number = 0

    def next(self):
        """The next line without its newline, or None at the end of the file."""
        try:
            line = self.handle.readline()
        except UnicodeDecodeError:
            raise DumpError(self.path, self.number + 1, "not a text dump (undecodable bytes)") from None
        if not line:
            return None
        self.number += 1
        return line.rstrip("\n")

    def filled(self):
        """The lines that are not blank, one at a time, to the end of the file (frames are
        separated by any number of blank lines; ``number`` is that of the line yielded). The
        reader may take more lines with :meth:`next` between two."""
        while True:
            line = self.next()
            if line is None:
                return
            if line.strip():
                yield line

    def close(self):
        self.handle.close()


def _numbers(lines, first_line, rows, width, what):
    """Parse ``rows`` lines of ``width`` numbers; the error names the first bad line."""
    text = "\n".join(rows)
    try:
        data = np.array(text.split(), dtype=np.float64)
    except ValueError:
        data = None
    if data is not None and data.size == len(rows) * width and np.all(np.isfinite(data)):
        return data.reshape(len(rows), width)
    for k, row in enumerate(rows):
        fields = row.split()
        if len(fields) != width:
            raise DumpError(lines.path, first_line + k, f"{what} row has {len(fields)} values, expected {width}")
        for field in fields:
            try:
                value = float(field)
            except ValueError:
                raise DumpError(lines.path, first_line + k, f"{what} row holds {field!r}, not a number") from None
            if not math.isfinite(value):
                raise DumpError(lines.path, first_line + k, f"{what} row holds the non-finite value {field!r}")
    raise DumpError(lines.path, first_line, f"cannot read the {what} rows")  # pragma: no cover (values was odd)


def read_lammps(path, columns, kind="ATOMS"):
    """Frames of a LAMMPS/LIGGGHTS dump: yields (timestep, rows (n, len(columns)) float64, line).

    kind : "ATOMS" (``dump custom``) or "ENTRIES" (``dump local``).
    columns : the expected column names, in order (the header must match exactly).
    """
    lines = _Lines(path)
    count_item = "ITEM: NUMBER OF ATOMS" if kind == "ATOMS" else "ITEM: NUMBER OF ENTRIES"
    columns = tuple(columns)
    try:
        previous = None
        for line in lines.filled():
            start = lines.number
            if line.strip() != "ITEM: TIMESTEP":
                what = "a LAMMPS dump frame" if previous is None else "the next frame"
                raise DumpError(path, start, f"expected 'ITEM: TIMESTEP' starting {what}, found {line.strip()[:60]!r}")
            step = _integer(lines, path, "timestep", start)
            if previous is not None and step < previous:
                raise DumpError(path, lines.number, f"timestep {step} after {previous}: frames out of order")
            _expect(lines, path, count_item, step, start)
            n = _integer(lines, path, "row count", start, step)
            if n < 0:
                raise DumpError(path, lines.number, f"negative row count {n}")
            _expect(lines, path, "ITEM: BOX BOUNDS", step, start, prefix=True)
            for _ in range(3):
                row = lines.next()
                if row is None:
                    raise _truncated(path, lines.number, step, start, "in the box bounds")
                fields = row.split()
                if len(fields) < 2:
                    raise DumpError(path, lines.number, f"box bounds line has {len(fields)} values, expected 2")
            header = lines.next()
            if header is None:
                raise _truncated(path, lines.number, step, start, "before the column header")
            fields = header.split()
            want = ("ITEM:", kind) + columns
            if tuple(fields) != want:
                got = " ".join(fields[2:]) if fields[:2] == ["ITEM:", kind] else header.strip()[:80]
                raise DumpError(path, lines.number, f"wrong column header: got {got!r}, expected "
                                f"{' '.join(columns)!r} (ITEM: {kind} ...); a dump of another deck?")
            rows = []
            first = lines.number + 1
            for k in range(n):
                row = lines.next()
                if row is None or row.startswith("ITEM:"):
                    raise _truncated(path, lines.number if row is None else lines.number, step, start,
                                     f"after {k} of {n} rows")
                rows.append(row)
            data = _numbers(lines, first, rows, len(columns), "dump") if n else np.zeros((0, len(columns)))
            previous = step
            yield step, data, start
    finally:
        lines.close()


def _truncated(path, line, step, start, where):
    return DumpError(path, line, f"truncated: the frame of timestep {step} (from line {start}) ends {where}")


def _integer(lines, path, what, start, step=None):
    line = lines.next()
    if line is None:
        raise DumpError(path, lines.number, f"truncated: the file ends before the {what} of the frame at line {start}")
    try:
        return int(line.strip())
    except ValueError:
        raise DumpError(path, lines.number, f"{what} {line.strip()[:40]!r} is not an integer") from None


def _expect(lines, path, text, step, start, prefix=False):
    line = lines.next()
    if line is None:
        raise _truncated(path, lines.number, step, start, f"before {text!r}")
    ok = line.startswith(text) if prefix else line.strip() == text
    if not ok:
        raise DumpError(path, lines.number, f"expected {text!r}, found {line.strip()[:60]!r}")


YADE_MAGIC = "# lsdem-reference yade frames 1"
YADE_PARTICLE_WIDTH = 13
YADE_CONTACT_WIDTH = 4


def read_yade(path):
    """Frames of a YADE frame file: yields (step, time, particles (n, 14), contacts (m, 6), line);
    particle rows are id + 13 numbers, contact rows i, j + 4 numbers."""
    lines = _Lines(path)
    try:
        first = lines.next()
        if first is None:
            raise DumpError(path, 1, "empty: no frames (did the run start?)")
        if first.strip() != YADE_MAGIC:
            raise DumpError(path, 1, f"not a YADE frame file of this harness (first line {first.strip()[:60]!r}, "
                            f"expected {YADE_MAGIC!r})")
        previous = None
        for line in lines.filled():
            start = lines.number
            fields = line.split()
            if fields[:1] != ["FRAME"] or len(fields) != 5:
                raise DumpError(path, start, f"expected 'FRAME step time particles contacts', found {line.strip()[:60]!r}")
            try:
                step, t, n, m = int(fields[1]), float(fields[2]), int(fields[3]), int(fields[4])
            except ValueError:
                raise DumpError(path, start, f"bad FRAME header {line.strip()[:60]!r}") from None
            if previous is not None and step < previous:
                raise DumpError(path, start, f"step {step} after {previous}: frames out of order")
            particles = _tagged(lines, path, "P", n, YADE_PARTICLE_WIDTH, step, start)
            contacts = _tagged(lines, path, "C", m, YADE_CONTACT_WIDTH + 1, step, start)
            end = lines.next()
            if end is None:
                raise _truncated(path, lines.number, step, start, "before its END line")
            if end.split() != ["END", str(step)]:
                raise DumpError(path, lines.number, f"expected 'END {step}', found {end.strip()[:60]!r}")
            previous = step
            yield step, t, particles, contacts, start
    finally:
        lines.close()


def _tagged(lines, path, tag, count, width, step, start):
    rows = []
    first = lines.number + 1
    for k in range(count):
        row = lines.next()
        if row is None:
            raise _truncated(path, lines.number, step, start, f"after {k} of {count} {tag} rows")
        if not row.startswith(tag + " "):
            raise DumpError(path, lines.number, f"expected a {tag} row ({k + 1} of {count}), found {row.strip()[:60]!r}")
        rows.append(row[2:])
    if not rows:
        return np.zeros((0, width + 1))
    return _numbers(lines, first, rows, width + 1, f"{tag}")
