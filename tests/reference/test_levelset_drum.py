"""YADE's level-set drum (``--engine yade --model levelset`` on a drum case): one non-dynamic
``LevelSet`` body whose distance field is a hollow cylinder, ``Wall`` end plates, all turned by a
``RotationEngine`` (reference/yade/levelset.py, ENGINES.md).

The deck test checks what is written (the drum's grid against the exact distance of the hollow
cylinder, the drum material that restores lsdem's drum stiffness, the rotation protocol). The
run (cases/reference/levelset_drum.toml: 40 level-set spheres of 4 mm with 100 nodes in a
20 x 12 mm drum, settle 0.3 s, then 30 rpm for 0.6 s; ~2 min of YADE) checks that YADE built
the drum from lsdem's grid (its distance() is the trilinear phi of that grid) and that the
drum drags the bed as lsdem's analytic drum does: the bed has settled before rotation (kinetic
energy below 1e-8 J per particle), and turning it is carried up the rising side (+x for a drum
turning about +z) by the same distance in both engines.

Measured (lsdem at 488560e): centre of mass x over the last 0.4 s of rotation 7.01 mm (lsdem),
6.83 mm (YADE). At rest it is where settling left it: a frictional pile may stand tilted, and
lsdem's settled at -1.26 mm, YADE's at +0.03 mm (with lsdem's law on the penetrating nodes alone,
whose node polytope resisted rolling, lsdem's too had settled within 1 mm of the axis). The bed
is two particles deep, so the repose angle, Lacey index, coordination number and kinetic energy
of ``reference compare`` are not meaningful for it; they are printed, not asserted.
"""

import math

import numpy as np
import pytest

from refharness import CASES, run_engine, run_lsdem
from reference import mapping
from reference.engines import write_deck
from reference.yade import levelset as yade_levelset

CASE = CASES / "levelset_drum.toml"
R, L = 0.02, 0.012
E, NU = 1e7, 0.3


def test_yade_level_set_deck_writes_the_drum_as_a_level_set_body(tmp_path):
    record = write_deck(CASE, "yade", "levelset", tmp_path / "deck")
    drum = record["drum"]
    assert drum["body"] == "levelset" and drum["radius"] == R and drum["length"] == L
    tables = np.load(tmp_path / "deck" / "levelset_templates.npz")
    values, origin, h = tables["drum_values"], tables["drum_origin"], float(tables["drum_spacing"])
    assert h == pytest.approx(R / yade_levelset.DRUM_CELLS_PER_RADIUS)
    assert list(values.shape) == drum["grid_shape"]
    # centred on the drum, reaching past the wall and past the end plates
    top = origin + h * (np.array(values.shape) - 1)
    np.testing.assert_allclose(top, -origin, atol=1e-12)
    assert -origin[0] > R + drum["wall"] and -origin[2] > 0.5 * L
    # inside the drum, where particle nodes sample it, the trilinear phi of the grid is the exact
    # distance R - r to within the interpolation error of a function whose second derivatives
    # are -y^2 / r^3 and -x^2 / r^3: (h^2 / 8) (1 / r), h^2 / (4 R) for r >= R / 2 (10 % for the
    # higher orders); the middle of the wall, where its two sides meet, is a kink no node reaches
    from shtools.levelset import LevelSetGrid

    grid = LevelSetGrid(origin, h, values)
    rng = np.random.default_rng(1)
    r = rng.uniform(0.5 * R, R + 0.05 * h, 500)
    a = rng.uniform(0, 2 * math.pi, len(r))
    points = np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(-0.5 * L, 0.5 * L, len(r))])
    phi = grid.interpolate(points)[0]
    exact = np.maximum(R - r, r - (R + drum["wall"]))
    bound = 1.1 * h * h / (4 * R)
    print(f"\ndrum grid {values.shape} at {h * 1e3:.3f} mm: trilinear phi - exact "
          f"{np.abs(phi - exact).max() * 1e6:.2f} um (bound {bound * 1e6:.2f} um)")
    assert np.abs(phi - exact).max() <= bound
    # the drum's material: YADE's R* at the drum is R r / (R + r); lsdem's is r
    r_particle = 2e-3
    ew, nuw = mapping.yade_wall_material(E, NU, R / (R + r_particle))
    script = (tmp_path / "deck" / "script.py").read_text()
    import ast

    line = next(row for row in script.splitlines() if row.startswith("DRUM_MATERIAL = "))
    material = ast.literal_eval(line.split("=", 1)[1].strip())
    assert material["young"] == pytest.approx(ew, rel=1e-9) and material["poisson"] == pytest.approx(nuw, rel=1e-9)
    assert "RotationEngine(ids=TURN_IDS" in script and "TURN.angularVelocity = OMEGA" in script
    assert 'OMEGA = DRUM["omega"] if DRUM is not None else 0.0' in script
    assert "utils.wall(z, 2, sense=sense" in script  # the end plates


