"""Tests of shtools.families and of the shipped families in cases/shapes/."""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from shtools import families
from shtools.errors import ShapeError
from shtools.io import read_anm
from shtools.massprops import mesh_properties, quadrature_properties
from shtools.mesh import radial_mesh
from shtools.shape import FOUR_PI_SQRT

ROOT = Path(__file__).resolve().parents[2]
SHAPES = ROOT / "cases" / "shapes"


def _dense_min_radius_ratio(shape, n_theta=200):
    """min r / mean r on a grid much finer than the generator's own."""
    theta = (np.arange(n_theta) + 0.5) * np.pi / n_theta
    phi = np.arange(2 * n_theta) * np.pi / n_theta
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    return shape.radius(tt, pp).min() / (shape.coeffs[0, 0].real / FOUR_PI_SQRT)


@pytest.mark.parametrize("target, degree, seed", [(0.95, 4, 3), (0.85, 2, 11), (0.8, 10, 5), (0.77, 10, 2),
                                                  (0.85, 30, 1)])
def test_target_sphericity_met(target, degree, seed):
    shape, info = families.generate(target, degree, seed)
    props = quadrature_properties(shape)
    assert shape.degree == degree
    assert abs(props.sphericity - target) <= 1e-4
    assert info["sphericity"] == props.sphericity
    shape.check_star_shaped()
    assert _dense_min_radius_ratio(shape) > families.DEFAULT_MIN_RADIUS_FRACTION * 0.999
    # degree 1 stays empty, A_00 positive and real
    assert np.all(shape.coeffs[1] == 0)
    assert shape.coeffs[0, 0].imag == 0 and shape.coeffs[0, 0].real > 0


def test_sphericity_agrees_with_a_fine_mesh():
    """The fitted sphericity is a property of the body, not of the quadrature."""
    shape, _ = families.generate(0.8, 10, 5)
    mesh = mesh_properties(radial_mesh(shape, 6))
    assert abs(mesh.sphericity - 0.8) < 2e-4
    assert mesh.volume == pytest.approx(quadrature_properties(shape).volume, rel=1e-3)


def test_reproducible_bit_for_bit():
    first, info_first = families.generate(0.85, 10, 42)
    second, info_second = families.generate(0.85, 10, 42)
    assert first.coeffs.tobytes() == second.coeffs.tobytes()
    assert info_first == info_second


def test_different_seeds_give_different_shapes():
    a, _ = families.generate(0.85, 10, 1)
    b, _ = families.generate(0.85, 10, 2)
    relative = np.abs(a.coeffs[2:] - b.coeffs[2:]).max() / a.coeffs[0, 0].real
    assert relative > 1e-3
    assert abs(quadrature_properties(a).sphericity - quadrature_properties(b).sphericity) < 2e-4


@pytest.mark.parametrize("diameter", [0.004, 0.0123, 2.5e-5])
def test_equivalent_diameter(diameter):
    shape, info = families.generate(0.9, 6, 3, diameter=diameter)
    props = quadrature_properties(shape)
    assert props.equivalent_diameter == pytest.approx(diameter, rel=1e-9)
    assert info["equivalent_diameter"] == pytest.approx(diameter, rel=1e-9)
    assert props.volume == pytest.approx(np.pi / 6 * diameter**3, rel=1e-9)


def test_sphericity_one_is_the_exact_sphere():
    shape, info = families.generate(1.0, 10, 0, diameter=0.004)
    assert shape.degree == 0
    assert shape.coeffs[0, 0] == FOUR_PI_SQRT * 0.002
    assert quadrature_properties(shape).sphericity == pytest.approx(1.0, abs=1e-12)
    assert info["alpha"] == 0.0


def test_redraw_is_reproducible_and_recorded():
    # seed 1: the first degree-2 draw cannot reach S = 0.84 while star-shaped
    shape, info = families.generate(0.84, 2, 1)
    assert info["draw"] >= 1
    assert abs(info["sphericity"] - 0.84) <= 1e-4
    again, _ = families.generate(0.84, 2, 1)
    assert again.coeffs.tobytes() == shape.coeffs.tobytes()
    shape.check_star_shaped()


def test_impossible_target_raises_shape_error():
    with pytest.raises(ShapeError, match=r"no star-shaped draw .* in 3 draws from seed 0"):
        families.generate(0.6, 2, 0, max_draws=3)


