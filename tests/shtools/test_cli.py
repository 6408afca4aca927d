"""The ``shtools`` command line: info, convert, generate, render and its errors.

The command is run both as a subprocess (``python -m shtools.cli`` and the
installed ``shtools`` script), which is what a user sees, and in-process
through ``shtools.cli.main(argv)`` with capsys, which is faster. Inputs are
kept small (low mesh levels, coarse grids, a few hundred nodes) wherever the
test is not about them.
"""

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shtools import cli, io, template as templates
from shtools.massprops import quadrature_properties
from shtools.shape import Ellipsoid
from clicall import call_main
from pngfile import read_png
from vcctl_table import assert_printed

VOXEL = "1e-5"  # metres per voxel for Ottawa sand (0.01 mm)
OTTAWA = "Ottawa-sand-anm-20001.dat"
REQUIRED_INFO_KEYS = {"degree", "volume", "surface_area", "sphericity", "equivalent_diameter",
                      "principal_moments", "bounding_radius"}

# Small build settings for the conversions that are not about resolution.
SMALL = ["--mesh-level", "2", "--nodes", "150"]


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------

def run_cli(*args, cwd=None, timeout=120):
    """``python -m shtools.cli ARGS`` in a subprocess; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "shtools.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def call(capsys, *args):
    """``shtools.cli.main(ARGS)`` in-process; returns (exit status, stdout, stderr) (tests/clicall.py)."""
    return call_main(capsys, "shtools", cli.main, args)


def assert_one_line_error(status, err, *needles):
    """Exit status 2, no traceback, exactly one non-empty stderr line naming each needle."""
    assert status == 2, f"exit status {status}, expected 2; stderr: {err!r}"
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected exactly one line on stderr, got {len(lines)}:\n{err}"
    for needle in needles:
        assert str(needle) in lines[0], f"{needle!r} not named in the error line {lines[0]!r}"
    return lines[0]


def write(path, text):
    path.write_text(text)
    return path


def hidden_files(folder):
    return sorted(p.name for p in Path(folder).rglob("*") if p.name.startswith("."))


@pytest.fixture(scope="module")
def ottawa(vcctl_dir):
    path = vcctl_dir / OTTAWA
    if not path.is_file():
        pytest.fail(f"VCCTL data file {path} is missing", pytrace=False)
    return path


@pytest.fixture
def ellipsoid_spec(tmp_path):
    return write(tmp_path / "ell.toml", 'shape = "ellipsoid"\nsemi_axes = [2.5, 2.5, 5.0]\nunit = 1e-3\n')


@pytest.fixture
def nonstar_file(tmp_path):
    """A_00 small, A_20 large: r = (1 + 5 sqrt(5) P_2(cos theta)) / sqrt(4 pi) < 0 near the equator."""
    return write(tmp_path / "nonstar.anm",
                 "   0    0   1.0  0.0\n"
                 "   2    2   0.0  0.0\n   2    1   0.0  0.0\n   2    0   5.0  0.0\n"
                 "   2   -1   0.0  0.0\n   2   -2   0.0  0.0\n")


@pytest.fixture
def families():
    """shtools.families, written concurrently by another helper; fail clearly if it is absent."""
    try:
        from shtools import families as module
    except ImportError as error:
        pytest.fail(f"shtools.families is not available ({error}); `shtools generate --sphericity` "
                    "depends on it", pytrace=False)
    if not hasattr(module, "generate"):
        pytest.fail("shtools.families has no generate(sphericity, degree, seed, diameter=...)", pytrace=False)
    return module


# --------------------------------------------------------------------------
# entry points
# --------------------------------------------------------------------------

def test_module_and_script_entry_points(tmp_path):
    source = Path(cli.__file__).read_text()
    assert 'if __name__ == "__main__"' in source
    result = run_cli("--version")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("shtools ")
    script = Path(sys.executable).parent / "shtools"
    assert script.is_file(), f"console script {script} is not installed"
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    for command in ("info", "convert", "generate", "render"):
        assert command in result.stdout


def test_no_command_is_a_usage_error(capsys):
    status, out, err = call(capsys)
    assert status == 2
    assert "Traceback" not in err


# --------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------

def test_info_json_reproduces_garboczi_table_20001(ottawa, geometry_table):
    """Subprocess, as a user runs it: one JSON object, SI units, the published row."""
    row = geometry_table[OTTAWA]
    assert row["Nnn"] == "16"
    result = run_cli("info", ottawa, "--unit", VOXEL, "--degree", row["Nnn"], "--json")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    text = result.stdout.strip()
    assert "\n" not in text, f"--json must print exactly one JSON object (one line), got:\n{result.stdout}"
    record, end = json.JSONDecoder().raw_decode(text)
    assert end == len(text), "text after the JSON object"
    assert isinstance(record, dict)
    assert REQUIRED_INFO_KEYS <= set(record), f"missing keys {REQUIRED_INFO_KEYS - set(record)}"
    assert record["degree"] == 16
    assert_printed(record["volume"] * 1e9, row["volume"], "volume (mm^3)")
    assert_printed(record["surface_area"] * 1e6, row["surf._area"], "surface area (mm^2)")
    assert_printed(1.0 / record["sphericity"], row["norm_surf_area"], "1/sphericity")
    assert_printed(record["equivalent_diameter"] * 1e3, row["Equiv._sph._diam."], "d_eq (mm)")


@pytest.mark.parametrize("name", ["Ottawa-sand-anm-20002.dat", "Ottawa-sand-anm-20097.dat"])
def test_info_json_reproduces_garboczi_table_others(name, vcctl_dir, geometry_table, capsys):
    row = geometry_table[name]
    status, out, err = call(capsys, "info", vcctl_dir / name, "--unit", VOXEL, "--degree", row["Nnn"], "--json")
    assert status == 0, err
    record = json.loads(out)
    assert record["degree"] == int(row["Nnn"])
    assert_printed(record["volume"] * 1e9, row["volume"], "volume (mm^3)")
    assert_printed(record["surface_area"] * 1e6, row["surf._area"], "surface area (mm^2)")
    assert_printed(1.0 / record["sphericity"], row["norm_surf_area"], "1/sphericity")
    assert_printed(record["equivalent_diameter"] * 1e3, row["Equiv._sph._diam."], "d_eq (mm)")


@pytest.mark.parametrize("name", ["Ottawa-sand-anm-20001.dat", "Ottawa-sand-anm-20002.dat",
                                  "Ottawa-sand-anm-20097.dat"])
def test_info_moments_and_bounding_radius_agree_with_table(name, vcctl_dir, geometry_table, capsys):
    """principal_moments (about the centroid) and bounding_radius against the table's
    Itrace and bounding box.

    Garboczi's Itrace matches the trace taken about the expansion origin (the
    README's recomputation), i.e. the centroid trace plus 2 V |c|^2; it is
    printed to 3 decimals.
    """
    row = geometry_table[name]
    status, out, err = call(capsys, "info", vcctl_dir / name, "--unit", VOXEL, "--degree", row["Nnn"], "--json")
    assert status == 0, err
    record = json.loads(out)
    moments = np.array(record["principal_moments"])
    assert moments.shape == (3,) and np.all(moments > 0) and np.all(np.diff(moments) >= 0)
    assert moments[0] + moments[1] >= moments[2] * (1 - 1e-12)  # triangle inequality of a body
    volume, radius = record["volume"], 0.5 * record["equivalent_diameter"]
    centroid = np.array(record.get("centroid", [0.0, 0.0, 0.0]))
    trace_origin = moments.sum() + 2.0 * volume * centroid @ centroid
    itrace = trace_origin / (3 * 0.4 * volume * radius**2)
    assert_printed(itrace, row["Itrace"], "Itrace")
    # the bounding box (mm, expansion frame) brackets the bounding radius about the centroid
    box = np.array([float(row[k]) for k in ("xlow", "xhi", "ylow", "yhi", "zlow", "zhi")]).reshape(3, 2) * 1e-3
    rel = box - centroid[:, None]
    farthest_extent = np.abs(rel).max()
    farthest_corner = np.linalg.norm(np.abs(rel).max(axis=1))
    assert farthest_extent - 1e-7 <= record["bounding_radius"] <= farthest_corner + 1e-7


def test_info_text_output_has_every_field(ottawa, capsys):
    status, out, err = call(capsys, "info", ottawa, "--unit", VOXEL, "--degree", "16")
    assert status == 0, err
    assert err == ""
    _, json_out, _ = call(capsys, "info", ottawa, "--unit", VOXEL, "--degree", "16", "--json")
    record = json.loads(json_out)
    rows = {}
    for line in out.splitlines():
        key, _, value = line.partition("  ")
        rows[key.strip()] = value.strip()
    for field in ("degree", "volume", "surface area", "sphericity", "equivalent diameter",
                  "principal moments", "bounding radius", "star-shaped"):
        assert field in rows, f"text output lacks {field!r}:\n{out}"
    assert "star-shaped" in out
    assert rows["star-shaped"] == "yes"
    assert rows["degree"] == "16"
    # the printed numbers are the JSON's, to the printed precision, in SI units
    assert float(rows["volume"].split()[0]) == pytest.approx(record["volume"], rel=1e-6)
    assert rows["volume"].endswith("m^3")
    assert float(rows["surface area"].split()[0]) == pytest.approx(record["surface_area"], rel=1e-6)
    assert float(rows["sphericity"]) == pytest.approx(record["sphericity"], abs=1e-6)
    assert float(rows["equivalent diameter"].split()[0]) == pytest.approx(record["equivalent_diameter"], rel=1e-6)
    assert float(rows["bounding radius"].split()[0]) == pytest.approx(record["bounding_radius"], rel=1e-6)
    printed = [float(v) for v in rows["principal moments"].split()[:3]]
    np.testing.assert_allclose(printed, record["principal_moments"], rtol=1e-6)


def test_info_full_degree_by_default(ottawa, capsys):
    status, out, err = call(capsys, "info", ottawa, "--unit", VOXEL, "--json")
    assert status == 0, err
    assert json.loads(out)["degree"] == 30


def test_info_unit_scales_lengths(ottawa, capsys):
    _, out_m, _ = call(capsys, "info", ottawa, "--unit", VOXEL, "--degree", "8", "--json")
    _, out_v, _ = call(capsys, "info", ottawa, "--degree", "8", "--json")
    metres, voxels = json.loads(out_m), json.loads(out_v)
    assert metres["volume"] == pytest.approx(voxels["volume"] * 1e-15, rel=1e-12)
    assert metres["surface_area"] == pytest.approx(voxels["surface_area"] * 1e-10, rel=1e-12)
    assert metres["sphericity"] == pytest.approx(voxels["sphericity"], rel=1e-12)
    np.testing.assert_allclose(metres["principal_moments"], np.array(voxels["principal_moments"]) * 1e-25,
                               rtol=1e-12)


def test_info_analytic_ellipsoid_spec(ellipsoid_spec):
    """Subprocess run from the spec's folder with a relative path."""
    a, b, c = 2.5e-3, 2.5e-3, 5.0e-3
    result = run_cli("info", ellipsoid_spec.name, "--json", cwd=ellipsoid_spec.parent)
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert REQUIRED_INFO_KEYS <= set(record)
    volume = 4.0 / 3.0 * math.pi * a * b * c
    assert record["volume"] == pytest.approx(volume, rel=1e-10)
    assert record["surface_area"] == pytest.approx(Ellipsoid(a, b, c).exact_surface_area(), rel=1e-10)
    assert record["equivalent_diameter"] == pytest.approx(2 * (a * b * c) ** (1 / 3), rel=1e-10)
    sphericity = math.pi ** (1 / 3) * (6 * volume) ** (2 / 3) / Ellipsoid(a, b, c).exact_surface_area()
    assert record["sphericity"] == pytest.approx(sphericity, rel=1e-10)
    expected = sorted(volume / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]))
    np.testing.assert_allclose(record["principal_moments"], expected, rtol=1e-10)
    assert record["bounding_radius"] == pytest.approx(c, rel=1e-9)