def _centre_x(run, times):
    import h5py

    with h5py.File(run / "trajectory.h5", "r") as f:
        t = f["frames/time"][:]
        x = f["frames/position"][:, :, 0]
        m = f["particles/mass"][:]
    com = (x * m).sum(axis=1) / m.sum()
    return [float(com[(t >= lo) & (t <= hi)].mean()) for lo, hi in times]


def _kinetic_per_particle(run, at):
    """Translational kinetic energy per particle (J) of the last frame at or before time ``at`` (s)."""
    import h5py

    with h5py.File(run / "trajectory.h5", "r") as f:
        t = f["frames/time"][:]
        frame = int(np.flatnonzero(t <= at + 1e-9)[-1])
        v = f["frames/velocity"][frame]
        m = f["particles/mass"][:]
    return float(0.5 * np.sum(m * np.sum(v * v, axis=1)) / len(m))


@pytest.mark.slow
def test_yade_level_set_drum_drags_the_bed_as_lsdem_does(tmp_path, yade_installed):
    deck, yade_run = run_engine(CASE, "yade", tmp_path / "yade", model="levelset")
    lsdem_run = run_lsdem(CASE, tmp_path / "lsdem")
    import json

    shapes = json.loads((deck / "dumps" / "shapes.json").read_text())["drum"]
    tables = np.load(deck / "levelset_templates.npz")
    from shtools.levelset import LevelSetGrid

    grid = LevelSetGrid(tables["drum_origin"], float(tables["drum_spacing"]), tables["drum_values"])
    probe = np.array(shapes["probe"])
    np.testing.assert_allclose(shapes["probe_distance"], grid.interpolate(probe)[0], rtol=0,
                               atol=1e-9 * float(tables["drum_spacing"]))
    windows = [(0.2, 0.3), (0.5, 0.9)]  # settled at rest; the last 0.4 s of rotation
    ours, theirs = _centre_x(lsdem_run, windows), _centre_x(yade_run, windows)
    print(f"\nbed centre of mass x: at rest lsdem {ours[0] * 1e3:+.2f} mm, YADE {theirs[0] * 1e3:+.2f} mm; turning "
          f"lsdem {ours[1] * 1e3:+.2f} mm, YADE {theirs[1] * 1e3:+.2f} mm")
    from reference.compare import compare_runs

    result = compare_runs([lsdem_run, yade_run], tmp_path / "compare", labels=["lsdem", "yade"])
    print("\n".join(f"{row['measure']}: lsdem {row['reference']}, yade {row['other']}"
                    for row in result["rows"]["yade"]))
    for run in (lsdem_run, yade_run):  # settled when the drum starts (0.3 s)
        assert _kinetic_per_particle(run, 0.3) < 1e-8
    assert ours[1] > 3e-3 and theirs[1] > 3e-3  # carried up the rising side by more than a particle
    assert theirs[1] == pytest.approx(ours[1], rel=0.15)
