"""The shape families of one real particle (cases/shapes/<particle>/, Figs. 4 and 5 of the paper).

The shipped files are measured here independently of the table that ships with them; the library
(shtools.families.scaled_to_sphericity, truncated) and the command line (shtools generate --from)
must reproduce them. Everything is quadrature on the SH surface (no meshes but one, no numba-heavy
builds), so the module runs in seconds.
"""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from shtools import cli, families
from shtools.io import read_anm
from shtools.massprops import quadrature_properties
from shtools.metrics import equivalent_diameter
from shtools.shape import SHShape
from clicall import call_main

ROOT = Path(__file__).resolve().parents[2]
SHAPES = ROOT / "cases" / "shapes"
SCRIPT = SHAPES / "make_real_families.py"
TOLERANCE = families.DEFAULT_TOLERANCE  # the stated sphericity tolerance of scaled_to_sphericity
# Two computations of the same coefficients (this process against the shipped file, made by the
# script, possibly on another machine): they may differ in the last bits of the sums behind the
# root finding, nothing more.
SAME = {"rtol": 1e-9, "atol": 0.0}


def _load_script():
    spec = importlib.util.spec_from_file_location("make_real_families", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def script():
    if not SCRIPT.is_file():
        pytest.fail(f"{SCRIPT} is missing", pytrace=False)
    return _load_script()


@pytest.fixture(scope="module")
def folder(script):
    return SHAPES / script.FOLDER


@pytest.fixture(scope="module")
def parent_path(script):
    return SHAPES / "vcctl" / script.PARENT


@pytest.fixture(scope="module")
def parent(script):
    return script.parent_shape()


@pytest.fixture(scope="module")
def table(folder):
    path = folder / "families.csv"
    if not path.is_file():
        pytest.fail(f"{path} is missing (run python cases/shapes/make_real_families.py)", pytrace=False)
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _rows(table, series):
    rows = [row for row in table if row["series"] == series]
    assert rows, f"no {series} rows in families.csv"
    return rows


def _relative(coeffs):
    """A_nm / A_00: the form of the body, whatever its size."""
    return coeffs / coeffs[0, 0].real


def _common_factor(member, reference):
    """The one factor c with member = c * reference (least squares), and the largest misfit relative
    to |member|."""
    a, b = member.ravel(), reference.ravel()
    c = np.vdot(b, a).real / np.vdot(b, b).real
    return c, float(np.max(np.abs(a - c * b)) / np.max(np.abs(a)))


# --------------------------------------------------------------------------
# the shipped files
# --------------------------------------------------------------------------

def test_table_lists_exactly_the_shipped_files(folder, table, script):
    listed = sorted(row["file"] for row in table)
    shipped = sorted(str(p.relative_to(folder)) for p in folder.glob("*/*.anm"))
    assert listed == shipped
    assert len(_rows(table, "sphericity")) == len(script.SPHERICITIES)
    assert len(_rows(table, "degree")) == len(script.DEGREES)


def test_sphericity_members_meet_their_targets(folder, table, parent, script):
    """Measured from each file: S_r within the tolerance of its target, d_eq 4 mm, and the form is
    the parent truncated at N = 10 with all n >= 1 terms times one factor k (that of the table)."""
    for row in _rows(table, "sphericity"):
        shape = read_anm(folder / row["file"])
        props = quadrature_properties(shape)
        target = float(row["target_sphericity"])
        assert abs(props.sphericity - target) <= TOLERANCE, row["file"]
        assert props.equivalent_diameter == pytest.approx(script.DIAMETER, rel=1e-12), row["file"]
        shape.check_star_shaped()
        if target == 1.0:
            assert shape.degree == 0 and float(row["factor"]) == 0.0
            continue
        assert shape.degree == script.SPHERICITY_DEGREE
        reference = _relative(parent.truncated(shape.degree).coeffs)
        member = _relative(shape.coeffs)
        reference[0, 0] = member[0, 0] = 0.0
        k, misfit = _common_factor(member, reference)
        assert misfit < 1e-12, f"{row['file']}: the n >= 1 terms are not one multiple of the parent's"
        assert k == pytest.approx(float(row["factor"]), rel=1e-12), row["file"]


def test_sphericity_series_spans_smoothed_to_exaggerated(table):
    """k grows as the target falls: below the parent's own S_r (k = 1) the terms are exaggerated."""
    rows = sorted(_rows(table, "sphericity"), key=lambda row: -float(row["target_sphericity"]))
    factors = [float(row["factor"]) for row in rows]
    assert factors == sorted(factors) and factors[0] == 0.0


def test_truncations_are_the_parent_times_one_factor(folder, table, parent, script):
    """Each degree member is the parent cut at N, every coefficient times one common factor: the
    one that gives d_eq = 4 mm (so A_nm / A_00 for n >= 1 are the parent's)."""
    for row in _rows(table, "degree"):
        shape = read_anm(folder / row["file"])
        degree = int(row["degree"])
        assert shape.degree == degree
        cut = parent.truncated(degree)
        c, misfit = _common_factor(shape.coeffs, cut.coeffs)
        assert misfit < 1e-14, f"{row['file']}: not one multiple of the parent's coefficients"
        assert c == pytest.approx(script.DIAMETER / float(equivalent_diameter(quadrature_properties(cut).volume)),
                                  rel=1e-12)
        np.testing.assert_allclose(_relative(shape.coeffs), _relative(cut.coeffs), rtol=0, atol=1e-15)


def test_table_reports_what_the_files_measure(folder, table):
    """The sphericity, volume, area and smallest radius in families.csv, measured again from the files
    (convexity, which needs a mesh, for one member)."""
    for row in table:
        shape = read_anm(folder / row["file"])
        props = quadrature_properties(shape)
        assert float(row["sphericity"]) == pytest.approx(props.sphericity, rel=1e-12), row["file"]
        assert float(row["volume_m3"]) == pytest.approx(props.volume, rel=1e-12), row["file"]
        assert float(row["surface_area_m2"]) == pytest.approx(props.surface_area, rel=1e-12), row["file"]
        assert int(row["degree"]) == shape.degree
        if row["series"] == "degree":
            assert float(row["min_radius_ratio"]) == pytest.approx(families.min_radius_ratio(shape), abs=1e-9)
    row = next(r for r in _rows(table, "degree") if int(r["degree"]) == 2)
    assert float(row["convexity"]) == pytest.approx(families.convexity(read_anm(folder / row["file"])), abs=1e-12)


def test_min_radius_ratio_is_not_a_sampled_overestimate(folder, table):
    """The table's smallest radius is at or below a dense sampling of the surface."""
    row = next(r for r in _rows(table, "degree") if int(r["degree"]) == 10)
    shape = read_anm(folder / row["file"])
    theta = (np.arange(300) + 0.5) * np.pi / 300
    phi = np.arange(600) * np.pi / 300
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    sampled = shape.radius(tt, pp).min() / (shape.coeffs[0, 0].real / np.sqrt(4 * np.pi))
    assert float(row["min_radius_ratio"]) <= sampled + 1e-12
    assert float(row["min_radius_ratio"]) == pytest.approx(sampled, abs=1e-3)


# --------------------------------------------------------------------------
# the library reproduces the shipped files
# --------------------------------------------------------------------------

def test_library_reproduces_shipped_members(folder, parent, script):
    coeffs, k = families.scaled_to_sphericity(parent, 0.85, script.SPHERICITY_DEGREE, diameter=script.DIAMETER)
    np.testing.assert_allclose(coeffs, read_anm(folder / "sphericity" / "S0.85_N10.anm").coeffs, **SAME)
    np.testing.assert_allclose(families.truncated(parent, 5, diameter=script.DIAMETER),
                               read_anm(folder / "degree" / "N05.anm").coeffs, **SAME)
    # an array works as well as an SHShape
    np.testing.assert_array_equal(families.truncated(np.array(parent.coeffs), 5), families.truncated(parent, 5))


def test_scaled_to_sphericity_factor_one_is_the_truncation(parent):
    """At k = 1 the body is the truncated particle as scanned: its own S_r gives k = 1."""
    own = quadrature_properties(parent.truncated(6)).sphericity
    coeffs, k = families.scaled_to_sphericity(parent, own, 6, diameter=2e-3)
    assert k == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(coeffs, families.truncated(parent, 6, diameter=2e-3), rtol=0,
                               atol=1e-7 * abs(coeffs[0, 0]))
    assert quadrature_properties(SHShape(coeffs, "member")).equivalent_diameter == pytest.approx(2e-3, rel=1e-12)


@pytest.mark.parametrize("target", [0.3, 1.2, 0.0, -0.5])
def test_unreachable_sphericity_is_a_clear_value_error(parent, target):
    with pytest.raises(ValueError, match="sphericity") as error:
        families.scaled_to_sphericity(parent, target)
    if target == 0.3:
        # names the lowest reachable sphericity, which is itself measured here
        lowest = float(str(error.value).split("the lowest is ")[1].split(",")[0])
        assert 0.3 < lowest < 1.0


@pytest.mark.parametrize("call, needle", [
    (lambda p: families.truncated(p, 40), "degree 40"),
    (lambda p: families.truncated(p, 5, diameter=0.0), "diameter"),
    (lambda p: families.scaled_to_sphericity(p, 0.9, degree=1), "degree 1"),
    (lambda p: families.scaled_to_sphericity(p, 0.9, degree=31), "degree 31"),
    (lambda p: families.scaled_to_sphericity(np.array([[1.0 + 0j]]), 0.9, degree=0), "degree 0"),
], ids=["truncate-above-parent", "zero-diameter", "degree-1", "degree-above-parent", "sphere-parent"])
def test_bad_library_arguments(parent, call, needle):
    with pytest.raises(ValueError, match=needle):
        call(parent)


# --------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------

def _call(capsys, *args):
    return call_main(capsys, "shtools", cli.main, args)


def _one_line_error(status, err, *needles):
    assert status == 2, f"exit status {status}; stderr {err!r}"
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for needle in needles:
        assert str(needle) in lines[0], f"{needle!r} not in {lines[0]!r}"


@pytest.mark.parametrize("option, shipped", [(["--sphericity", "0.85"], "sphericity/S0.85_N10.anm"),
                                             (["--truncate", "5"], "degree/N05.anm")])
def test_cli_round_trip(option, shipped, folder, parent_path, script, tmp_path, capsys):
    out = tmp_path / "member.anm"
    status, stdout, err = _call(capsys, "generate", "--from", parent_path, "--unit", repr(script.VOXEL), *option,
                                "-o", out)
    assert status == 0, err
    assert str(out) in stdout
    np.testing.assert_allclose(read_anm(out).coeffs, read_anm(folder / shipped).coeffs, **SAME)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["member.anm"]  # no temporary left


def test_cli_unit_does_not_change_the_member(parent_path, tmp_path, capsys):
    """Every member is rescaled to --diameter, so the file's unit only matters for the record."""
    a, b = tmp_path / "a.anm", tmp_path / "b.anm"
    for unit, out in (("1e-5", a), ("1", b)):
        status, _, err = _call(capsys, "generate", "--from", parent_path, "--unit", unit, "--truncate", "3",
                               "--diameter", "0.002", "-o", out)
        assert status == 0, err
    np.testing.assert_allclose(read_anm(a).coeffs, read_anm(b).coeffs, rtol=1e-12)
    assert quadrature_properties(read_anm(a)).equivalent_diameter == pytest.approx(0.002, rel=1e-12)


def test_cli_missing_file(tmp_path, capsys):
    out = tmp_path / "x.anm"
    status, _, err = _call(capsys, "generate", "--from", tmp_path / "no-such-particle.dat", "--sphericity", "0.85",
                           "-o", out)
    _one_line_error(status, err, "no-such-particle.dat")
    assert not out.exists()


def test_cli_unreadable_file(tmp_path, capsys):
    bad = tmp_path / "broken.dat"
    bad.write_text("   0    0   1.0  0.0\n   1    1   oops 0.0\n")
    status, _, err = _call(capsys, "generate", "--from", bad, "--truncate", "1", "-o", tmp_path / "x.anm")
    _one_line_error(status, err, "broken.dat", ":2")
    assert not (tmp_path / "x.anm").exists()


@pytest.mark.parametrize("value", ["0.3", "1.2"])
def test_cli_unreachable_sphericity(value, parent_path, tmp_path, capsys):
    out = tmp_path / "x.anm"
    status, _, err = _call(capsys, "generate", "--from", parent_path, "--sphericity", value, "-o", out)
    _one_line_error(status, err, parent_path.name, "sphericity", value)
    assert not out.exists()


@pytest.mark.parametrize("argv, needles", [
    (["--truncate", "5"], ["--truncate", "--from"]),
    (["--from", "{parent}"], ["--sphericity", "--truncate"]),
    (["--from", "{parent}", "--sphericity", "0.9", "--truncate", "5"], ["--sphericity", "--truncate"]),
    (["--from", "{parent}", "--truncate", "5", "--degree", "4"], ["--degree"]),
    (["--from", "{parent}", "--sphericity", "0.9", "--seed", "1"], ["--seed"]),
    (["--from", "{parent}", "--ellipsoid", "1", "1", "1"], ["--ellipsoid"]),
    (["--sphericity", "0.9", "--unit", "2"], ["--unit"]),
    (["--sphericity", "0.9"], ["--degree"]),
], ids=["truncate-alone", "from-alone", "from-both", "truncate-with-degree", "from-seed", "from-ellipsoid",
        "unit-without-from", "sphericity-without-degree"])
def test_cli_bad_option_combinations(argv, needles, parent_path, tmp_path, capsys):
    out = tmp_path / "x.anm"
    argv = [str(parent_path) if a == "{parent}" else a for a in argv]
    status, _, err = _call(capsys, "generate", *argv, "-o", out)
    _one_line_error(status, err, *needles)
    assert not out.exists()