def test_info_analytic_spec_text_and_json_variant(tmp_path, capsys):
    spec = write(tmp_path / "ell.json", json.dumps({"shape": "ellipsoid", "semi_axes": [2.5, 2.5, 5.0],
                                                    "unit": 1e-3}))
    status, out, err = call(capsys, "info", spec)
    assert status == 0, err
    assert "star-shaped" in out and "analytic" in out
    status, out, err = call(capsys, "info", spec, "--json")
    assert json.loads(out)["volume"] == pytest.approx(4 / 3 * math.pi * 2.5e-3 * 2.5e-3 * 5e-3, rel=1e-10)
    # --degree fits an expansion of that degree to the analytic body
    status, out, err = call(capsys, "info", spec, "--json", "--degree", "8")
    assert status == 0, err
    record = json.loads(out)
    assert record["degree"] == 8
    assert record["volume"] == pytest.approx(4 / 3 * math.pi * 2.5e-3 * 2.5e-3 * 5e-3, rel=1e-3)


def test_info_of_a_saved_template(converted, capsys):
    folder, diameter, _ = converted
    path = folder / (Path(OTTAWA).stem + ".h5")
    status, out, err = call(capsys, "info", path, "--json")
    assert status == 0, err
    record = json.loads(out)
    assert REQUIRED_INFO_KEYS <= set(record)
    assert record["equivalent_diameter"] == pytest.approx(diameter, rel=1e-9)
    assert record["degree"] == 8


