"""shtools.io: Garboczi A_nm files and analytic TOML/JSON shape specs."""

import json
import math
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shtools import io
from shtools.errors import ShapeError, ShapeFileError
from shtools.shape import Ellipsoid, SHShape

VOXEL = 1e-5  # metres per voxel for Ottawa sand (0.01 mm)

GARBOCZI = {
    "Ottawa-sand-anm-20001.dat": 30,
    "Ottawa-sand-anm-20002.dat": 30,
    "Ottawa-sand-anm-20097.dat": 30,
    "Cubic-anm-000006.dat": 26,
}


def parse_columns(path):
    """The four columns of an anm file, independently of shtools.io."""
    table = np.loadtxt(path)
    return table[:, 0].astype(int), table[:, 1].astype(int), table[:, 2] + 1j * table[:, 3]


# --------------------------------------------------------------------------
# Garboczi's files
# --------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(GARBOCZI))
def test_garboczi_files_read(name, vcctl_file):
    path = vcctl_file(name)
    shape = io.read_anm(path, unit=VOXEL)
    assert isinstance(shape, SHShape)
    assert shape.degree == GARBOCZI[name]
    assert shape.name == path.stem
    n, m, value = parse_columns(path)
    assert len(n) == (GARBOCZI[name] + 1) ** 2
    # every m >= 0 entry lands at [n, m], scaled by the unit
    plus = m >= 0
    np.testing.assert_array_equal(shape.coeffs[n[plus], m[plus]], np.where(m[plus] == 0, value[plus].real, value[plus]) * VOXEL)
    # and the file's m < 0 entries are the reality partners
    minus = ~plus
    partner = (-1.0) ** m[minus] * np.conj(shape.coeffs[n[minus], -m[minus]]) / VOXEL
    np.testing.assert_allclose(partner, value[minus], rtol=0, atol=1e-10)
    assert np.all(np.triu(shape.coeffs, 1) == 0)


def test_garboczi_20001_mean_radius_term(vcctl_file):
    shape = io.read_anm(vcctl_file("Ottawa-sand-anm-20001.dat"), unit=VOXEL)
    assert shape.coeffs[0, 0] == 449.6187622068 * VOXEL
    assert shape.coeffs[1, 1] == complex(-4.8117368257, 11.0779196368) * VOXEL
    assert shape.coeffs[1, 0] == 12.3128295797 * VOXEL
    raw = io.read_anm(vcctl_file("Ottawa-sand-anm-20001.dat"))
    assert raw.coeffs[0, 0] == 449.6187622068
    assert io.read_anm(vcctl_file("Ottawa-sand-anm-20001.dat"), name="grain").name == "grain"


def test_line_order_is_irrelevant(vcctl_file, tmp_path):
    path = vcctl_file("Ottawa-sand-anm-20097.dat")
    lines = path.read_text().splitlines()
    random.Random(7).shuffle(lines)
    shuffled = tmp_path / "shuffled.dat"
    shuffled.write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(io.read_anm(shuffled).coeffs, io.read_anm(path).coeffs)


def test_comments_and_blank_lines_are_tolerated(tmp_path):
    text = (
        "# a comment header\n"
        "\n"
        "   # indented comment\n"
        "0 0 3.5 0.0   # trailing comment\n"
        "\t\n"
        "1 1 0.25 -0.5\n"
        "1 0 0.125 0.0\n"
        "\n"
        "1 -1 -0.25 -0.5\n"
        "# last line without newline"
    )
    path = tmp_path / "commented.dat"
    path.write_text(text)
    shape = io.read_anm(path)
    expected = np.array([[3.5, 0], [0.125, 0.25 - 0.5j]], dtype=complex)
    np.testing.assert_array_equal(shape.coeffs, expected)
    # Windows line endings too
    crlf = tmp_path / "crlf.dat"
    crlf.write_bytes(text.replace("\n", "\r\n").encode())
    np.testing.assert_array_equal(io.read_anm(crlf).coeffs, expected)


