"""bench/reference.py's levelset-settled suite gives lsdem and YADE the same start (no engine is run)."""

import importlib.util
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def bench_reference():
    # by path: the name `reference` is the project's package
    spec = importlib.util.spec_from_file_location("bench_reference", REPO / "bench" / "reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_settled_case_is_both_engines_start(tmp_path):
    from lsdem.case import load_case
    from reference.engines import write_deck
    from reference.packing import initial_packing

    bench = bench_reference()
    n, nodes = 12, 100
    # a stand-in for the settled bed (the suite's own comes from an lsdem run): the lattice's
    # start, a half-precision-unfriendly shift and normalised random quaternions
    lattice = load_case(bench.levelset_box_case(tmp_path / "lattice.toml", n, nodes, 10,
                                                layers=bench.SETTLED_LAYERS))
    rng = np.random.default_rng(3)
    positions = np.array(lattice.particles[0].arrays()["positions"]) + 1e-4 / 3.0
    turns = rng.normal(size=(n, 4))
    turns /= np.linalg.norm(turns, axis=1)[:, None]
    bed = {"positions": positions, "orientations": turns, "steps": 0}
    path = bench.settled_case(tmp_path, n, nodes, 7, bed)
    case = load_case(path)
    assert case.time.dt == bench.LS_DT and round(case.time.duration / case.time.dt) == 7
    assert [w.normal for w in case.walls] == [w.normal for w in lattice.walls]  # the same box
    assert [w.point for w in case.walls] == [w.point for w in lattice.walls]
    packing = initial_packing(case)  # lsdem's start
    assert np.array_equal(packing.position, positions)
    assert np.allclose(packing.quaternion, turns, rtol=0, atol=1e-15)
    assert not np.any(packing.velocity) and not np.any(packing.angular_velocity)
    write_deck(path, "yade", "levelset", tmp_path / "deck")  # YADE's start: the deck's particles.txt
    data = np.loadtxt(tmp_path / "deck" / "particles.txt", ndmin=2)
    assert np.array_equal(data[:, 0:3], packing.position)
    assert np.array_equal(data[:, 10:14], packing.quaternion)
    assert not np.any(data[:, 4:10])


def test_contact_counts_count_each_pair_once():
    bench = bench_reference()
    # pair (0, 1) at two contact points, seen from both sides; pair (1, 2); particle 0 at wall -10
    # twice; particle 2 at a YADE wall body (id >= N)
    coordination, wall = bench.contact_counts([0, 0, 1, 1, 0, 0, 2], [1, 1, 0, 2, -10, -10, 3], 3)
    assert coordination == 2.0 * 2 / 3
    assert wall == 2 / 3
