"""Bad shape files end in exit status 2 and one line naming the file (and line), never a traceback,
and ``shtools convert`` leaves no half-written output (issue 6, point 5).

hypothesis (derandomized) mutates a valid A_nm file (truncation, NaN and
infinite coefficients, non-star shapes, degrees beyond the supported maximum,
wrong column counts, bad numbers, broken reality pairs, bad or duplicate
indices, a missing or negative A_00, binary junk), a valid particle template
(truncation, flipped bytes, a tampered dataset, a deleted dataset or
attribute, a foreign format tag, not HDF5 at all) and analytic specs. Every
mutant goes through ``shtools info`` and ``shtools convert`` in-process.
Mutations that may leave a valid file (a truncation at a line end, a flipped
byte in slack space) may pass; every failure must be one line, and a failed
convert must leave its output folder as it was (absent, or untouched).
"""

import collections
import math
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clicall import call_main
from shtools import cli
from shtools.io import MAX_DEGREE

REPO = Path(__file__).resolve().parents[2]
ANM = REPO / "cases" / "shapes" / "degree" / "N03_S0.85.anm"
SMALL = ["--mesh-level", "1", "--nodes", "50", "--cells-per-diameter", "6", "--formats", "h5"]
TRIED = collections.Counter()
PASSED = collections.Counter()


def call(capsys, *argv):
    return call_main(capsys, "shtools", cli.main, argv)