# --------------------------------------------------------------------------
# convert
# --------------------------------------------------------------------------

CONVERT_DIAMETER = 0.004
CONVERT_SPACING = 4e-4  # 10 cells across the diameter
CONVERT_NODES = 150
CONVERT_LEVEL = 2


@pytest.fixture(scope="module")
def converted(ottawa, tmp_path_factory):
    """One full conversion (all formats) of Ottawa 20001 at degree 8, reused by several tests."""
    folder = tmp_path_factory.mktemp("convert") / "out"  # not there yet: convert makes it
    result = run_cli("convert", ottawa, "--unit", VOXEL, "--degree", "8", "--out", folder,
                     "--diameter", CONVERT_DIAMETER, "--mesh-level", CONVERT_LEVEL,
                     "--spacing", CONVERT_SPACING, "--nodes", CONVERT_NODES)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    return folder, CONVERT_DIAMETER, result.stdout


def test_convert_writes_every_format(converted):
    folder, _, stdout = converted
    stem = Path(OTTAWA).stem
    for suffix in ("h5", "stl", "ply", "obj", "vtp"):
        path = folder / f"{stem}.{suffix}"
        assert path.is_file() and path.stat().st_size > 0, f"{path} not written"
        assert str(path) in stdout, f"{path} not listed in the output"


