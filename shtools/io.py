"""Reading and writing shapes: Garboczi A_nm files and small analytic specs.

A_nm files (Garboczi's format): one coefficient a line, ``n m Re(A_nm) Im(A_nm)``,
m from +n down to -n within each n. They are read by their (n, m) labels, not
by line position; ``#`` starts a comment and blank lines are skipped. Missing
(n, +-m) pairs are zero; A_00 is required. Both A_nm and A_n,-m must be
present together and obey A_n,-m = (-1)^m conj(A_nm).

Analytic specs (TOML or JSON)::

    shape = "ellipsoid"          # or "sphere"
    semi_axes = [2.5, 2.5, 5.0]  # ellipsoid; a sphere takes radius = ... or diameter = ...
    unit = 1e-3                  # metres per spec unit (optional, default 1)
"""

import json
import math
import re
from pathlib import Path

import numpy as np

from .atomic import read_or_raise
from .atomic import write_text as atomic_write_text
from .errors import ShapeError, ShapeFileError
from .shape import Ellipsoid, SHShape, sphere

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

# Reality condition tolerance, relative to |A_00|: Garboczi's files print ten
# decimals, so their +-m pairs agree to the last digit; anything looser than
# this is a different surface, not rounding.
REALITY_RTOL = 1e-7
MAX_DEGREE = 200


def read_anm(path, unit=1.0, name=None):
    """Read a Garboczi A_nm file into an ``SHShape``.

    unit : metres per file unit (e.g. 1e-5 for 0.01 mm voxels).
    Raises ShapeFileError naming the file and line of the first problem.
    """
    path = Path(path)
    if not (unit > 0 and math.isfinite(unit)):
        raise ShapeFileError(path, f"unit must be a positive number of metres per file unit, got {unit}")
    text = read_or_raise(path, lambda message: ShapeFileError(path, message), encoding="locale")
    entries = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) != 4:
            raise ShapeFileError(path, f"expected 4 columns (n m Re Im), found {len(fields)}", number)
        try:
            n, m = int(fields[0]), int(fields[1])
        except ValueError:
            raise ShapeFileError(path, f"n and m must be integers, got {fields[0]!r} {fields[1]!r}", number) from None
        try:
            re, im = float(fields[2]), float(fields[3])
        except ValueError:
            raise ShapeFileError(path, f"bad number in {fields[2]!r} {fields[3]!r}", number) from None
        if not (math.isfinite(re) and math.isfinite(im)):
            raise ShapeFileError(path, f"non-finite coefficient for n={n}, m={m}", number)
        if n < 0:
            raise ShapeFileError(path, f"degree n must be >= 0, got {n}", number)
        if abs(m) > n:
            raise ShapeFileError(path, f"|m| > n for n={n}, m={m}", number)
        if n > MAX_DEGREE:
            raise ShapeFileError(path, f"degree {n} exceeds the supported maximum {MAX_DEGREE}", number)
        if (n, m) in entries:
            raise ShapeFileError(path, f"duplicate coefficient n={n}, m={m} (first on line {entries[(n, m)][1]})", number)
        entries[(n, m)] = (complex(re, im), number)
    if not entries:
        raise ShapeFileError(path, "no coefficients found")
    if (0, 0) not in entries:
        raise ShapeFileError(path, "missing A_00 (the mean-radius term)")
    a00 = entries[(0, 0)][0]
    if a00.real <= 0:
        raise ShapeFileError(path, f"A_00 must be positive, got {a00.real}", entries[(0, 0)][1])
    tolerance = REALITY_RTOL * abs(a00)
    degree = max(n for n, _ in entries)
    coeffs = np.zeros((degree + 1, degree + 1), dtype=complex)
    for (n, m), (value, number) in sorted(entries.items()):
        if m < 0:
            if (n, -m) not in entries:
                raise ShapeFileError(path, f"A_{n},{m} given without A_{n},{-m} (needed for a real surface)", number)
            continue
        if m == 0:
            if abs(value.imag) > tolerance:
                raise ShapeFileError(path, f"A_{n},0 must be real (reality condition), got Im = {value.imag}", number)
            value = complex(value.real, 0.0)
        else:
            if (n, -m) not in entries:
                raise ShapeFileError(path, f"A_{n},{m} given without A_{n},{-m} (needed for a real surface)", number)
            partner, partner_line = entries[(n, -m)]
            expected = (-1) ** m * value.conjugate()
            if abs(partner - expected) > tolerance:
                raise ShapeFileError(
                    path,
                    f"A_{n},{-m} = {partner} breaks the reality condition A_n,-m = (-1)^m conj(A_nm) = {expected}",
                    partner_line,
                )
        coeffs[n, m] = value
    return SHShape(coeffs * unit, name or path.stem)