@pytest.mark.parametrize("kwargs, message", [
    (dict(sphericity=0.0, degree=5, seed=0), r"\(0, 1\]"),
    (dict(sphericity=1.2, degree=5, seed=0), r"\(0, 1\]"),
    (dict(sphericity=float("nan"), degree=5, seed=0), r"\(0, 1\]"),
    (dict(sphericity="0.8", degree=5, seed=0), "number"),
    (dict(sphericity=0.8, degree=1, seed=0), "degree must be >= 2"),
    (dict(sphericity=0.8, degree=0, seed=0), "degree must be >= 2"),
    (dict(sphericity=0.8, degree=2.5, seed=0), "integer"),
    (dict(sphericity=1.0, degree=-1, seed=0), "degree must be >= 0"),
    (dict(sphericity=0.8, degree=500, seed=0), "maximum"),
    (dict(sphericity=0.8, degree=5, seed=-1), "non-negative integer"),
    (dict(sphericity=0.8, degree=5, seed=True), "non-negative integer"),
    (dict(sphericity=0.8, degree=5, seed=0, diameter=0.0), "diameter"),
    (dict(sphericity=0.8, degree=5, seed=0, tolerance=0.01), "tolerance"),
    (dict(sphericity=0.8, degree=5, seed=0, min_radius_fraction=1.0), "min_radius_fraction"),
    (dict(sphericity=0.8, degree=5, seed=0, slope=-1.0), "slope"),
    (dict(sphericity=0.8, degree=5, seed=0, max_draws=0), "max_draws"),
])
def test_invalid_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        families.generate(**kwargs)


def test_invalid_family_arguments():
    with pytest.raises(ValueError, match="must not be empty"):
        families.family_over_degree(0.85, [], 0)
    with pytest.raises(ValueError, match="must not repeat"):
        families.family_over_degree(0.85, [3, 3], 0)
    with pytest.raises(ValueError, match="degree must be >= 2"):
        families.family_over_degree(0.85, [1, 3], 0)
    with pytest.raises(ValueError, match="must not repeat"):
        families.family_over_sphericity([0.9, 0.9], 5, 0)
    with pytest.raises(ValueError, match=r"each sphericity must be in \(0, 1\]"):
        families.family_over_sphericity([0.9, 0.0], 5, 0)


def test_spectrum_follows_the_documented_slope():
    """Per-degree RMS of |A_nm| / A_00 over many draws falls as (n/2)^-slope."""
    rng = np.random.default_rng(2024)
    degree = 20
    power = np.zeros(degree + 1)
    draws = 300
    for _ in range(draws):
        c = families.draw_perturbation(rng, degree, slope=2.0)
        power += np.abs(c[:, 0]) ** 2 + 2 * np.sum(np.abs(c[:, 1:]) ** 2, axis=1)
    n = np.arange(2, degree + 1)
    rms = np.sqrt(power[2:] / draws / (2 * n + 1))
    assert power[1] == 0.0
    np.testing.assert_allclose(rms, (n / 2.0) ** -2.0, rtol=0.12)
    slope = np.polyfit(np.log(n), np.log(rms), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.05)


def test_draw_of_lower_degree_is_a_prefix():
    low = families.draw_perturbation(np.random.default_rng(9), 6)
    high = families.draw_perturbation(np.random.default_rng(9), 15)
    assert np.array_equal(low, high[:7, :7])


def _perturbation_ratio(shape):
    """A_nm / A_00 of the n >= 2 terms, which the families share up to one factor."""
    return shape.coeffs / shape.coeffs[0, 0].real


def test_degree_family_shares_the_base_draw():
    degrees = [2, 3, 5, 8]
    members = families.family_over_degree(0.85, degrees, 4)
    assert [shape.degree for shape, _ in members] == degrees
    assert len({info["draw"] for _, info in members}) == 1
    reference = _perturbation_ratio(members[-1][0])
    for shape, info in members:
        assert abs(quadrature_properties(shape).sphericity - 0.85) <= 1e-4
        assert info["equivalent_diameter"] == pytest.approx(0.004, rel=1e-9)
        ratio = _perturbation_ratio(shape)
        low = reference[2 : shape.degree + 1, : shape.degree + 1]
        mine = ratio[2:, :]
        factor = np.vdot(low, mine) / np.vdot(low, low)  # least-squares factor
        assert factor.real > 0 and abs(factor.imag) < 1e-12
        # one real factor maps every kept coefficient of the largest member onto this one
        np.testing.assert_allclose(mine, factor.real * low, rtol=1e-12, atol=1e-15)
        assert factor.real == pytest.approx(info["alpha"] / members[-1][1]["alpha"], rel=1e-12)
    # members differ: the amplitude needed for S = 0.85 falls as degrees are added
    alphas = [info["alpha"] for _, info in members]
    assert alphas == sorted(alphas, reverse=True)


