"""Rotation matrices and quaternions: the two directions invert each other, half-turns are
exact, and the one-matrix form agrees with the batch form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas.rotations import (
    determinant_one,
    matrix_to_quaternion,
    matrix_to_quaternion_one,
    quaternion_to_matrix,
    transposed_times_one,
)

QUATERNIONS = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: sum(v * v for v in q) > 0.01
)


@given(QUATERNIONS)
def test_quaternion_matrix_round_trip(q: list[float]) -> None:
    rotation = quaternion_to_matrix([q])
    np.testing.assert_allclose(rotation[0] @ rotation[0].T, np.eye(3), atol=1e-12)
    back = matrix_to_quaternion(rotation)[0]
    n = math.sqrt(sum(v * v for v in q))
    expected = np.array(q) / n * (1.0 if q[3] >= 0 else -1.0)
    assert back[3] >= 0
    # q and -q are the same rotation; w = 0 leaves the sign free
    assert np.allclose(back, expected, atol=1e-9) or np.allclose(back, -expected, atol=1e-9)


@given(QUATERNIONS)
def test_the_one_matrix_form_is_the_batch_form(q: list[float]) -> None:
    rotation = quaternion_to_matrix([q])
    one = matrix_to_quaternion_one(rotation[0].tolist())
    np.testing.assert_allclose(one, matrix_to_quaternion(rotation)[0], atol=1e-15)


@pytest.mark.parametrize(
    ("diagonal", "axis"), [((-1, -1, 1), 2), ((1, -1, -1), 0), ((-1, 1, -1), 1), ((1, 1, 1), 3)]
)
def test_half_turns_and_identity_are_exact(diagonal: tuple[int, int, int], axis: int) -> None:
    rotation = np.diag(np.array(diagonal, dtype=float))
    expected = np.zeros(4)
    expected[axis] = 1.0
    np.testing.assert_allclose(np.abs(matrix_to_quaternion(rotation[None])[0]), expected, atol=0)
    np.testing.assert_allclose(np.abs(matrix_to_quaternion_one(rotation.tolist())), expected)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"\(n, 3, 3\)"):
        matrix_to_quaternion(np.eye(3))
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        quaternion_to_matrix([1.0, 0.0, 0.0, 0.0])


def test_scalar_determinant_and_transposed_product_match_numpy() -> None:
    rng = np.random.default_rng(11)
    for _ in range(50):
        m = rng.normal(size=(3, 3))
        v = rng.normal(size=3)
        rows = m.tolist()
        assert determinant_one(rows) == pytest.approx(np.linalg.det(m), rel=1e-12, abs=1e-12)
        assert np.allclose(transposed_times_one(rows, *v.tolist()), m.T @ v, rtol=1e-13)