def test_missing_pairs_are_zero(tmp_path):
    path = tmp_path / "sparse.dat"
    path.write_text("0 0 2.0 0\n3 2 0.5 0.25\n3 -2 0.5 -0.25\n")
    shape = io.read_anm(path)
    assert shape.degree == 3
    expected = np.zeros((4, 4), complex)
    expected[0, 0] = 2.0
    expected[3, 2] = 0.5 + 0.25j
    np.testing.assert_array_equal(shape.coeffs, expected)


# --------------------------------------------------------------------------
# write -> read round trip
# --------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def coefficient_sets(draw, max_degree=8):
    degree = draw(st.integers(0, max_degree))
    coeffs = np.zeros((degree + 1, degree + 1), dtype=complex)
    for n in range(degree + 1):
        for m in range(n + 1):
            re = draw(finite)
            im = 0.0 if m == 0 else draw(finite)
            coeffs[n, m] = complex(re, im)
    coeffs[0, 0] = draw(st.floats(min_value=1e-300, max_value=1e300, allow_nan=False, allow_infinity=False))
    return coeffs


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(coeffs=coefficient_sets())
def test_write_read_round_trip_is_exact(coeffs, tmp_path):
    shape = SHShape(coeffs, "random")
    path = tmp_path / "random.anm"
    io.write_anm(path, shape, comment="written by the tests\nsecond comment line")
    back = io.read_anm(path)
    assert back.coeffs.shape == shape.coeffs.shape
    # bit-identical (+0.0 for -0.0 is the only allowed change)
    np.testing.assert_array_equal(back.coeffs.view(np.float64) + 0.0, shape.coeffs.view(np.float64) + 0.0)
    assert not list(tmp_path.glob(".*"))  # no temporary file left beside it


def test_written_file_follows_garboczi_layout(tmp_path, vcctl_file):
    src = io.read_anm(vcctl_file("Ottawa-sand-anm-20001.dat"))
    path = tmp_path / "copy.dat"
    io.write_anm(path, src, comment="copy")
    text = path.read_text().splitlines()
    assert text[0] == "# copy"
    rows = [line.split() for line in text[1:]]
    labels = [(int(r[0]), int(r[1])) for r in rows]
    assert labels == [(n, m) for n in range(31) for m in range(n, -n - 1, -1)]
    n, m, value = parse_columns(vcctl_file("Ottawa-sand-anm-20001.dat"))
    written = np.array([complex(float(r[2]), float(r[3])) for r in rows])
    np.testing.assert_allclose(written, value, rtol=0, atol=1e-10)


def test_write_rejects_analytic_shapes(tmp_path):
    with pytest.raises(ShapeError):
        io.write_anm(tmp_path / "e.dat", Ellipsoid(1.0, 2.0, 3.0))
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------
# malformed A_nm files: ShapeFileError names the file and the line
# --------------------------------------------------------------------------

BASE = [
    "# header comment",          # line 1
    "",                           # line 2
    "0 0 10.0 0.0",               # line 3
    "1 1 0.5 0.25",               # line 4
    "1 0 0.75 0.0",               # line 5
    "1 -1 -0.5 0.25",             # line 6
    "# middle comment",           # line 7
    "2 2 0.1 -0.2",               # line 8
    "2 1 0.3 0.4",                # line 9
    "2 0 -0.6 0.0",               # line 10
    "2 -1 -0.3 0.4",              # line 11
    "2 -2 0.1 0.2",               # line 12
]


