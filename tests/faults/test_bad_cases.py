"""Bad case files end in exit status 2 and one line naming the key or line, never a half-written run
folder (issue 6, point 4).

A valid case using every section is mutated by hypothesis (derandomized):
values of the wrong type, required keys removed, unknown keys added,
out-of-range values (NaN and infinities included), ``--set`` overrides of the
same, broken TOML, random truncation and bytes that are not UTF-8. Each
mutant goes through ``lsdem run CASE --out DIR`` in-process. The mutations
of the first kinds are invalid by construction: each must end in status 2
with exactly one line on stderr, naming the case file and the key path (for
TOML, the line), and ``DIR`` must not exist afterwards. A truncated file may
still be a valid case; those are recognised by ``load_case`` and not run.
Cases the reader accepts but that cannot run (the fill, the initial
positions, a broken shape file) must fail the same way before anything is
written.
"""

import collections
import datetime
import math
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clicall import call_main
from lsdem.case import CaseError, load_case
from lsdem.cli import main as lsdem_main

REPO = Path(__file__).resolve().parents[2]
ANM = REPO / "cases" / "shapes" / "sphericity" / "S0.85_N10.anm"


def base():
    """A valid case using every section (small: it is never run here)."""
    return {
        "seed": 11,
        "run": {"deterministic": True, "threads": 1},
        "drum": {"radius": 0.02, "length": 0.01, "rpm": 30.0},
        "material": {"density": 2500.0, "youngs_modulus": 1e7, "poisson_ratio": 0.3, "damping_normal": 0.3,
                     "damping_tangential": 0.3, "friction": 0.3, "rolling_friction": 0.002},
        "particles": [
            {"shape": "sphere", "count": 8, "equivalent_diameter": 0.004},
            {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0.0, -0.012, 0.0]],
             "velocities": [[0.0, 0.0, 0.0]], "angular_velocities": [[0.0, 0.0, 1.0]],
             "orientations": [[1.0, 0.0, 0.0, 0.0]]},
        ],
        "walls": [{"type": "plane", "point": [0.0, -0.019, 0.0], "normal": [0.0, 1.0, 0.0]}],
        "levelset": {"cells_per_diameter": 10, "nodes": 100},
        "time": {"dt": "auto", "gravity": [0.0, -9.81, 0.0], "settle": 0.01, "settle_mode": "time",
                 "settle_energy": 1e-9, "duration": 0.01},
        "output": {"frame_interval": 0.002, "checkpoint_interval": 0.004, "checkpoints_kept": 2, "contacts": True},
    }


# ----------------------------------------------------------------------------- TOML out
def toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (datetime.date, datetime.datetime)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def is_table_array(value):
    return isinstance(value, list) and value and all(isinstance(v, dict) for v in value)