def format_anm(shape, comment=None):
    """Text of an A_nm file for ``shape`` (full +-m listing, exact round trip)."""
    lines = []
    if comment:
        lines += [f"# {row}" for row in comment.splitlines()]
    coeffs = shape.coeffs
    for n in range(coeffs.shape[0]):
        for m in range(n, -n - 1, -1):
            value = coeffs[n, m] if m >= 0 else (-1) ** m * np.conj(coeffs[n, -m])
            re = float(value.real) + 0.0  # + 0.0 turns -0.0 into 0.0
            im = float(value.imag) + 0.0
            lines.append(f"{n:4d} {m:4d} {re!r:>24} {im!r:>24}")
    return "\n".join(lines) + "\n"


def write_anm(path, shape, comment=None):
    """Write ``shape`` (an SHShape, in metres) as an A_nm file, atomically."""
    if not isinstance(shape, SHShape):
        raise ShapeError("only spherical-harmonic shapes can be written as A_nm files")
    atomic_write_text(path, format_anm(shape, comment))


_SPEC_KEYS = {"shape", "semi_axes", "radius", "diameter", "unit", "name"}
_KIND_KEYS = {"sphere": ("radius", "diameter"), "ellipsoid": ("semi_axes",)}


def read_spec(path):
    """Read an analytic shape spec (TOML or JSON) into a Shape."""
    path = Path(path)
    raw = read_or_raise(path, lambda message: ShapeFileError(path, message))
    try:
        if path.suffix.lower() == ".json":
            spec = json.loads(raw.decode())
        else:
            spec = tomllib.loads(raw.decode())
    except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as error:
        line = getattr(error, "lineno", None)
        message = getattr(error, "msg", None) or str(error)
        if line is None:  # tomllib before Python 3.14 gives the line only in its text
            found = re.search(r"\(at line (\d+)", str(error))
            line = int(found.group(1)) if found else None
        if line is None and "end of document" in message:  # the error is at the last line
            line = raw.rstrip(b"\n").count(b"\n") + 1
        raise ShapeFileError(path, f"not valid {path.suffix.lstrip('.').upper() or 'TOML'}: {message}", line) from None
    if not isinstance(spec, dict):
        raise ShapeFileError(path, "spec must be a table of keys")
    unknown = sorted(set(spec) - _SPEC_KEYS)
    if unknown:
        raise ShapeFileError(path, f"unknown key '{unknown[0]}' (allowed: {', '.join(sorted(_SPEC_KEYS))})")
    kind = spec.get("shape")
    name = spec.get("name", path.stem)
    if not isinstance(name, str):
        raise ShapeFileError(path, f"key 'name' must be a string, got {name!r}")
    for key in sorted(set(spec) - {"shape", "unit", "name"}):
        if kind in _KIND_KEYS and key not in _KIND_KEYS[kind]:
            raise ShapeFileError(path, f"key '{key}' does not apply to shape {kind!r}")
    unit = _positive(path, spec, "unit", default=1.0)
    if kind == "sphere":
        if "radius" in spec and "diameter" in spec:
            raise ShapeFileError(path, "give either 'radius' or 'diameter', not both")
        if "diameter" in spec:
            return sphere(0.5 * _positive(path, spec, "diameter") * unit, name)
        return sphere(_positive(path, spec, "radius") * unit, name)
    if kind == "ellipsoid":
        axes = spec.get("semi_axes")
        if not (isinstance(axes, list) and len(axes) == 3):
            raise ShapeFileError(path, "key 'semi_axes' must be a list of three positive lengths")
        values = [_positive(path, {"semi_axes": v}, "semi_axes") for v in axes]
        return Ellipsoid(*(v * unit for v in values), name=name)
    if kind is None:
        raise ShapeFileError(path, "missing key 'shape' (\"sphere\" or \"ellipsoid\")")
    raise ShapeFileError(path, f"key 'shape': unknown shape {kind!r} (\"sphere\" or \"ellipsoid\")")


def _positive(path, spec, key, default=None):
    if key not in spec:
        if default is None:
            raise ShapeFileError(path, f"missing key '{key}'")
        return default
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ShapeFileError(path, f"key '{key}' must be a positive number, got {value!r}")
    return float(value)


SPEC_SUFFIXES = {".toml", ".json"}


def load_shape(path, unit=1.0):
    """A Shape from an A_nm file or an analytic spec, chosen by the file suffix.

    unit applies to A_nm files (specs carry their own ``unit`` key).
    """
    path = Path(path)
    if not path.exists():
        raise ShapeFileError(path, "no such file")
    if path.suffix.lower() in SPEC_SUFFIXES:
        shape = read_spec(path)
        return shape.scaled(unit) if unit != 1.0 else shape
    return read_anm(path, unit=unit)
