"""Case files: reading, defaults, overrides, every error class, round trips, fuzzing."""

import copy
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lsdem.case import (
    LOOSE_PACKING,
    Case,
    CaseError,
    Drum,
    LevelSetOptions,
    Material,
    OutputOptions,
    ParticleGroup,
    RunOptions,
    TimeOptions,
    Wall,
    case_from_dict,
    case_to_toml,
    load_case,
    loads_case,
    parse_override,
)

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "cases"
ANM = CASES / "shapes" / "sphericity" / "S0.85_N10.anm"


def minimal():
    return {"particles": [{"shape": "sphere", "count": 10, "equivalent_diameter": 0.004}]}


def full():
    """A valid case using every key."""
    return {
        "seed": 7,
        "run": {"deterministic": False, "threads": 2},
        "drum": {"radius": 0.1, "length": 0.05, "rpm": 30.0},
        "material": {
            "density": 2500.0,
            "youngs_modulus": 1e7,
            "poisson_ratio": 0.3,
            "damping_normal": 0.3,
            "damping_tangential": 0.3,
            "friction": 0.3,
            "rolling_friction": 0.002,
        },
        "particles": [
            {"shape": "sphere", "count": 100, "equivalent_diameter": 0.004},
            {
                "shape": str(ANM),
                "equivalent_diameter": 0.004,
                "positions": [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]],
                "velocities": [[0.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
                "angular_velocities": [[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]],
                "orientations": [[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0]],
            },
        ],
        "walls": [{"type": "plane", "point": [0.0, -0.05, 0.0], "normal": [0.0, 3.0, 0.0]}],
        "levelset": {"cells_per_diameter": 20, "nodes": 500},
        "time": {
            "dt": 1e-5,
            "gravity": [0.0, -9.81, 0.0],
            "settle": 0.5,
            "settle_mode": "energy",
            "settle_energy": 1e-8,
            "duration": 2.0,
        },
        "output": {"frame_interval": 0.02, "checkpoint_interval": 0.5, "checkpoints_kept": 2, "contacts": False},
    }


def write(tmp_path, text, name="demo.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def round_trip(case, tmp_path):
    path = write(tmp_path, case_to_toml(case), "resolved.toml")
    again = load_case(path)
    assert again == case
    assert case_from_dict(case.to_dict()) == case
    return again


# --------------------------------------------------------------------------- examples


def test_demo_small_loads():
    case = load_case(CASES / "demo_small.toml")
    assert case.drum == Drum(radius=0.04, length=0.02, rpm=30.0)
    assert case.material == Material()
    assert case.particles == (ParticleGroup(shape="sphere", count=300, equivalent_diameter=0.004),)
    assert case.time.settle == 0.5 and case.time.duration == 2.0
    assert case.output.frame_interval == 0.02
    assert case.seed == 1 and not case.seed_drawn
    assert case.n_particles == 300


def test_free_space_example_loads():
    case = load_case(CASES / "free_space_example.toml")
    assert case.drum is None
    assert case.time.gravity == (0.0, 0.0, 0.0)
    (group,) = case.particles
    assert group.count == 2 and group.explicit
    arrays = group.arrays()
    p, v = arrays["positions"], arrays["velocities"]
    assert p.shape == (2, 3) and v.shape == (2, 3)
    # head-on: the velocities point at each other along the line of centres
    gap = p[1] - p[0]
    assert (v[0] - v[1]) @ gap > 0
    assert abs(abs((v[0] - v[1]) @ gap) - math.dist(v[0], v[1]) * math.dist(p[0], p[1])) < 1e-15
    assert (arrays["orientations"] == [1, 0, 0, 0]).all()
    assert (arrays["angular_velocities"] == 0).all()


@pytest.mark.parametrize("name", ["demo_small.toml", "free_space_example.toml"])
def test_examples_round_trip(name, tmp_path):
    round_trip(load_case(CASES / name), tmp_path)


def test_case_module_does_not_import_numba():
    code = "import sys, lsdem.case; assert 'numba' not in sys.modules, 'numba imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


# --------------------------------------------------------------------------- defaults


def test_defaults_are_table_2_and_the_documented_ones():
    case = case_from_dict(minimal())
    m = case.material
    assert (m.density, m.youngs_modulus, m.poisson_ratio) == (2500.0, 1e7, 0.3)
    assert (m.damping_normal, m.damping_tangential, m.friction, m.rolling_friction) == (0.3, 0.3, 0.3, 0.002)
    assert case.levelset == LevelSetOptions(cells_per_diameter=30, nodes=1000)
    assert case.time == TimeOptions(
        dt="auto", gravity=(0.0, -9.81, 0.0), settle=1.0, settle_mode="time", settle_energy=1e-9, duration=5.0
    )
    assert case.time.auto_dt
    assert case.output == OutputOptions(frame_interval=0.05, checkpoint_interval=1.0, checkpoints_kept=3, contacts=True)
    assert case.run == RunOptions(deterministic=True, threads=0)
    assert case.drum is None and case.walls == ()


def test_missing_seed_is_drawn_and_recorded(tmp_path):
    seeds = set()
    for _ in range(4):
        case = case_from_dict(minimal())
        assert case.seed_drawn
        assert isinstance(case.seed, int) and 0 <= case.seed < 2**32
        seeds.add(case.seed)
        text = case_to_toml(case)
        assert f"seed = {case.seed}" in text
        again = round_trip(case, tmp_path)
        assert not again.seed_drawn and again.seed == case.seed
    assert len(seeds) > 1
    assert case.seed_sequence().entropy == case.seed


def test_full_case_reads_every_key(tmp_path):
    case = case_from_dict(full())
    assert case.seed == 7
    assert case.run == RunOptions(deterministic=False, threads=2)
    assert case.time.dt == 1e-5 and case.time.settle_mode == "energy" and case.time.settle_energy == 1e-8
    explicit = case.particles[1]
    assert explicit.shape == str(ANM) and explicit.shape_kind == "anm" and explicit.count == 2
    assert explicit.orientations[1] == (0.0, 1.0, 0.0, 0.0)  # normalised
    assert case.walls == (Wall(point=(0.0, -0.05, 0.0), normal=(0.0, 1.0, 0.0)),)
    assert case.particles[0].shape_kind == "sphere"
    round_trip(case, tmp_path)


def test_integers_are_accepted_for_numbers():
    data = minimal()
    data["drum"] = {"radius": 1, "length": 1, "rpm": 10}
    data["time"] = {"dt": 1, "gravity": [0, -10, 0]}
    case = case_from_dict(data)
    assert isinstance(case.drum.radius, float) and case.time.dt == 1.0 and isinstance(case.time.dt, float)
    assert case.time.gravity == (0.0, -10.0, 0.0)


def test_count_and_matching_positions_are_accepted():
    data = minimal()
    data["particles"][0] = {"shape": "sphere", "equivalent_diameter": 0.004, "count": 1, "positions": [[0, 0, 0]]}
    assert case_from_dict(data).particles[0].count == 1


# --------------------------------------------------------------------------- derived helpers


def test_derived_helpers():
    drum = Drum(radius=0.1, length=0.05, rpm=30.0)
    assert drum.omega == pytest.approx(math.pi)
    assert drum.froude(9.81) == pytest.approx(math.pi**2 * 0.1 / 9.81)
    assert drum.volume == pytest.approx(math.pi * 0.01 * 0.05)
    m = Material()
    assert m.effective_modulus == pytest.approx(1e7 / (2 * (1 - 0.09)))
    assert m.shear_modulus == pytest.approx(1e7 / 2.6)
    assert TimeOptions().gravity_magnitude == pytest.approx(9.81)
    assert ParticleGroup(shape="sphere", count=1, equivalent_diameter=0.004).particle_volume == pytest.approx(
        math.pi / 6 * 0.004**3
    )


def test_dataclasses_are_frozen():
    case = case_from_dict(minimal())
    with pytest.raises(AttributeError):
        case.seed = 3
    with pytest.raises(AttributeError):
        case.material.density = 1.0


# --------------------------------------------------------------------------- shapes


def test_relative_shape_path_resolved_against_case_folder(tmp_path):
    (tmp_path / "shapes").mkdir()
    shape = tmp_path / "shapes" / "grain.anm"
    shape.write_text(ANM.read_text())
    text = '[[particles]]\nshape = "shapes/grain.anm"\ncount = 3\n'
    case = load_case(write(tmp_path, text))
    assert Path(case.particles[0].shape) == shape
    assert case.particles[0].equivalent_diameter is None  # the file's own size
    round_trip(case, tmp_path)


@pytest.mark.parametrize("suffix, kind", [(".json", "spec"), (".toml", "spec"), (".h5", "template"), (".dat", "anm")])
def test_shape_kinds(tmp_path, suffix, kind):
    (tmp_path / f"s{suffix}").write_text("not read here")
    text = f'[[particles]]\nshape = "s{suffix}"\ncount = 3\nequivalent_diameter = 0.004\n'
    assert load_case(write(tmp_path, text)).particles[0].shape_kind == kind


def test_missing_shape_file_names_the_key(tmp_path):
    text = '[[particles]]\nshape = "sphere"\ncount = 3\nequivalent_diameter = 0.004\n' \
           '[[particles]]\nshape = "nowhere.anm"\ncount = 3\n'
    with pytest.raises(CaseError, match=r"demo\.toml: particles\[1\]\.shape = \"nowhere\.anm\" names no file"):
        load_case(write(tmp_path, text))


def test_unknown_shape_suffix_is_an_error(tmp_path):
    (tmp_path / "grain.stl").write_text("solid")
    text = '[[particles]]\nshape = "grain.stl"\ncount = 3\n'
    with pytest.raises(CaseError, match=r"particles\[0\]\.shape"):
        load_case(write(tmp_path, text))


# --------------------------------------------------------------------------- overrides


def test_overrides(tmp_path):
    path = CASES / "demo_small.toml"
    case = load_case(
        path,
        overrides=[
            "drum.rpm=40",
            "time.dt=1e-5",
            "particles.0.count=200",
            "seed=3",
            "output.contacts=false",
            "run.threads=4",
            "time.gravity=[0, 0, -9.81]",
            "time.settle_mode=energy",  # a bare word is taken as a string
        ],
    )
    assert case.drum.rpm == 40.0
    assert case.time.dt == 1e-5
    assert case.particles[0].count == 200
    assert case.seed == 3
    assert case.output.contacts is False
    assert case.run.threads == 4
    assert case.time.gravity == (0.0, 0.0, -9.81)
    assert case.time.settle_mode == "energy"
    assert load_case(path, ["time.dt=auto"]).time.dt == "auto"
    round_trip(case, tmp_path)


def test_override_parsing():
    assert parse_override("drum.rpm=40") == (("drum", "rpm"), 40)
    assert parse_override("particles.0.count = 200") == (("particles", 0, "count"), 200)
    assert parse_override('particles.1.shape="a.anm"') == (("particles", 1, "shape"), "a.anm")
    assert parse_override("time.dt=auto") == (("time", "dt"), "auto")
    with pytest.raises(ValueError):
        parse_override("drum.rpm")


@pytest.mark.parametrize(
    "override, needle",
    [
        ("drum.rpm=fast", r"\[drum\] rpm = \"fast\" must be a number \(from --set drum.rpm=fast\)"),
        ("particles.5.count=3", r"particles\[5\] does not exist"),
        ("particles.0.count=0", r"particles\[0\]\.count = 0 must be a positive integer \(from --set"),
        ("material.colour=1", r"\[material\] colour is not a known key"),
        ("drum.rpm", r"expected section\.key=value"),
        ("seed.x=1", r"seed is not a table"),
        ("drum.0=1", r"\[drum\] is a table, not an array|cannot be set"),
    ],
)
def test_bad_overrides(override, needle):
    with pytest.raises(CaseError, match=needle) as info:
        load_case(CASES / "demo_small.toml", [override])
    assert str(info.value).startswith(str(CASES / "demo_small.toml") + ": ")


def test_overrides_do_not_touch_the_callers_dict():
    data = minimal()
    before = copy.deepcopy(data)
    case_from_dict(data, overrides=["particles.0.count=5"])
    assert data == before


# --------------------------------------------------------------------------- errors


def _set(path, value):
    def mutate(d):
        node = d
        for part in path[:-1]:
            node = node.setdefault(part, {}) if isinstance(node, dict) else node[part]
        node[path[-1]] = value

    return mutate


def _drop(path):
    def mutate(d):
        node = d
        for part in path[:-1]:
            node = node[part]
        del node[path[-1]]

    return mutate


def _with_drum(d):
    d["drum"] = {"radius": 0.1, "length": 0.05, "rpm": 30.0}


ERRORS = [
    # unknown keys anywhere
    (_set(("colour",), "red"), r"colour is not a known key"),
    (_set(("material", "densty"), 1.0), r"\[material\] densty is not a known key \(did you mean 'density'\?\)"),
    (_set(("particles", 0, "radius"), 1.0), r"particles\[0\]\.radius is not a known key"),
    (_set(("time", "steps"), 10), r"\[time\] steps is not a known key"),
    (_set(("output", "vtk"), True), r"\[output\] vtk is not a known key"),
    (_set(("run", "gpu"), True), r"\[run\] gpu is not a known key"),
    (_set(("levelset", "grid"), 3), r"\[levelset\] grid is not a known key"),
    # missing required values
    (_drop(("particles",)), r"particles is required"),
    (_set(("particles",), []), r"particles is required"),
    (_drop(("particles", 0, "shape")), r"particles\[0\]\.shape is required"),
    (_drop(("particles", 0, "count")), r"particles\[0\] needs either count or positions"),
    (_drop(("particles", 0, "equivalent_diameter")), r"particles\[0\]\.equivalent_diameter is required"),
    (_set(("drum",), {"radius": 0.1, "length": 0.05}), r"\[drum\] rpm is required"),
    (_set(("walls",), [{"type": "plane", "point": [0, 0, 0]}]), r"walls\[0\]\.normal is required"),
    # wrong types
    (_set(("drum",), {"radius": "big", "length": 0.05, "rpm": 1}), r"\[drum\] radius = \"big\" must be a number"),
    (_set(("material", "density"), True), r"\[material\] density = true must be a number"),
    (_set(("particles", 0, "count"), 10.0), r"particles\[0\]\.count = 10\.0 must be a positive integer"),
    (_set(("particles", 0, "count"), True), r"particles\[0\]\.count = true must be a positive integer"),
    (_set(("particles", 0, "shape"), 3), r"particles\[0\]\.shape = 3 must be a string"),
    (_set(("output", "contacts"), 1), r"\[output\] contacts = 1 must be true or false"),
    (_set(("run", "deterministic"), "yes"), r"\[run\] deterministic = \"yes\" must be true or false"),
    (_set(("time", "gravity"), [0, -9.81]), r"\[time\] gravity = \[0, -9.81\] must be a list of 3 numbers"),
    (_set(("time", "gravity"), [0, "down", 0]), r"\[time\] gravity\[1\] = \"down\" must be a number"),
    (_set(("time", "settle_mode"), "forever"), r"\[time\] settle_mode = \"forever\" must be \"time\" or \"energy\""),
    (_set(("material",), 3), r"\[material\] = 3 must be a table"),
    (_set(("particles",), {"shape": "sphere"}), r"particles = .* must be an array of tables"),
    (_set(("particles", 0), "sphere"), r"particles\[0\] = \"sphere\" must be a table"),
    (_set(("seed",), -1), r"seed = -1 must be an integer >= 0"),
    (_set(("seed",), 1.5), r"seed = 1\.5 must be an integer >= 0"),
    (_set(("levelset", "nodes"), 1e3), r"\[levelset\] nodes = 1000\.0 must be an integer >= 4"),
    (_set(("material", "friction"), float("nan")), r"\[material\] friction = nan must be a finite number"),
    (_set(("material", "friction"), None), r"\[material\] friction = None must be a number"),
    # non-physical values
    (_set(("drum",), {"radius": -0.1, "length": 0.05, "rpm": 1}), r"\[drum\] radius = -0\.1 must be > 0"),
    (_set(("drum",), {"radius": 0.1, "length": 0, "rpm": 1}), r"\[drum\] length = 0 must be > 0"),
    (_set(("material", "density"), 0.0), r"\[material\] density = 0\.0 must be > 0"),
    (_set(("material", "youngs_modulus"), -1e7), r"\[material\] youngs_modulus = -10000000\.0 must be > 0"),
    (_set(("material", "poisson_ratio"), 0.5), r"\[material\] poisson_ratio = 0\.5 must be < 0\.5"),
    (_set(("material", "poisson_ratio"), -0.1), r"\[material\] poisson_ratio = -0\.1 must be >= 0"),
    (_set(("material", "damping_normal"), -0.1), r"\[material\] damping_normal = -0\.1 must be >= 0"),
    (_set(("material", "damping_tangential"), -1), r"\[material\] damping_tangential = -1 must be >= 0"),
    (_set(("material", "friction"), -0.3), r"\[material\] friction = -0\.3 must be >= 0"),
    (_set(("material", "rolling_friction"), -0.002), r"\[material\] rolling_friction = -0\.002 must be >= 0"),
    (_set(("particles", 0, "equivalent_diameter"), 0), r"particles\[0\]\.equivalent_diameter = 0 must be > 0"),
    (_set(("particles", 0, "count"), -3), r"particles\[0\]\.count = -3 must be a positive integer"),
    (_set(("particles", 0, "count"), 0), r"particles\[0\]\.count = 0 must be a positive integer"),
    (_set(("time", "dt"), 0.0), r"\[time\] dt = 0\.0 must be > 0"),
    (_set(("time", "dt"), -1e-5), r"\[time\] dt = -1e-05 must be > 0"),
    (_set(("time", "dt"), "fast"), r"\[time\] dt = \"fast\" must be \"auto\" or a time step"),
    (_set(("time", "dt"), False), r"\[time\] dt = false must be \"auto\" or a time step"),
    (_set(("time", "duration"), -1.0), r"\[time\] duration = -1\.0 must be >= 0"),
    (_set(("time", "settle"), -1.0), r"\[time\] settle = -1\.0 must be >= 0"),
    (_set(("time", "settle_energy"), 0.0), r"\[time\] settle_energy = 0\.0 must be > 0"),
    (_set(("output", "frame_interval"), 0.0), r"\[output\] frame_interval = 0\.0 must be > 0"),
    (_set(("output", "checkpoint_interval"), -1.0), r"\[output\] checkpoint_interval = -1\.0 must be >= 0"),
    (_set(("output", "checkpoints_kept"), 0), r"\[output\] checkpoints_kept = 0 must be a positive integer"),
    (_set(("levelset", "nodes"), 3), r"\[levelset\] nodes = 3 must be an integer >= 4"),
    (_set(("levelset", "cells_per_diameter"), 2), r"\[levelset\] cells_per_diameter = 2 must be an integer >= 4"),
    (_set(("run", "threads"), -1), r"\[run\] threads = -1 must be an integer >= 0"),
    # particles that cannot fit in the drum
    (
        lambda d: (_with_drum(d), _set(("particles", 0, "equivalent_diameter"), 0.1)(d)),
        r"particles\[0\]\.equivalent_diameter = 0\.1 must be < \[drum\] radius = 0\.1",
    ),
    (
        lambda d: (_with_drum(d), _set(("particles", 0, "equivalent_diameter"), 0.06)(d)),
        r"particles\[0\]\.equivalent_diameter = 0\.06 must be < \[drum\] length = 0\.05",
    ),
    (
        lambda d: (_with_drum(d), _set(("particles", 0, "count"), 30000)(d)),
        r"particles \(count x equivalent_diameter\) fill .* above the random loose packing fraction 0\.55",
    ),
    # explicit initial conditions
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": []}),
     r"particles\[0\]\.positions = \[\] must be a non-empty \(n, 3\) list"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0]]}),
     r"particles\[0\]\.positions\[0\] = \[0, 0\] must be a list of 3 numbers"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0, float("inf")]]}),
     r"particles\[0\]\.positions\[0\]\[2\] = inf must be a finite number"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0, 0]],
                             "velocities": [[0, 0, 0], [1, 0, 0]]}),
     r"particles\[0\]\.velocities has 2 rows; it must match the 1 rows of positions"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0, 0]],
                             "angular_velocities": [[0, 0]]}),
     r"particles\[0\]\.angular_velocities\[0\] = \[0, 0\] must be a list of 3 numbers"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0, 0]],
                             "orientations": [[1, 0, 0]]}),
     r"particles\[0\]\.orientations\[0\] = \[1, 0, 0\] must be a list of 4 numbers"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0, 0]],
                             "orientations": [[0, 0, 0, 0]]}),
     r"particles\[0\]\.orientations\[0\] = \[0\.0, 0\.0, 0\.0, 0\.0\] must be a non-zero quaternion"),
    (_set(("particles", 0), {"shape": "sphere", "equivalent_diameter": 0.004, "positions": [[0, 0, 0], [1, 0, 0]],
                             "count": 3}),
     r"particles\[0\]\.count = 3 does not match the 2 rows of positions"),
    (_set(("particles", 0, "velocities"), [[0, 0, 0]] * 10), r"particles\[0\]\.velocities needs positions"),
    # walls
    (_set(("walls",), [{"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 0]}]),
     r"walls\[0\]\.normal = \[0\.0, 0\.0, 0\.0\] must be a non-zero vector"),
    (_set(("walls",), [{"type": "sphere", "point": [0, 0, 0], "normal": [0, 1, 0]}]),
     r"walls\[0\]\.type = \"sphere\" must be \"plane\""),
    (_set(("walls",), [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "friction": 1}]),
     r"walls\[0\]\.friction is not a known key"),
    (_set(("walls",), {"type": "plane"}), r"walls = .* must be an array of tables"),
]


@pytest.mark.parametrize("mutate, needle", ERRORS)
def test_errors_name_the_key(mutate, needle, tmp_path):
    data = minimal()
    mutate(data)
    with pytest.raises(CaseError, match=needle) as info:
        case_from_dict(data, source="demo.toml")
    assert str(info.value).startswith("demo.toml: ")
    assert info.value.key is None or info.value.key in str(info.value)


def test_error_classes_are_value_errors():
    assert issubclass(CaseError, ValueError)


def test_error_from_a_file_names_the_file(tmp_path):
    text = '[material]\npoisson_ratio = 0.5\n[[particles]]\nshape = "sphere"\ncount = 2\nequivalent_diameter = 0.004\n'
    with pytest.raises(CaseError) as info:
        load_case(write(tmp_path, text))
    assert str(info.value) == f"{tmp_path / 'demo.toml'}: [material] poisson_ratio = 0.5 must be < 0.5"
    assert info.value.key == "[material] poisson_ratio"


def test_broken_toml_gives_the_line(tmp_path):
    text = 'seed = 1\n[drum]\nradius = 0.1\nlength 0.05\n'
    with pytest.raises(CaseError, match=r"demo\.toml: invalid TOML: .*line 4") as info:
        load_case(write(tmp_path, text))
    assert info.value.line == 4
    with pytest.raises(CaseError, match=r"line 2"):
        loads_case("seed = 1\nseed = 2\n")


def test_missing_file_and_bad_encoding(tmp_path):
    with pytest.raises(CaseError, match=r"nothing\.toml: cannot read"):
        load_case(tmp_path / "nothing.toml")
    bad = tmp_path / "latin.toml"
    bad.write_bytes(b"seed = 1 # caf\xe9\n")
    with pytest.raises(CaseError, match=r"latin\.toml: invalid TOML"):
        load_case(bad)


def test_packing_limit_is_the_loose_packing_fraction():
    drum = {"radius": 0.1, "length": 0.05, "rpm": 30.0}
    vol = math.pi * 0.1**2 * 0.05
    per = math.pi / 6 * 0.004**3
    n_ok = int(LOOSE_PACKING * vol / per)
    data = {"drum": drum, "particles": [{"shape": "sphere", "count": n_ok, "equivalent_diameter": 0.004}]}
    case_from_dict(data)
    data["particles"].append({"shape": "sphere", "count": 100, "equivalent_diameter": 0.004})
    with pytest.raises(CaseError, match="cannot fit"):
        case_from_dict(data)


def test_paper_case_fits():
    data = {
        "drum": {"radius": 0.1, "length": 0.05, "rpm": 30.0},
        "particles": [{"shape": "sphere", "count": 10000, "equivalent_diameter": 0.004}],
    }
    case = case_from_dict(data)
    total = case.n_particles * case.particles[0].particle_volume * case.material.density
    assert total == pytest.approx(0.84, rel=0.01)  # "the total mass is about 0.84 kg"


# --------------------------------------------------------------------------- round trips


def test_round_trip_full(tmp_path):
    round_trip(case_from_dict(full()), tmp_path)


def test_round_trip_awkward_values(tmp_path):
    data = full()
    data["particles"][1]["positions"] = [[1e-300, -0.0, 1.0 / 3.0], [123456789.123, 5e-324, -1e300]]
    data["particles"][1]["orientations"] = [[0.1, 0.2, 0.3, 0.4], [-1e-3, 7.0, 1e-9, 3.0]]
    data["walls"].append({"type": "plane", "point": [0.1, 0.2, 0.3], "normal": [1.0, 1.0, 1.0]})
    data["drum"]["rpm"] = -12.5
    data["seed"] = 2**63 - 1
    case = case_from_dict(data)
    assert all(abs(math.hypot(*q) - 1) < 1e-15 for q in case.particles[1].orientations)
    again = round_trip(case, tmp_path)
    # normalising twice changes nothing
    assert case_from_dict(again.to_dict()) == case


# --------------------------------------------------------------------------- fuzzing


def _paths(node, prefix=()):
    """Every (container path, key) in a nested dict/list."""
    out = []
    if isinstance(node, dict):
        for key, value in node.items():
            out.append(prefix + (key,))
            out += _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out.append(prefix + (i,))
            out += _paths(value, prefix + (i,))
    return out


def _tables(node, prefix=()):
    out = []
    if isinstance(node, dict):
        out.append(prefix)
        for key, value in node.items():
            out += _tables(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += _tables(value, prefix + (i,))
    return out


def _get(node, path):
    for part in path:
        node = node[part]
    return node


BAD_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.integers(min_value=-3, max_value=5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1.0, max_value=1.0),
    st.text(max_size=8),
    st.sampled_from(["auto", "sphere", "plane", "energy", "time", str(ANM), "x.anm", "\x00.anm", 0.5, -0.0, 1e308]),
    st.lists(st.floats(min_value=-1e3, max_value=1e3), max_size=5),
    st.lists(st.lists(st.floats(), min_size=3, max_size=4), max_size=3),
    st.sampled_from([[0, 0, 0], [0, 0, 0, 0], [[0, 0, 0, 0]], [[1, 2, 3]], [], {}, [{}], {"shape": "sphere"}]),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


@st.composite
def mutated_cases(draw):
    data = full() if draw(st.booleans()) else minimal()
    for _ in range(draw(st.integers(min_value=1, max_value=3))):
        action = draw(st.sampled_from(["drop", "add", "replace", "replace"]))
        if action == "add":
            where = draw(st.sampled_from(_tables(data)))
            key = draw(st.one_of(st.text(min_size=1, max_size=6), st.sampled_from(["count", "seed", "rpm", "dt"])))
            _get(data, where)[key] = copy.deepcopy(draw(BAD_VALUES))  # constants stay unshared
            continue
        paths = _paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _get(data, path[:-1])
        if action == "drop":
            del parent[path[-1]]
        else:
            parent[path[-1]] = copy.deepcopy(draw(BAD_VALUES))
    return data


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_cases())
def test_mutations_load_or_raise_case_error(data):
    try:
        case = case_from_dict(data, source="fuzz.toml")
    except CaseError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    assert isinstance(case, Case)
    assert loads_case(case_to_toml(case)) == case


OVERRIDE_KEYS = [
    "seed", "drum.rpm", "drum.radius", "time.dt", "time.gravity", "time.settle_mode", "output.contacts",
    "particles.0.count", "particles.1.orientations", "particles.3.count", "material.poisson_ratio",
    "levelset.nodes", "run.threads", "walls.0.normal", "nope.key", "particles.x", "time.dt.x",
]
OVERRIDE_VALUES = st.one_of(
    st.sampled_from(["40", "1e-5", "auto", "true", "-1", "0.5", "[0, 0, 0]", "[[1, 0, 0, 0]]", '"a"', "{a = 1}",
                     "[1,", "nan", "inf", "", "1\nw = 2", "0x10"]),
    st.text(max_size=6),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(OVERRIDE_KEYS), OVERRIDE_VALUES), min_size=1, max_size=3))
def test_random_overrides_load_or_raise_case_error(pairs):
    overrides = [f"{k}={v}" for k, v in pairs]
    try:
        case = case_from_dict(full(), source="fuzz.toml", overrides=overrides)
    except CaseError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    assert loads_case(case_to_toml(case)) == case