def test_convert_leaves_no_temporary_files(converted):
    folder, _, _ = converted
    assert hidden_files(folder) == []
    assert not any(p.suffix == ".tmp" or ".tmp." in p.name for p in folder.iterdir())


def test_convert_template_reloads_with_requested_build(converted):
    folder, diameter, _ = converted
    template = templates.load(folder / (Path(OTTAWA).stem + ".h5"))
    assert template.equivalent_diameter == pytest.approx(diameter, rel=1e-9)
    assert len(template.nodes) == CONVERT_NODES
    assert len(template.node_areas) == CONVERT_NODES
    assert template.grid.spacing == pytest.approx(CONVERT_SPACING, rel=1e-12)
    assert template.degree == 8
    assert template.node_areas.sum() == pytest.approx(template.surface_area, rel=1e-9)
    assert len(template.vertices) == 10 * 4**CONVERT_LEVEL + 2
    # the sidecar summary agrees with the template
    summary = json.loads((folder / (Path(OTTAWA).stem + ".json")).read_text())
    assert summary["content_hash"] == template.content_hash
    assert summary["nodes"] == CONVERT_NODES
    assert summary["grid_spacing"] == pytest.approx(CONVERT_SPACING, rel=1e-12)


def test_convert_meshes_reload(converted):
    import pyvista as pv
    import trimesh

    folder, diameter, _ = converted
    stem = Path(OTTAWA).stem
    template = templates.load(folder / f"{stem}.h5")
    vertices, faces = 10 * 4**CONVERT_LEVEL + 2, 20 * 4**CONVERT_LEVEL
    volume = math.pi / 6 * diameter**3
    for suffix in ("stl", "ply", "obj"):
        mesh = trimesh.load(folder / f"{stem}.{suffix}", force="mesh")
        assert len(mesh.faces) == faces, suffix
        assert len(mesh.vertices) == vertices, suffix  # STL is re-merged on load
        assert mesh.is_watertight, suffix
        # a level-2 mesh of a degree-8 body is inscribed: a little less than the exact volume
        assert 0.85 * volume < mesh.volume < volume, suffix
        # STL and PLY hold float32; trimesh writes OBJ with 8 fixed decimals (5e-9 m)
        atol = 5.01e-9 if suffix == "obj" else 1e-7 * diameter
        np.testing.assert_allclose(np.sort(mesh.vertices, axis=0), np.sort(template.vertices, axis=0),
                                   rtol=0, atol=atol)
    vtp = pv.read(folder / f"{stem}.vtp")
    assert vtp.n_points == vertices and vtp.n_cells == faces
    np.testing.assert_allclose(vtp.points, template.vertices, rtol=0, atol=1e-9 * diameter)


def test_convert_only_requested_formats_with_cells_per_diameter(ottawa, tmp_path, capsys):
    folder = tmp_path / "subset"
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--degree", "6", "--out", folder,
                            "--formats", "stl,h5", "--cells-per-diameter", "8", "--mesh-level", "1",
                            "--nodes", "60")
    assert status == 0, err
    stem = Path(OTTAWA).stem
    names = sorted(p.name for p in folder.iterdir())
    assert f"{stem}.stl" in names and f"{stem}.h5" in names
    for other in ("ply", "obj", "vtp", "vti"):
        assert not any(n.endswith("." + other) for n in names), f"unrequested .{other} written: {names}"
    # apart from the two formats only the JSON summary may be there
    assert set(names) <= {f"{stem}.stl", f"{stem}.h5", f"{stem}.json"}, names
    assert hidden_files(folder) == []
    template = templates.load(folder / f"{stem}.h5")
    assert len(template.nodes) == 60
    assert template.grid.spacing == pytest.approx(template.equivalent_diameter / 8, rel=1e-12)
    # no --diameter: the size is the file's, in metres via --unit
    expected = quadrature_properties(io.read_anm(ottawa, unit=1e-5).truncated(6)).equivalent_diameter
    assert template.equivalent_diameter == pytest.approx(expected, rel=1e-9)