def to_toml(data):
    lines = [f"{k} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict) and not is_table_array(v)]
    for key, value in data.items():
        if isinstance(value, dict):
            lines += ["", f"[{key}]"] + [f"{k} = {toml_value(v)}" for k, v in value.items()]
        elif is_table_array(value):
            for entry in value:
                lines += ["", f"[[{key}]]"] + [f"{k} = {toml_value(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- key paths
TABLES = ("run", "drum", "material", "levelset", "time", "output")


def key_text(path):
    """How a key path reads in the error line: seed, [drum] radius, particles[1].positions, [time] gravity."""
    head = path[0]
    if head in TABLES:
        return f"[{head}]" if len(path) == 1 else f"[{head}] {path[1]}"
    if head in ("particles", "walls"):
        text = head
        if len(path) > 1:
            text += f"[{path[1]}]"
        if len(path) > 2:
            text += f".{path[2]}"
        return text
    return head


NAN, INF = float("nan"), float("inf")
POSITIVE = [0.0, -1.0, -1e-300, NAN, INF, -INF]
NON_NEGATIVE = [-1e-9, -2.0, NAN, INF, -INF]
FINITE = [NAN, INF, -INF]
WRONG_NUMBER = ["abc", True, [1.0], {"a": 1}, datetime.date(1979, 5, 27), ""]
WRONG_INTEGER = [2.5, 3.0, "7", False, [1]]
WRONG_BOOL = [1, 0.0, "true", [True]]
WRONG_VECTOR = [1.0, [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], ["a", "b", "c"], [[1.0, 2.0, 3.0]], "x", {"x": 1.0}]

# (path, out-of-range values, wrong-type values)
SCALARS = [
    (("seed",), [-1, -(2 ** 40), 2 ** 63], WRONG_INTEGER),
    (("run", "threads"), [-1, -8], WRONG_INTEGER),
    (("run", "deterministic"), [], WRONG_BOOL),
    (("drum", "radius"), POSITIVE + [0.003], WRONG_NUMBER),  # 0.003 < the particle diameter
    (("drum", "length"), POSITIVE + [0.002], WRONG_NUMBER),
    (("drum", "rpm"), FINITE, WRONG_NUMBER),
    (("material", "density"), POSITIVE, WRONG_NUMBER),
    (("material", "youngs_modulus"), POSITIVE, WRONG_NUMBER),
    (("material", "poisson_ratio"), [-0.1, 0.5, 0.7, NAN, INF], WRONG_NUMBER),
    (("material", "damping_normal"), NON_NEGATIVE, WRONG_NUMBER),
    (("material", "damping_tangential"), NON_NEGATIVE, WRONG_NUMBER),
    (("material", "friction"), NON_NEGATIVE, WRONG_NUMBER),
    (("material", "rolling_friction"), NON_NEGATIVE, WRONG_NUMBER),
    (("particles", 0, "shape"), ["cube", "", "  ", "missing.anm", "shape.stl"], [3, True, ["sphere"]]),
    (("particles", 0, "count"), [0, -5, 10 ** 7], WRONG_INTEGER),  # 10**7 overfills the drum
    (("particles", 0, "equivalent_diameter"), POSITIVE + [0.02, 0.5], WRONG_NUMBER),
    (("particles", 1, "count"), [2, 5], WRONG_INTEGER),  # positions give one row
    (("levelset", "cells_per_diameter"), [3, 0, -1, 201, 10 ** 6], WRONG_INTEGER),
    (("levelset", "nodes"), [3, 0, 81921, 10 ** 9], WRONG_INTEGER),
    (("time", "dt"), POSITIVE + ["fast", "AUTO"], [True, [1e-5], {"dt": 1e-5}]),
    (("time", "settle"), NON_NEGATIVE, WRONG_NUMBER),
    (("time", "settle_mode"), ["slow", "", "Time"], [1, True, ["time"]]),
    (("time", "settle_energy"), POSITIVE, WRONG_NUMBER),
    (("time", "duration"), NON_NEGATIVE, WRONG_NUMBER),
    (("output", "frame_interval"), POSITIVE, WRONG_NUMBER),
    (("output", "checkpoint_interval"), NON_NEGATIVE, WRONG_NUMBER),
    (("output", "checkpoints_kept"), [0, -1], WRONG_INTEGER),
    (("output", "contacts"), [], WRONG_BOOL),
    (("walls", 0, "type"), ["sphere", "Plane", ""], [1, False]),
]
VECTORS = [  # (path, out-of-range values, wrong-type values)
    (("time", "gravity"), [[0.0, NAN, 0.0], [INF, 0.0, 0.0]], WRONG_VECTOR),
    (("walls", 0, "point"), [[0.0, -INF, 0.0]], WRONG_VECTOR),
    (("walls", 0, "normal"), [[0.0, 0.0, 0.0], [NAN, 1.0, 0.0]], WRONG_VECTOR),
    (("particles", 1, "positions"), [[[0.0, NAN, 0.0]], [], [[0.0, 0.0]]], [[1.0, 2.0, 3.0], "rows", [["a", "b", "c"]]]),
    (("particles", 1, "velocities"), [[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[INF, 0.0, 0.0]]], [[0.0, 0.0, 0.0], 5]),
    (("particles", 1, "angular_velocities"), [[[NAN, 0.0, 0.0]], []], [[[1, 2]], "spin"]),
    (("particles", 1, "orientations"), [[[0.0, 0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [[NAN, 0.0, 0.0, 1.0]]],
     [[1.0, 0.0, 0.0, 0.0], "identity"]),
]
SECTIONS = [(key,) for key in TABLES] + [("particles",), ("walls",)]
WRONG_SECTION = [3, "drum", [1, 2], True]
REQUIRED = [("drum", "radius"), ("drum", "length"), ("drum", "rpm"), ("particles", 0, "shape"),
            ("particles", 1, "shape"), ("particles", 0, "equivalent_diameter"), ("particles", 0, "count"),
            ("particles", 1, "positions"), ("walls", 0, "type"), ("walls", 0, "point"), ("walls", 0, "normal"),
            ("particles",)]
# what the error names when that key is removed: a count group without count names the group; a group
# without positions but with velocities names the velocities
REQUIRED_NAMES = {("particles", 0, "count"): ("particles", 0), ("particles", 1, "positions"): ("particles", 1)}
UNKNOWN_HOMES = [(), ("run",), ("drum",), ("material",), ("levelset",), ("time",), ("output",), ("particles", 0),
                 ("particles", 1), ("walls", 0)]
BROKEN_LINES = ["= 1", "[drum", "[[particles]", 'name = "unterminated', "radius =", "a = [1, 2", "x = 1 2",
                "x == 1", "}", "[]", "seed = 0x", "x = 1979-13-45", "'a' 'b' = 1", "x = [1,,2]"]
KNOWN = {"seed", "run", "drum", "material", "particles", "walls", "levelset", "time", "output", "deterministic",
         "threads", "radius", "length", "rpm", "density", "youngs_modulus", "poisson_ratio", "damping_normal",
         "damping_tangential", "friction", "rolling_friction", "shape", "count", "equivalent_diameter",
         "positions", "velocities", "angular_velocities", "orientations", "type", "point", "normal",
         "cells_per_diameter", "nodes", "dt", "gravity", "settle", "settle_mode", "settle_energy", "duration",
         "frame_interval", "checkpoint_interval", "checkpoints_kept", "contacts"}


OPTIONAL = [("seed",), ("run",), ("material",), ("levelset",), ("time",), ("output",), ("walls",),
            ("run", "threads"), ("material", "density"), ("material", "friction"), ("levelset", "nodes"),
            ("time", "dt"), ("time", "gravity"), ("time", "settle"), ("output", "contacts"),
            ("output", "checkpoints_kept"), ("particles", 1, "velocities"), ("particles", 1, "orientations"),
            ("particles", 1, "angular_velocities")]


def _has(data, path):
    try:
        get(data, path)
    except (KeyError, IndexError, TypeError):
        return False
    return True


def get(data, path):
    for part in path:
        data = data[part]
    return data


def put(data, path, value):
    get(data, path[:-1])[path[-1]] = value


@st.composite
def mutants(draw):
    """(kind, case dict or TOML text or bytes, --set overrides, the key path or line the error must name)."""
    data = base()
    kind = draw(st.sampled_from(["wrong type", "out of range", "missing key", "unknown key", "override",
                                 "broken TOML", "truncated", "not UTF-8"]))
    if kind in ("wrong type", "out of range", "override"):
        path, bad_range, bad_type = draw(st.sampled_from(SCALARS + VECTORS + [(p, [], WRONG_SECTION)
                                                                               for p in SECTIONS]))
        pool = bad_type if kind == "wrong type" else bad_range
        if kind == "override":
            pool = [v for v in bad_range + bad_type if not isinstance(v, (dict, datetime.date))]
        if not pool:
            pool = bad_type
        value = draw(st.sampled_from(pool))
        if path == ("particles", 0, "shape") and value == "missing.anm":
            value = str(Path("no such folder") / "missing.anm")
        if path == ("particles", 0, "count") and value == 10 ** 7:
            path = ("particles", 0)  # the packing check names the group that overfills the drum
            target = ("particles", 0, "count")
        else:
            target = path
        if kind == "override":
            dotted = ".".join(str(p) for p in target)
            return kind, data, [f"{dotted}={toml_value(value)}"], path
        put(data, target, value)
        return kind, data, [], path
    if kind == "missing key":
        path = draw(st.sampled_from(REQUIRED))
        del get(data, path[:-1])[path[-1]]
        # and any optional keys (their defaults apply): the error must still name the required one
        present = [p for p in OPTIONAL if p[:len(path)] != path and path[:len(p)] != p and _has(data, p)]
        for optional in draw(st.lists(st.sampled_from(present), unique=True, max_size=6)) if present else []:
            if _has(data, optional):
                del get(data, optional[:-1])[optional[-1]]
        return kind, data, [], REQUIRED_NAMES.get(path, path)
    if kind == "unknown key":
        home = draw(st.sampled_from(UNKNOWN_HOMES))
        name = draw(st.from_regex(r"[a-z][a-z_]{2,12}", fullmatch=True).filter(lambda k: k not in KNOWN))
        get(data, home)[name] = draw(st.sampled_from([1, 0.5, "x", True, [1, 2]]))
        return kind, data, [], home + (name,)
    text = to_toml(data)
    lines = text.splitlines()
    if kind == "broken TOML":
        at = draw(st.integers(min_value=0, max_value=len(lines)))
        lines.insert(at, draw(st.sampled_from(BROKEN_LINES)))
        return kind, "\n".join(lines) + "\n", [], ("line", at + 1)
    if kind == "truncated":
        cut = draw(st.integers(min_value=0, max_value=len(text) - 1))
        return kind, text[:cut], [], None
    raw = text.encode()
    at = draw(st.integers(min_value=0, max_value=len(raw)))
    junk = draw(st.sampled_from([b"\xff", b"\xc3\x28", b"\x80abc", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80"]))
    return kind, raw[:at] + junk + raw[at:], [], ("byte", raw[:at].count(b"\n") + 1)


TRIED = collections.Counter()
ACCEPTED = collections.Counter()


def call(capsys, argv):
    return call_main(capsys, "lsdem", lsdem_main, argv)


def assert_rejected(capsys, folder, case_path, overrides):
    out_dir = folder / "run"
    before = sorted(p.name for p in folder.iterdir())
    argv = ["run", str(case_path), "--out", str(out_dir), "--threads", "1"]
    for text in overrides:
        argv += ["--set", text]
    status, out, err = call(capsys, argv)
    assert status == 2, f"exit {status} (expected 2); stderr {err!r}"
    assert "Traceback" not in err and out == "", (out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line, got {lines}"
    assert lines[0].startswith("lsdem run: error: "), lines[0]
    assert str(case_path) in lines[0], f"the case file is not named: {lines[0]}"
    assert not out_dir.exists(), "a run folder was created for a bad case"
    assert sorted(p.name for p in folder.iterdir()) == before, "files were written beside the case"
    return lines[0]


@settings(max_examples=800, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(mutant=mutants())
def test_bad_case_files_end_in_one_line_naming_the_key(mutant, tmp_path_factory, capsys):
    kind, content, overrides, names = mutant
    TRIED[kind] += 1
    folder = tmp_path_factory.mktemp("case")
    case_path = folder / "case.toml"
    if isinstance(content, dict):
        content = to_toml(content)
    if isinstance(content, str):
        content = content.encode()
    case_path.write_bytes(content)
    try:
        load_case(case_path, overrides=overrides)
    except CaseError as error:
        expected = error
    else:
        assert kind == "truncated", f"{kind} mutation {names} was accepted by the case reader"
        ACCEPTED[kind] += 1  # a truncation that left a valid case: running it is not this test's business
        return
    line = assert_rejected(capsys, folder, case_path, overrides)
    if kind == "truncated":
        assert (expected.line is not None and f"line {expected.line}" in line) or (
            expected.key and expected.key in line), line
    elif names[0] == "line":
        found = re.search(r"invalid TOML: .*line (\d+)", line)
        assert found, line
        # the parser stops at the inserted line or later (an unclosed array or string runs on)
        assert int(found.group(1)) >= names[1], (names, line)
    elif names[0] == "byte":
        assert f"not UTF-8 text" in line and f"at line {names[1]}," in line, line
    else:
        assert key_text(names) in line, f"{kind}: {key_text(names)!r} not named in {line!r}"
        if kind == "override" and f": {key_text(names)} =" in line:  # the error is about the key set
            assert f"(from --set {overrides[0]})" in line, line


def test_every_kind_was_tried_often():
    """Run after the property test (file order): the figures of the report, and a floor per kind."""
    if not TRIED:
        pytest.skip("the property test did not run in this session")
    print("mutated case files tried per kind:", dict(TRIED), "accepted (valid truncations):", dict(ACCEPTED))
    assert sum(TRIED.values()) >= 300
    assert all(TRIED[k] >= 30 for k in ("wrong type", "out of range", "missing key", "unknown key", "override",
                                        "broken TOML", "truncated", "not UTF-8")), TRIED


def test_the_base_case_is_valid(tmp_path, capsys):
    case_path = tmp_path / "case.toml"
    case_path.write_text(to_toml(base()))
    load_case(case_path)


# Cases the reader accepts but that cannot run: rejected by ``Run.start`` before anything is written.
CANNOT_RUN = {
    "overlapping explicit positions": (lambda d: d["particles"][1].update(positions=[[0.0, -0.012, 0.0],
                                                                                     [0.0, -0.009, 0.0]],
                                                                          velocities=None, angular_velocities=None,
                                                                          orientations=None),
                                       "the initial positions overlap"),
    "explicit positions outside the drum": (lambda d: d["particles"][1].update(positions=[[0.05, 0.0, 0.0]]),
                                            "the initial positions lie outside the drum"),
    "more particles than the fill can place": (lambda d: d["particles"][0].update(count=180), "particles: only "),
    "a broken A_nm file": (lambda d: d["particles"][0].update(shape="bad.anm"), "particles[0].shape: "),
    "a corrupt template file": (lambda d: d["particles"][0].update(shape="bad.h5"), "particles[0].shape: "),
}


@pytest.mark.parametrize("what", sorted(CANNOT_RUN))
def test_cases_that_cannot_run_write_nothing(what, tmp_path, capsys):
    data = base()
    mutate, needle = CANNOT_RUN[what]
    mutate(data)
    for group in data["particles"]:
        for key in [k for k, v in group.items() if v is None]:
            del group[key]
    (tmp_path / "bad.anm").write_text("0 0 1.0 0.0\n1 1 0.5\n")
    (tmp_path / "bad.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 100)
    case_path = tmp_path / "case.toml"
    case_path.write_text(to_toml(data))
    load_case(case_path)  # the reader accepts it
    line = assert_rejected(capsys, tmp_path, case_path, [])
    assert needle in line, line