def test_degree_family_member_equals_generate_when_first_draw_accepted():
    members = families.family_over_degree(0.85, [2, 6], 7)
    single, info = families.generate(0.85, 6, 7)
    assert members[1][1]["draw"] == 0 and info["draw"] == 0
    assert members[1][0].coeffs.tobytes() == single.coeffs.tobytes()


def test_sphericity_family_shares_the_base_draw():
    targets = [1.0, 0.95, 0.85, 0.78]
    members = families.family_over_sphericity(targets, 6, 3)
    assert members[0][0].degree == 0
    reference = _perturbation_ratio(members[-1][0])[2:]
    previous = 0.0
    for (shape, info), target in zip(members[1:], targets[1:]):
        assert shape.degree == 6
        assert abs(quadrature_properties(shape).sphericity - target) <= 1e-4
        factor = info["alpha"] / members[-1][1]["alpha"]
        np.testing.assert_allclose(_perturbation_ratio(shape)[2:], factor * reference, rtol=1e-12, atol=1e-15)
        assert info["alpha"] > previous
        previous = info["alpha"]


# ----------------------------------------------------------------- shipped files

def _shipped_rows():
    with open(SHAPES / "families.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def test_shipped_table_lists_every_file():
    rows = _shipped_rows()
    assert list(rows[0]) == ["file", "family", "degree", "target_sphericity", "sphericity", "volume_m3",
                             "equivalent_diameter_m", "surface_area_m2", "seed"]
    listed = {row["file"] for row in rows}
    # the synthetic families' folders (the real particle's series in their own folders have their own table)
    on_disk = {str(path.relative_to(SHAPES)) for folder in ("sphericity", "degree")
               for path in (SHAPES / folder).rglob("*.anm")}
    assert listed == on_disk
    sphericity = sorted(float(r["target_sphericity"]) for r in rows if r["family"] == "sphericity")
    assert sphericity == [0.77, 0.8, 0.85, 0.9, 0.95, 1.0]
    degree = sorted(int(r["degree"]) for r in rows if r["family"] == "degree")
    assert degree == [2, 3, 5, 10, 20, 30]


@pytest.mark.parametrize("row", _shipped_rows(), ids=lambda row: row["file"])
def test_shipped_file_reproduces_its_row(row):
    path = SHAPES / row["file"]
    shape = read_anm(path)
    props = quadrature_properties(shape)
    assert shape.degree == int(row["degree"])
    assert props.sphericity == pytest.approx(float(row["sphericity"]), rel=1e-9)
    assert props.volume == pytest.approx(float(row["volume_m3"]), rel=1e-9)
    assert props.surface_area == pytest.approx(float(row["surface_area_m2"]), rel=1e-9)
    assert props.equivalent_diameter == pytest.approx(float(row["equivalent_diameter_m"]), rel=1e-9)
    assert props.equivalent_diameter == pytest.approx(0.004, rel=1e-9)
    assert abs(props.sphericity - float(row["target_sphericity"])) <= 0.002
    shape.check_star_shaped()
    header = [line for line in path.read_text().splitlines() if line.startswith("#")]
    text = "\n".join(header)
    assert f"seed={row['seed']}" in text and "diameter=0.004" in text
    assert f"target sphericity {float(row['target_sphericity'])!r}" in text


def test_shipped_files_match_the_generator():
    """Rerunning the generator's build step reproduces the shipped coefficients."""
    spec = importlib.util.spec_from_file_location("make_families", SHAPES / "make_families.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    built = module.build()
    assert len(built) == len(_shipped_rows())
    for _, folder, name, shape, _ in built:
        shipped = read_anm(SHAPES / folder / name)
        assert shipped.degree == shape.degree
        np.testing.assert_allclose(shipped.coeffs, shape.coeffs, rtol=0, atol=1e-12 * shape.coeffs[0, 0].real)