def test_convert_into_existing_folder(ottawa, tmp_path, capsys):
    folder = tmp_path / "existing"
    folder.mkdir()
    (folder / "keep.txt").write_text("unrelated")
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--degree", "4", "--out", folder,
                            "--formats", "ply", "--mesh-level", "1", "--nodes", "40", "--cells-per-diameter", "6")
    assert status == 0, err
    assert (folder / "keep.txt").read_text() == "unrelated"
    assert (folder / (Path(OTTAWA).stem + ".ply")).is_file()
    assert not (folder / (Path(OTTAWA).stem + ".h5")).exists()


# --------------------------------------------------------------------------
# generate
# --------------------------------------------------------------------------

def test_generate_sphericity_hits_target_and_is_reproducible(families, tmp_path):
    first, again, other = tmp_path / "a.anm", tmp_path / "b.anm", tmp_path / "c.anm"
    result = run_cli("generate", "--sphericity", "0.85", "--degree", "6", "--seed", "7", "--out", first)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    shape = io.read_anm(first)
    assert shape.degree == 6
    props = quadrature_properties(shape)
    assert abs(props.sphericity - 0.85) <= 0.002
    assert props.equivalent_diameter == pytest.approx(0.004, rel=1e-6)  # the default diameter
    shape.check_star_shaped()
    result = run_cli("generate", "--sphericity", "0.85", "--degree", "6", "--seed", "7", "--out", again)
    assert result.returncode == 0, result.stderr
    assert first.read_bytes() == again.read_bytes(), "same seed must give identical file bytes"
    result = run_cli("generate", "--sphericity", "0.85", "--degree", "6", "--seed", "8", "--out", other)
    assert result.returncode == 0, result.stderr
    assert hashlib.sha256(other.read_bytes()).digest() != hashlib.sha256(first.read_bytes()).digest()
    assert hidden_files(tmp_path) == []


@pytest.mark.parametrize("target, degree, diameter", [(0.95, 3, "0.002"), (0.80, 10, "0.004")])
def test_generate_sphericity_in_process(families, target, degree, diameter, tmp_path, capsys):
    out = tmp_path / "g.anm"
    status, stdout, err = call(capsys, "generate", "--sphericity", target, "--degree", degree, "--seed", "3",
                               "--diameter", diameter, "--out", out)
    assert status == 0, err
    shape = io.read_anm(out)
    assert shape.degree == degree
    props = quadrature_properties(shape)
    assert abs(props.sphericity - target) <= 0.002
    assert props.equivalent_diameter == pytest.approx(float(diameter), rel=1e-6)
    # the file holds exactly the library's shape (lossless round trip)
    expected, _ = families.generate(target, degree, 3, diameter=float(diameter))
    np.testing.assert_array_equal(shape.coeffs, expected.coeffs)


def test_generate_default_seed_is_deterministic(families, tmp_path, capsys):
    a, b = tmp_path / "a.anm", tmp_path / "b.anm"
    for out in (a, b):
        status, _, err = call(capsys, "generate", "--sphericity", "0.9", "--degree", "4", "--out", out)
        assert status == 0, err
    assert a.read_bytes() == b.read_bytes()


def test_generate_ellipsoid(tmp_path, capsys):
    a, b, c = 1e-3, 1.5e-3, 2e-3
    out = tmp_path / "ell.anm"
    status, stdout, err = call(capsys, "generate", "--ellipsoid", a, b, c, "--degree", "8", "--out", out)
    assert status == 0, err
    shape = io.read_anm(out)
    assert shape.degree == 8
    expected, _ = Ellipsoid(a, b, c).to_sh(8)
    np.testing.assert_array_equal(shape.coeffs, expected.coeffs)
    props = quadrature_properties(shape)
    assert props.volume == pytest.approx(4 / 3 * math.pi * a * b * c, rel=2e-3)
    exact = Ellipsoid(a, b, c)
    assert props.sphericity == pytest.approx(
        math.pi ** (1 / 3) * (6 * exact.exact_volume()) ** (2 / 3) / exact.exact_surface_area(), abs=2e-3)
    # deterministic bytes
    again = tmp_path / "ell2.anm"
    status, _, err = call(capsys, "generate", "--ellipsoid", a, b, c, "--degree", "8", "--out", again)
    assert status == 0, err
    assert out.read_bytes() == again.read_bytes()
    assert hidden_files(tmp_path) == []


