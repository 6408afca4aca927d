"""Broad phase (lsdem.kernels.cells): the cell-list pair search against the naive
O(N^2) search, and the CSR pair incidence used for the race-free force sum."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

import naive
from lsdem.kernels import cells


def _check(position, reach):
    """The cell list against the naive search, split into 1, 2, 3 and 8 blocks (threads): the
    blocks are joined in order, so every split gives the same list."""
    want = naive.pairs_within(position, reach)
    for lanes in (1, 2, 3, 8):
        got = cells.build_pairs(np.ascontiguousarray(position, dtype=float),
                                np.ascontiguousarray(reach, dtype=float), lanes)
        assert got.dtype == np.int64 and got.shape == want.shape
        assert np.array_equal(got, want)  # same pairs, same (lexicographic) order
    return got


@pytest.mark.parametrize("n", [0, 1, 2, 3, 10, 200])
def test_build_pairs_uniform_cloud(rng, n):
    position = rng.uniform(-0.02, 0.02, (n, 3))
    reach = rng.uniform(1e-3, 3e-3, n)
    pairs = _check(position, reach)
    if n == 200:
        assert len(pairs) > 50  # the test exercises real neighbours


def test_build_pairs_two_particles_touching_and_not():
    reach = np.array([1.0, 1.0])
    assert len(_check(np.array([[0.0, 0, 0], [1.999, 0, 0]]), reach)) == 1
    assert len(_check(np.array([[0.0, 0, 0], [2.0, 0, 0]]), reach)) == 0  # strict inequality
    assert len(_check(np.array([[0.0, 0, 0], [0.0, 0, 0]]), reach)) == 1  # coincident


def test_build_pairs_clustered_and_degenerate(rng):
    # tight clusters far apart: many pairs inside, none across
    centres = rng.uniform(-1, 1, (5, 3))
    position = np.concatenate([c + 1e-3 * rng.normal(size=(30, 3)) for c in centres])
    pairs = _check(position, np.full(len(position), 2e-3))
    # more than the room a block starts with (8 pairs a particle): the build tries again
    assert len(pairs) > 5 * 100 and len(pairs) > 8 * len(position) + 16
    # all on a line, on a plane, and all at one point
    line = np.zeros((50, 3))
    line[:, 0] = np.linspace(0, 0.1, 50)
    _check(line, np.full(50, 1.5e-3))
    plane = np.concatenate([rng.uniform(0, 0.02, (80, 2)), np.zeros((80, 1))], axis=1)
    _check(plane, np.full(80, 1e-3))
    same = np.zeros((12, 3))
    assert len(_check(same, np.full(12, 1e-3))) == 66


def test_build_pairs_mixed_sizes(rng):
    # a few big particles among many small ones: cells sized by the largest reach
    n = 150
    position = rng.uniform(0, 0.03, (n, 3))
    reach = np.full(n, 1e-3)
    reach[:5] = 6e-3
    _check(position, reach)


@settings(max_examples=60, deadline=None)
@given(points=hnp.arrays(np.float64, st.tuples(st.integers(0, 40), st.just(3)),
                         elements=st.floats(-0.01, 0.01)),
       r=st.floats(1e-4, 5e-3))
def test_build_pairs_property(points, r):
    reach = np.full(len(points), r)
    _check(points, reach)


def test_pair_incidence_csr(rng):
    n = 60
    position = rng.uniform(-0.01, 0.01, (n, 3))
    pairs = cells.build_pairs(position, np.full(n, 2e-3), 2)
    assert len(pairs) > 20
    offsets, index, side = cells.pair_incidence(pairs, n)
    assert offsets[0] == 0 and offsets[-1] == 2 * len(pairs)
    assert np.all(np.diff(offsets) >= 0)
    want = naive.incidence_lists(pairs, n)
    for p in range(n):
        got = list(zip(index[offsets[p]:offsets[p + 1]].tolist(), side[offsets[p]:offsets[p + 1]].tolist()))
        assert got == want[p]
        for k, s in got:
            assert pairs[k, s] == p
    # every (pair, side) appears exactly once
    assert sorted(zip(index.tolist(), side.tolist())) == [(k, s) for k in range(len(pairs)) for s in (0, 1)]


@pytest.mark.parametrize("n", [0, 1, 5])
def test_pair_incidence_without_pairs(n):
    offsets, index, side = cells.pair_incidence(np.zeros((0, 2), np.int64), n)
    assert offsets.tolist() == [0] * (n + 1) and len(index) == 0 and len(side) == 0


def test_max_displacement_squared(rng):
    a = rng.normal(size=(30, 3))
    b = a + rng.normal(size=(30, 3)) * 1e-3
    assert cells.max_displacement_squared(b, a) == pytest.approx(np.max(np.sum((b - a) ** 2, axis=1)), rel=1e-14)
    assert cells.max_displacement_squared(a, a) == 0.0


def test_build_pairs_memory_does_not_scale_with_the_box_volume():
    """The cell array is dims^3 of the bounding box in cells of 2 max(reach): one particle
    flung 10 m away diagonally from another (reach 1 mm) asks for (10 / 2e-3)^3 = 1.25e11
    cells and the rebuild dies with MemoryError (1 m apart already costs ~1 GB and ~3 s)."""
    position = np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 10.0]])
    pairs = cells.build_pairs(position, np.array([1e-3, 1e-3]), 2)
    assert pairs.shape == (0, 2)