def one_line(status, out, err, path):
    assert status == 2, f"exit {status}, expected 2: {err!r}"
    assert "Traceback" not in err and out == "", (out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got {lines}"
    assert str(path) in lines[0], f"the file is not named: {lines[0]}"
    return lines[0]


def listing(folder):
    return sorted((str(p.relative_to(folder)), p.stat().st_size) for p in folder.rglob("*")) if folder.exists() else None


def check_both(capsys, folder, path, kind, may_pass):
    """info and convert on one mutant; returns the info error line (None when the file passed)."""
    TRIED[kind] += 1
    status, out, err = call(capsys, "info", path, "--json")
    if status == 0 and may_pass:
        PASSED[kind] += 1
        return None
    line = one_line(status, out, err, path)
    for out_dir, existing in ((folder / "new" / "out", False), (folder / "old", True)):
        if existing:
            out_dir.mkdir(exist_ok=True)
            (out_dir / "keep.txt").write_text("earlier output")
        before = listing(out_dir)
        status, out, err = call(capsys, "convert", path, "--out", out_dir, *SMALL)
        one_line(status, out, err, path)
        assert listing(out_dir) == before, f"convert changed {out_dir} on a bad input"
        assert not (folder / "new").exists(), "convert created its output folder for a bad input"
    return line


# ----------------------------------------------------------------------------- A_nm files
def anm_lines():
    return ANM.read_text().splitlines()


def data_rows(lines):
    """(index, fields) of the coefficient lines."""
    return [(k, line.split()) for k, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]


@st.composite
def bad_anm(draw):
    """(kind, text or bytes, the 1-based line the error must name or None, whether it may be valid)."""
    lines = anm_lines()
    rows = data_rows(lines)
    kind = draw(st.sampled_from(["truncated", "non-finite", "non-star", "huge degree", "wrong columns",
                                 "bad number", "reality broken", "bad indices", "A_00", "binary", "empty"]))
    k, fields = draw(st.sampled_from(rows))
    if kind == "truncated":
        text = "\n".join(lines) + "\n"
        return kind, text[:draw(st.integers(min_value=0, max_value=len(text) - 1))], None, True
    if kind == "non-finite":
        column = draw(st.sampled_from([2, 3]))
        fields[column] = draw(st.sampled_from(["nan", "inf", "-inf", "NaN", "1e999", "-1e400"]))
        lines[k] = " ".join(fields)
        return kind, "\n".join(lines) + "\n", k + 1, False
    if kind == "non-star":
        # the mean-radius term shrunk: the other harmonics make the radius negative somewhere
        zero = next(j for j, f in rows if f[0] == "0" and f[1] == "0")
        factor = draw(st.sampled_from([1e-3, 1e-6, 0.01, -1.0]))
        f = lines[zero].split()
        f[2] = repr(float(f[2]) * factor)
        lines[zero] = " ".join(f)
        return kind, "\n".join(lines) + "\n", (zero + 1 if factor < 0 else None), False
    if kind == "huge degree":
        n = draw(st.sampled_from([MAX_DEGREE + 1, 1000, 10 ** 6, 10 ** 30]))
        m = draw(st.integers(min_value=0, max_value=3))
        at = draw(st.integers(min_value=0, max_value=len(lines)))
        lines.insert(at, f"{n} {m} 1e-9 0.0")
        return kind, "\n".join(lines) + "\n", at + 1, False
    if kind == "wrong columns":
        count = draw(st.sampled_from([1, 2, 3, 5, 6]))
        lines[k] = " ".join((fields * 2)[:count])
        return kind, "\n".join(lines) + "\n", k + 1, False
    if kind == "bad number":
        column = draw(st.sampled_from([0, 1, 2, 3]))
        integer = ["x", "1.5", "--1", "1e", "0x10", "1,0", "?", "i", "1.0", "+-2"]  # n and m
        real = ["x", "--1", "1e", "0x1p3", "1,0", "?", "i", "1..0", "e5", "1e+"]  # Re and Im
        fields[column] = draw(st.sampled_from(integer if column < 2 else real))
        lines[k] = " ".join(fields)
        return kind, "\n".join(lines) + "\n", k + 1, False
    if kind == "reality broken":
        candidates = [(j, f) for j, f in rows if int(f[1]) < 0]
        j, f = draw(st.sampled_from(candidates))
        f[3] = repr(float(f[3]) + draw(st.sampled_from([1e-3, -0.5, 1.0])) * max(1e-4, abs(float(f[2]))))
        lines[j] = " ".join(f)
        return kind, "\n".join(lines) + "\n", None, False  # named on the pair's line (either)
    if kind == "bad indices":
        choice = draw(st.sampled_from(["|m|>n", "n<0", "duplicate"]))
        if choice == "|m|>n":
            n = int(fields[0])
            lines[k] = f"{n} {n + draw(st.integers(min_value=1, max_value=5))} {fields[2]} {fields[3]}"
            return kind, "\n".join(lines) + "\n", k + 1, False
        if choice == "n<0":
            lines[k] = f"{-draw(st.integers(min_value=1, max_value=9))} 0 {fields[2]} {fields[3]}"
            return kind, "\n".join(lines) + "\n", k + 1, False
        at = draw(st.integers(min_value=k + 1, max_value=len(lines)))
        lines.insert(at, lines[k])
        return kind, "\n".join(lines) + "\n", at + 1, False
    if kind == "A_00":
        zero = next(j for j, f in rows if f[0] == "0" and f[1] == "0")
        if draw(st.booleans()):
            del lines[zero]
            return kind, "\n".join(lines) + "\n", None, False
        f = lines[zero].split()
        f[2] = draw(st.sampled_from(["0.0", "-1e-3", "-0.0"]))
        lines[zero] = " ".join(f)
        return kind, "\n".join(lines) + "\n", zero + 1, False
    if kind == "binary":
        raw = ("\n".join(lines) + "\n").encode()
        at = draw(st.integers(min_value=0, max_value=len(raw)))
        junk = draw(st.sampled_from([b"\xff\xfe", b"\x80", b"\xc3\x28", b"\x00\x01\x02\xff"]))
        return kind, raw[:at] + junk + raw[at:], None, False
    return kind, draw(st.sampled_from(["", "\n\n", "# only a comment\n", "   \n# x\n"])), None, False


@settings(max_examples=450, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(mutant=bad_anm())
def test_bad_anm_files(mutant, tmp_path_factory, capsys):
    kind, content, line, may_pass = mutant
    folder = tmp_path_factory.mktemp("anm")
    path = folder / "shape.anm"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    found = check_both(capsys, folder, path, f"anm {kind}", may_pass)
    if found is not None and line is not None:
        assert f"{path}:{line}:" in found, f"line {line} not named: {found}"


# ----------------------------------------------------------------------------- templates
class Original:
    """The bytes of a valid template file (a plain object: hypothesis does not print it)."""

    def __init__(self, data):
        self.data = data

    def __repr__(self):
        return f"<template, {len(self.data)} bytes>"


@pytest.fixture(scope="module")
def template_bytes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("template")
    status = cli.main(["convert", str(ANM), "--out", str(folder), *SMALL])
    assert status == 0
    return Original((folder / f"{ANM.stem}.h5").read_bytes())


def _tamper(path, how, draw):
    with h5py.File(path, "r+") as h5:
        names = []
        h5.visititems(lambda name, item: names.append(name) if isinstance(item, h5py.Dataset) else None)
        name = draw(st.sampled_from(sorted(names)))
        if how == "tampered dataset":
            data = h5[name][()]
            if data.dtype.kind == "f":
                data = data.copy()
                data.flat[draw(st.integers(min_value=0, max_value=data.size - 1))] = draw(
                    st.sampled_from([np.nan, np.inf, 0.0, 1e300]))
            else:
                data = data.copy()
                data.flat[0] = data.flat[0] + 1
            h5[name][...] = data
        elif how == "deleted dataset":
            del h5[name]
        elif how == "deleted attribute":
            key = draw(st.sampled_from(sorted(h5.attrs)))
            del h5.attrs[key]
        else:  # foreign format tag
            h5.attrs["format"] = draw(st.sampled_from(["lsdem-trajectory", "", "template"]))


@st.composite
def bad_templates(draw, original):
    kind = draw(st.sampled_from(["truncated", "flipped bytes", "tampered dataset", "deleted dataset",
                                 "deleted attribute", "foreign format", "not HDF5"]))
    raw = bytearray(original.data)
    if kind == "truncated":
        return kind, bytes(raw[:draw(st.integers(min_value=0, max_value=len(raw) - 1))]), None
    if kind == "flipped bytes":
        for _ in range(draw(st.integers(min_value=1, max_value=8))):
            at = draw(st.integers(min_value=0, max_value=len(raw) - 1))
            raw[at] ^= draw(st.integers(min_value=1, max_value=255))
        return kind, bytes(raw), None
    if kind == "not HDF5":
        fixed = st.sampled_from([b"", b"not a template\n", b"\x89HDF\r\n\x1a\n", bytes(64), ANM.read_bytes()])
        signed = st.binary(max_size=300).map(lambda tail: b"\x89HDF\r\n\x1a\n" + tail)  # the signature, then junk
        return kind, draw(st.one_of(fixed, st.binary(max_size=300), signed)), None
    return kind, bytes(raw), kind


@settings(max_examples=350, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_bad_template_files(data, template_bytes, tmp_path_factory, capsys):
    kind, content, tamper = data.draw(bad_templates(template_bytes))
    folder = tmp_path_factory.mktemp("template")
    path = folder / "shape.h5"
    path.write_bytes(content)
    if tamper:
        _tamper(path, tamper, data.draw)
    TRIED[f"template {kind}"] += 1
    status, out, err = call(capsys, "info", path, "--json")
    if status == 0:  # a flipped byte in slack space leaves a valid file (the content hash still checks out)
        assert kind == "flipped bytes", f"{kind} template accepted"
        PASSED[f"template {kind}"] += 1
    else:
        one_line(status, out, err, path)
    # convert refuses a template, valid or not, and writes nothing
    out_dir = folder / "new" / "out"
    status, out, err = call(capsys, "convert", path, "--out", out_dir, *SMALL)
    one_line(status, out, err, path)
    assert not (folder / "new").exists()


# ----------------------------------------------------------------------------- analytic specs
SPEC_MUTANTS = [
    ('shape = "ellipsoid"\nsemi_axes = [1, 2]\n', "semi_axes"),
    ('shape = "ellipsoid"\nsemi_axes = [1, -2, 3]\n', "semi_axes"),
    ('shape = "ellipsoid"\nsemi_axes = [1, nan, 3]\n', "semi_axes"),
    ('shape = "sphere"\nradius = 0\n', "radius"),
    ('shape = "sphere"\nradius = inf\n', "radius"),
    ('shape = "sphere"\nradius = 1\ndiameter = 2\n', "not both"),
    ('shape = "cube"\nradius = 1\n', "cube"),
    ('shape = "sphere"\nradius = 1\ncolour = "red"\n', "colour"),
    ('shape = "sphere"\nradius = "1"\n', "radius"),
    ('shape = "sphere"\nradius = 1\nunit = -1\n', "unit"),
    ('radius = 1\n', "shape"),
    ('shape = "sphere"\nradius = [1\n', r"spec\.toml:2: not valid TOML"),  # at the end: the last line
    ('shape = "sphere"\n[radius\n', r"spec\.toml:2: not valid TOML"),
]


@pytest.mark.parametrize("text, needle", SPEC_MUTANTS)
def test_bad_specs(text, needle, tmp_path, capsys):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    line = check_both(capsys, tmp_path, path, "spec", may_pass=False)
    assert re.search(needle, line), line


def test_mutations_tried_per_kind():
    """Run last in this file: the figures of the report, and a floor of mutants per kind."""
    if not TRIED:
        pytest.skip("the property tests did not run in this session")
    print("shape mutants tried:", dict(TRIED), "valid after mutation:", dict(PASSED))
    assert sum(v for k, v in TRIED.items() if k.startswith("anm")) >= 300
    assert sum(v for k, v in TRIED.items() if k.startswith("template")) >= 300
    assert all(v >= 10 for v in TRIED.values()), TRIED