def test_generated_file_feeds_info(tmp_path, capsys):
    out = tmp_path / "ell.anm"
    status, _, err = call(capsys, "generate", "--ellipsoid", "1e-3", "1e-3", "1e-3", "--degree", "2", "--out", out)
    assert status == 0, err
    status, stdout, err = call(capsys, "info", out, "--json")
    assert status == 0, err
    record = json.loads(stdout)
    assert record["degree"] == 2
    assert record["equivalent_diameter"] == pytest.approx(2e-3, rel=1e-9)
    assert record["sphericity"] == pytest.approx(1.0, abs=1e-9)


# --------------------------------------------------------------------------
# render
# --------------------------------------------------------------------------

def assert_png(path):
    pixels = read_png(path)
    height, width = pixels.shape[:2]
    assert 200 <= width <= 5000 and 100 <= height <= 5000, (width, height)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 16, "image is (nearly) blank"
    return width, height


def test_render_anm_file_subprocess(ottawa, tmp_path):
    out = tmp_path / "ottawa.png"
    result = run_cli("render", ottawa, "--unit", VOXEL, "--degree", "8", "--nodes", "200",
                     "--cells-per-diameter", "10", "--out", out)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert_png(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ottawa.png"]


def test_render_saved_template_in_process(converted, tmp_path, capsys):
    folder, _, _ = converted
    out = tmp_path / "template.png"
    status, stdout, err = call(capsys, "render", folder / (Path(OTTAWA).stem + ".h5"), "--out", out)
    assert status == 0, err
    assert_png(out)
    assert hidden_files(tmp_path) == []


# --------------------------------------------------------------------------
# errors: status 2, one line, no traceback
# --------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["info", "convert", "render"])
def test_missing_file(command, tmp_path, capsys):
    missing = tmp_path / "no-such-shape.anm"
    extra = {"info": [], "convert": ["--out", tmp_path / "out"], "render": ["--out", tmp_path / "x.png"]}[command]
    status, out, err = call(capsys, command, missing, *extra)
    assert_one_line_error(status, err, "no-such-shape.anm")
    assert not (tmp_path / "out").exists() and not (tmp_path / "x.png").exists()


def test_missing_file_subprocess(tmp_path):
    result = run_cli("info", "no-such-shape.anm", cwd=tmp_path)
    assert_one_line_error(result.returncode, result.stderr, "no-such-shape.anm")
    assert result.stdout == ""


MALFORMED = {
    # name: (text, line the error must name)
    "columns": ("   0    0   1.0  0.0\n   1    1   0.0  0.0\n   1    0   0.5\n   1   -1  -0.0  0.0\n", 3),
    "number": ("# header\n   0    0   1.0  0.0\n   1    1   oops 0.0\n   1    0   0 0\n   1   -1  0 0\n", 3),
    "integer": ("   0    0   1.0  0.0\n   1.5  0   0.2  0.0\n", 2),
    "reality": ("   0    0   1.0  0.0\n   1    1   0.1  0.2\n   1    0   0.0  0.0\n   1   -1   0.1  0.2\n", 4),
    "m_gt_n": ("   0    0   1.0  0.0\n\n   1    2   0.1  0.0\n", 3),
    "duplicate": ("   0    0   1.0  0.0\n   0    0   1.0  0.0\n", 2),
}


@pytest.mark.parametrize("kind", sorted(MALFORMED))
def test_malformed_anm_names_the_line(kind, tmp_path, capsys):
    text, line = MALFORMED[kind]
    path = write(tmp_path / f"bad-{kind}.anm", text)
    status, out, err = call(capsys, "info", path)
    assert_one_line_error(status, err, f"bad-{kind}.anm:{line}")
    assert out == ""


def test_malformed_anm_subprocess(tmp_path):
    path = write(tmp_path / "bad.anm", "   0    0   1.0  0.0\n   1    1   1e  0.0\n")
    result = run_cli("convert", path, "--out", tmp_path / "out")
    assert_one_line_error(result.returncode, result.stderr, "bad.anm:2")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, needle", [("", "no coefficients"), ("# only a comment\n", "no coefficients"),
                                          ("   1    0   1.0  0.0\n", "A_00")])
def test_anm_without_coefficients(text, needle, tmp_path, capsys):
    path = write(tmp_path / "empty.anm", text)
    status, out, err = call(capsys, "info", path)
    assert_one_line_error(status, err, "empty.anm", needle)


def test_binary_file(tmp_path, capsys):
    path = tmp_path / "binary.anm"
    path.write_bytes(bytes(range(256)) * 4)
    status, out, err = call(capsys, "info", path)
    assert_one_line_error(status, err, "binary.anm")


def test_malformed_spec(tmp_path, capsys):
    path = write(tmp_path / "bad.toml", 'shape = "ellipsoid"\nsemi_axes = [1, 2\n')
    status, out, err = call(capsys, "info", path)
    assert_one_line_error(status, err, "bad.toml")
    path = write(tmp_path / "neg.toml", 'shape = "ellipsoid"\nsemi_axes = [1, -2, 3]\n')
    status, out, err = call(capsys, "info", path)
    assert_one_line_error(status, err, "neg.toml", "semi_axes")