def write_lines(tmp_path, lines, name="shape.dat"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def edited(replace=None, insert=None, delete=None):
    lines = list(BASE)
    for number, text in (replace or {}).items():
        lines[number - 1] = text
    for number in sorted(delete or (), reverse=True):
        lines[number - 1] = "# deleted"  # keep the numbering of the lines below
    for number, text in sorted((insert or {}).items(), reverse=True):
        lines.insert(number - 1, text)
    return lines


def test_base_file_is_valid(tmp_path):
    shape = io.read_anm(write_lines(tmp_path, BASE))
    assert shape.degree == 2
    assert shape.coeffs[2, 2] == 0.1 - 0.2j


MALFORMED = {
    "bad number": (edited(replace={5: "1 0 0.7x5 0.0"}), 5, "bad number"),
    "bad imaginary number": (edited(replace={9: "2 1 0.3 four"}), 9, "bad number"),
    "non-integer n": (edited(replace={9: "2.0 1 0.3 0.4"}), 9, "integer"),
    "three columns": (edited(replace={8: "2 2 0.1"}), 8, "4 columns"),
    "five columns": (edited(replace={4: "1 1 0.5 0.25 7"}), 4, "4 columns"),
    "|m| > n": (edited(insert={8: "1 2 0.1 0.1"}), 8, "|m| > n"),
    "|m| > n negative": (edited(insert={13: "2 -3 0.1 0.1"}), 13, "|m| > n"),
    "negative n": (edited(insert={8: "-1 0 0.1 0.0"}), 8, "n must be >= 0"),
    "duplicate": (edited(insert={13: "1 0 0.75 0.0"}), 13, "duplicate"),
    "nan real": (edited(replace={10: "2 0 nan 0.0"}), 10, "non-finite"),
    "nan imaginary": (edited(replace={9: "2 1 0.3 NaN"}), 9, "non-finite"),
    "inf": (edited(replace={4: "1 1 inf 0.25"}), 4, "non-finite"),
    "-inf": (edited(replace={12: "2 -2 0.1 -inf"}), 12, "non-finite"),
    "reality broken on -m": (edited(replace={11: "2 -1 -0.3 0.41"}), 11, "reality"),
    "reality sign of real part": (edited(replace={6: "1 -1 0.5 0.25"}), 6, "reality"),
    "m = 0 imaginary": (edited(replace={5: "1 0 0.75 0.01"}), 5, "must be real"),
    "+m without -m": (edited(delete={11}), 9, "without"),
    "-m without +m": (edited(delete={8}), 12, "without"),
    "A_00 not positive": (edited(replace={3: "0 0 -10.0 0.0"}), 3, "positive"),
    "degree too high": (edited(insert={13: "201 0 0.1 0.0"}), 13, "maximum"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_names_file_and_line(case, tmp_path):
    lines, line, fragment = MALFORMED[case]
    path = write_lines(tmp_path, lines, name=f"bad-{len(case)}.dat")
    with pytest.raises(ShapeFileError) as info:
        io.read_anm(path)
    err = info.value
    assert err.path == str(path)
    assert err.line == line, (case, str(err))
    assert str(err).startswith(f"{path}:{line}: "), str(err)
    assert fragment in err.reason, str(err)


def test_reality_broken_on_plus_m_points_into_the_pair(tmp_path):
    path = write_lines(tmp_path, edited(replace={9: "2 1 0.31 0.4"}))
    with pytest.raises(ShapeFileError, match="reality") as info:
        io.read_anm(path)
    assert info.value.line in (9, 11)


def test_reality_within_tolerance_is_accepted(tmp_path):
    # 10-decimal rounding of a true pair: off by far less than 1e-7 |A_00|
    path = write_lines(tmp_path, edited(replace={11: "2 -1 -0.3000000001 0.4000000001"}))
    shape = io.read_anm(path)
    assert shape.coeffs[2, 1] == 0.3 + 0.4j   # the +m entry is kept
    path = write_lines(tmp_path, edited(replace={5: "1 0 0.75 1e-12"}), "tiny.dat")
    assert io.read_anm(path).coeffs[1, 0] == 0.75


@pytest.mark.parametrize("lines, fragment", [
    (edited(delete={3}), "missing A_00"),
    (["# only comments", ""], "no coefficients"),
    ([], "no coefficients"),
])
def test_file_level_errors_name_the_file(lines, fragment, tmp_path):
    path = write_lines(tmp_path, lines)
    with pytest.raises(ShapeFileError, match=fragment) as info:
        io.read_anm(path)
    assert info.value.line is None
    assert str(info.value).startswith(f"{path}: ")


def test_unreadable_files(tmp_path):
    with pytest.raises(ShapeFileError, match="cannot read") as info:
        io.read_anm(tmp_path / "absent.dat")
    assert str(tmp_path / "absent.dat") in str(info.value)
    binary = tmp_path / "binary.dat"
    binary.write_bytes(b"\x00\xff\xfe\x80\x81" * 10)
    with pytest.raises(ShapeFileError, match="not a text file"):
        io.read_anm(binary)
    with pytest.raises(ShapeFileError, match="unit"):
        io.read_anm(write_lines(tmp_path, BASE), unit=-1.0)
    with pytest.raises(ShapeFileError, match="unit"):
        io.read_anm(write_lines(tmp_path, BASE), unit=math.nan)


# --------------------------------------------------------------------------
# analytic specs
# --------------------------------------------------------------------------

def write_spec(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_sphere_spec_radius_toml(tmp_path):
    shape = io.read_spec(write_spec(tmp_path, "ball.toml", 'shape = "sphere"\nradius = 2.5\nunit = 1e-3\n'))
    assert isinstance(shape, SHShape) and shape.degree == 0
    assert shape.coeffs[0, 0] == pytest.approx(math.sqrt(4 * math.pi) * 2.5e-3, rel=1e-15)
    assert shape.radius(0.3, 1.0) == pytest.approx(2.5e-3, rel=1e-15)
    assert shape.name == "ball"


def test_sphere_spec_diameter_json(tmp_path):
    shape = io.read_spec(write_spec(tmp_path, "ball.json", json.dumps({"shape": "sphere", "diameter": 5, "unit": 1e-3, "name": "b5"})))
    assert shape.radius(1.0, 2.0) == pytest.approx(2.5e-3, rel=1e-15)
    assert shape.name == "b5"


def test_ellipsoid_spec(tmp_path):
    text = '# the validation ellipsoid\nshape = "ellipsoid"\nsemi_axes = [2.5, 2.5, 5.0]\nunit = 1e-3\n'
    shape = io.read_spec(write_spec(tmp_path, "ell.toml", text))
    assert isinstance(shape, Ellipsoid)
    assert (shape.a, shape.b, shape.c) == pytest.approx((2.5e-3, 2.5e-3, 5e-3), rel=1e-15)
    shape = io.read_spec(write_spec(tmp_path, "ell.json", '{"shape": "ellipsoid", "semi_axes": [1, 2, 3]}'))
    assert (shape.a, shape.b, shape.c) == (1.0, 2.0, 3.0)


SPEC_ERRORS = {
    "unknown key": ('shape = "sphere"\nradius = 1\ncolour = "red"\n', "unknown key 'colour'"),
    "negative radius": ('shape = "sphere"\nradius = -1\n', "'radius' must be a positive number"),
    "zero diameter": ('shape = "sphere"\ndiameter = 0\n', "'diameter' must be a positive number"),
    "string radius": ('shape = "sphere"\nradius = "big"\n', "'radius' must be a positive number"),
    "boolean radius": ('shape = "sphere"\nradius = true\n', "'radius' must be a positive number"),
    "infinite radius": ('shape = "sphere"\nradius = inf\n', "'radius' must be a positive number"),
    "radius and diameter": ('shape = "sphere"\nradius = 1\ndiameter = 2\n', "not both"),
    "missing radius": ('shape = "sphere"\n', "missing key 'radius'"),
    "negative unit": ('shape = "sphere"\nradius = 1\nunit = -1e-3\n', "'unit' must be a positive number"),
    "two semi-axes": ('shape = "ellipsoid"\nsemi_axes = [1, 2]\n', "semi_axes"),
    "negative semi-axis": ('shape = "ellipsoid"\nsemi_axes = [1, -2, 3]\n', "semi_axes"),
    "missing semi-axes": ('shape = "ellipsoid"\n', "semi_axes"),
    "unknown shape": ('shape = "torus"\nradius = 1\n', "unknown shape 'torus'"),
    "missing shape": ('radius = 1\n', "missing key 'shape'"),
}


@pytest.mark.parametrize("case", sorted(SPEC_ERRORS))
def test_spec_errors(case, tmp_path):
    text, fragment = SPEC_ERRORS[case]
    path = write_spec(tmp_path, "spec.toml", text)
    with pytest.raises(ShapeFileError) as info:
        io.read_spec(path)
    assert fragment in str(info.value), str(info.value)
    assert str(info.value).startswith(str(path))


def test_json_spec_errors(tmp_path):
    path = write_spec(tmp_path, "spec.json", '{"shape": "sphere", "radius": 1, "Radius": 2}')
    with pytest.raises(ShapeFileError, match="unknown key 'Radius'"):
        io.read_spec(path)
    path = write_spec(tmp_path, "list.json", "[1, 2, 3]")
    with pytest.raises(ShapeFileError, match="table"):
        io.read_spec(path)


def test_broken_json_names_the_line(tmp_path):
    path = write_spec(tmp_path, "broken.json", '{\n  "shape": "sphere",\n  "radius": 1,,\n}\n')
    with pytest.raises(ShapeFileError, match="not valid JSON") as info:
        io.read_spec(path)
    assert info.value.line == 3
    assert str(info.value).startswith(f"{path}:3: ")


BROKEN_TOML = 'shape = "sphere"\nradius = 1\nunit = = 3\n'


def test_broken_toml_message_names_the_line(tmp_path):
    path = write_spec(tmp_path, "broken.toml", BROKEN_TOML)
    with pytest.raises(ShapeFileError, match="not valid TOML") as info:
        io.read_spec(path)
    assert str(path) in str(info.value)
    assert "line 3" in str(info.value)


def test_broken_toml_sets_the_line_attribute(tmp_path):
    """Like JSON and A_nm errors, the TOML error carries its line (path:3: ...).

    tomllib's TOMLDecodeError has no ``lineno`` before Python 3.14 (the line
    is only inside its message), so the reader must not rely on it.
    """
    path = write_spec(tmp_path, "broken.toml", BROKEN_TOML)
    with pytest.raises(ShapeFileError) as info:
        io.read_spec(path)
    assert info.value.line == 3, str(info.value)
    assert str(info.value).startswith(f"{path}:3: ")


def test_load_shape_dispatches_on_suffix(tmp_path, vcctl_file):
    spec = write_spec(tmp_path, "ball.toml", 'shape = "sphere"\nradius = 2\n')
    assert io.load_shape(spec).radius(0.1, 0.2) == pytest.approx(2.0)
    assert io.load_shape(spec, unit=1e-3).radius(0.1, 0.2) == pytest.approx(2e-3)
    ell = write_spec(tmp_path, "e.JSON", '{"shape": "ellipsoid", "semi_axes": [1, 2, 3], "unit": 0.5}')
    shape = io.load_shape(ell)
    assert isinstance(shape, Ellipsoid) and shape.c == 1.5
    anm = io.load_shape(vcctl_file("Ottawa-sand-anm-20001.dat"), unit=VOXEL)
    assert anm.coeffs[0, 0] == 449.6187622068 * VOXEL
    with pytest.raises(ShapeFileError, match="no such file"):
        io.load_shape(tmp_path / "nothing.toml")


def test_round_trip_of_an_accepted_tiny_imaginary_m0_part(tmp_path):
    """SHShape accepts Im(A_n0) up to 1e-9 |A_00| (validate_coefficients); whatever
    it keeps must survive write -> read unchanged (format_anm promises an exact
    round trip), either by storing it as exactly zero or by reading it back."""
    coeffs = np.array([[2.0, 0.0], [0.5 + 1e-12j, 0.25 - 0.125j]])
    shape = SHShape(coeffs, "tiny")
    path = tmp_path / "tiny.dat"
    io.write_anm(path, shape)
    np.testing.assert_array_equal(io.read_anm(path).coeffs, shape.coeffs)
