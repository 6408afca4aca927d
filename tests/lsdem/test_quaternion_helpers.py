"""lsdem.state's numpy rotations: the matrix form agrees with rotate/rotate_inverse, and the copies it replaced."""

import numpy as np

from lsdem.fill import random_orientations
from lsdem.state import rotate, rotate_inverse, rotation_matrices


def test_rotation_matrices_rotate_as_rotate_does():
    rng = np.random.default_rng(7)
    q = random_orientations(50, rng)
    v = rng.normal(size=(50, 3))
    matrices = rotation_matrices(q)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", matrices, v), rotate(q, v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", matrices, v), rotate_inverse(q, v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(matrices @ matrices.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (50, 3, 3)),
                               atol=1e-14)
    assert rotation_matrices(q[0]).shape == (3, 3)


def test_the_reference_decks_matrices_are_the_normalised_ones():
    from reference.deck import quaternion_to_matrix

    q = random_orientations(5, np.random.default_rng(3)) * 2.5
    assert np.array_equal(quaternion_to_matrix(q), rotation_matrices(q / np.linalg.norm(q, axis=-1, keepdims=True)))