@pytest.mark.parametrize("command", ["info", "convert", "render"])
def test_not_star_shaped(command, nonstar_file, tmp_path, capsys):
    extra = {"info": [], "convert": ["--out", tmp_path / "out"], "render": ["--out", tmp_path / "x.png"]}[command]
    status, out, err = call(capsys, command, nonstar_file, *extra)
    line = assert_one_line_error(status, err, "nonstar", "star-shaped")
    assert not (tmp_path / "out").exists() and not (tmp_path / "x.png").exists()
    assert line.count("\n") == 0


def test_not_star_shaped_subprocess(nonstar_file):
    result = run_cli("info", nonstar_file, "--json")
    assert_one_line_error(result.returncode, result.stderr, "nonstar", "star-shaped")
    assert result.stdout == ""


@pytest.mark.parametrize("command", ["info", "convert", "render"])
def test_degree_above_file_degree(command, ottawa, tmp_path, capsys):
    extra = {"info": [], "convert": ["--out", tmp_path / "out"], "render": ["--out", tmp_path / "x.png"]}[command]
    status, out, err = call(capsys, command, ottawa, "--unit", VOXEL, "--degree", "31", *extra)
    assert_one_line_error(status, err, "--degree", "31", "30")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("formats, needle", [("stl,xyz", "xyz"), ("STL,png", "png"), ("", "--formats"),
                                             ("stl;ply", "stl;ply")])
def test_unknown_format(formats, needle, ottawa, tmp_path, capsys):
    folder = tmp_path / "out"
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--out", folder, "--formats", formats)
    assert_one_line_error(status, err, "--formats", needle)
    assert not folder.exists(), "nothing may be written when --formats is bad"


@pytest.mark.parametrize("value", ["abc", "-1", "0", "nan", "inf"])
def test_bad_unit(value, ottawa, capsys):
    status, out, err = call(capsys, "info", ottawa, "--unit", value)
    assert_one_line_error(status, err, "--unit")


def test_bad_unit_subprocess(ottawa):
    result = run_cli("info", ottawa, "--unit", "0.01mm")
    assert_one_line_error(result.returncode, result.stderr, "--unit")


@pytest.mark.parametrize("command, value", [("convert", "0"), ("convert", "-5"), ("convert", "1.5"),
                                            ("convert", "many"), ("render", "0")])
def test_bad_nodes(command, value, ottawa, tmp_path, capsys):
    out = tmp_path / ("out" if command == "convert" else "x.png")
    status, stdout, err = call(capsys, command, ottawa, "--unit", VOXEL, "--out", out, "--nodes", value)
    assert_one_line_error(status, err, "--nodes")
    assert not out.exists()


def test_nodes_beyond_what_the_mesh_can_carry(ottawa, tmp_path, capsys):
    """--nodes larger than the node mesh has faces: an input error naming --nodes, not a crash."""
    folder = tmp_path / "out"
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--degree", "4", "--out", folder,
                            "--mesh-level", "1", "--cells-per-diameter", "6", "--nodes", "10000000")
    line = assert_one_line_error(status, err)
    assert "--nodes" in line or "node count" in line, line
    assert not folder.exists() or not any(folder.iterdir())


def test_mesh_level_out_of_range(ottawa, tmp_path, capsys):
    folder = tmp_path / "out"
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--degree", "4", "--out", folder,
                            "--mesh-level", "12", "--cells-per-diameter", "6", "--nodes", "20")
    line = assert_one_line_error(status, err, "12")
    assert "--mesh-level" in line or "mesh level" in line, line
    assert not folder.exists() or not any(folder.iterdir())


def test_spacing_with_cells_per_diameter(ottawa, tmp_path, capsys):
    folder = tmp_path / "out"
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--out", folder,
                            "--spacing", "1e-4", "--cells-per-diameter", "20")
    assert_one_line_error(status, err, "--spacing", "--cells-per-diameter")
    assert not folder.exists()


def test_convert_out_is_a_regular_file(ottawa, tmp_path, capsys):
    target = write(tmp_path / "results.txt", "precious\n")
    status, out, err = call(capsys, "convert", ottawa, "--unit", VOXEL, "--degree", "4", "--out", target,
                            *SMALL)
    assert_one_line_error(status, err, "--out", "results.txt")
    assert target.read_text() == "precious\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.txt"]


def test_convert_out_is_a_regular_file_subprocess(ottawa, tmp_path):
    target = write(tmp_path / "results.txt", "precious\n")
    result = run_cli("convert", ottawa, "--unit", VOXEL, "--out", target)
    assert_one_line_error(result.returncode, result.stderr, "--out", "results.txt")
    assert target.read_text() == "precious\n"


@pytest.mark.parametrize("command", ["render", "generate"])
def test_out_in_missing_folder_names_the_given_path(command, ottawa, tmp_path, capsys):
    """An --out whose folder does not exist: the error names the path the user gave
    (or the option), not a hidden temporary file the user never typed."""
    out = tmp_path / "no-such-folder" / ("picture.png" if command == "render" else "shape.anm")
    if command == "render":
        argv = ["render", ottawa, "--unit", VOXEL, "--degree", "4", "--nodes", "40",
                "--cells-per-diameter", "6", "--out", out]
    else:
        argv = ["generate", "--ellipsoid", "1e-3", "1e-3", "2e-3", "--degree", "2", "--out", out]
    status, stdout, err = call(capsys, *argv)
    line = assert_one_line_error(status, err)
    assert str(out) in line or "--out" in line, f"the error does not name {out} or --out: {line!r}"
    assert not out.parent.exists()


def test_template_rejects_unit_and_degree(converted, capsys):
    folder, _, _ = converted
    path = folder / (Path(OTTAWA).stem + ".h5")
    for option in (["--unit", "2"], ["--degree", "4"]):
        status, out, err = call(capsys, "info", path, *option)
        assert_one_line_error(status, err, option[0])


def test_convert_rejects_a_template(converted, tmp_path, capsys):
    folder, _, _ = converted
    path = folder / (Path(OTTAWA).stem + ".h5")
    status, out, err = call(capsys, "convert", path, "--out", tmp_path / "again")
    assert_one_line_error(status, err, path.name)


def test_corrupt_template(tmp_path, capsys):
    path = tmp_path / "broken.h5"
    path.write_bytes(b"not an hdf5 file at all")
    status, out, err = call(capsys, "info", path)
    assert_one_line_error(status, err, "broken.h5")


@pytest.mark.parametrize("argv, needles", [
    (["--degree", "4"], ["--sphericity", "--ellipsoid"]),
    (["--degree", "4", "--sphericity", "0.9", "--ellipsoid", "1", "1", "1"], ["--sphericity", "--ellipsoid"]),
    (["--degree", "4", "--ellipsoid", "1", "1", "1", "--seed", "3"], ["--seed"]),
    (["--degree", "4", "--ellipsoid", "1", "0", "1"], ["--ellipsoid"]),
    (["--degree", "-1", "--ellipsoid", "1", "1", "1"], ["--degree"]),
    (["--degree", "4", "--sphericity", "0.9", "--seed", "-2"], ["--seed"]),
], ids=["neither-shape", "both-shapes", "seed-with-ellipsoid", "zero-semi-axis", "negative-degree",
        "negative-seed"])
def test_generate_bad_options(argv, needles, tmp_path, capsys):
    out = tmp_path / "g.anm"
    status, stdout, err = call(capsys, "generate", *argv, "--out", out)
    assert_one_line_error(status, err, *needles)
    assert not out.exists()


@pytest.mark.parametrize("argv, needle", [
    (["--sphericity", "1.5", "--degree", "4"], "sphericity"),
    (["--sphericity", "0.9", "--degree", "1"], "degree"),
], ids=["sphericity-above-1", "degree-1"])
def test_generate_unreachable_request(families, argv, needle, tmp_path):
    """A sphericity outside (0, 1] or a degree too low for S < 1: an input error, not a crash."""
    out = tmp_path / "g.anm"
    result = run_cli("generate", *argv, "--out", out)
    assert_one_line_error(result.returncode, result.stderr, needle)
    assert not out.exists()


def test_convert_creates_nested_output_folders(tmp_path):
    """--out of convert is a folder; missing parents are created (the README's main job relies on it)."""
    from shtools.cli import main

    spec = tmp_path / "s.toml"
    spec.write_text('shape = "sphere"\nradius = 0.002\n')
    out = tmp_path / "a" / "b" / "c"
    assert main(["convert", str(spec), "--out", str(out), "--nodes", "50", "--formats", "h5"]) == 0
    assert (out / "s.h5").is_file()


def test_convert_keeps_dots_in_shape_names(tmp_path):
    """A shape named N05_S0.85 gives N05_S0.85.h5, not N05_S0.h5."""
    from shtools.cli import main

    spec = tmp_path / "N05_S0.85.toml"
    spec.write_text('shape = "sphere"\nradius = 0.002\n')
    assert main(["convert", str(spec), "--out", str(tmp_path / "o"), "--nodes", "50", "--formats", "h5,stl"]) == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["N05_S0.85.h5", "N05_S0.85.json", "N05_S0.85.stl"]
