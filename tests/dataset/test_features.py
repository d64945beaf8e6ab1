"""The 54-feature state vector in contract 2's order."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.features import (
    FeatureError,
    assemble_state,
    flatten_jacobian,
    joints_with_jaw,
)
from schemas.features import N_STATE, SLICES, STATE_FEATURES


def _parts(n: int) -> dict[str, np.ndarray]:
    """Each part filled with its slice's feature indices, so position = value."""
    return {
        name: np.tile(np.arange(sl.start, sl.stop, dtype=float), (n, 1))
        for name, sl in SLICES.items()
    }


def test_state_columns_follow_contract_2() -> None:
    state = assemble_state(_parts(3))
    assert state.shape == (3, N_STATE)
    assert state.dtype == np.float32
    assert state[0].tolist() == list(range(54))
    assert STATE_FEATURES[13:20] == tuple(f"q{j}" for j in range(1, 8))
    assert STATE_FEATURES[48] == "psm_fx"


def test_state_refuses_missing_or_misshapen_parts() -> None:
    parts = _parts(2)
    del parts["joint_effort"]
    with pytest.raises(FeatureError, match="joint_effort"):
        assemble_state(parts, clip="C_M1_T1_01")
    parts = _parts(2)
    parts["orientation"] = np.zeros((2, 3))
    with pytest.raises(FeatureError, match=r"C_M1_T1_01.*orientation"):
        assemble_state(parts, clip="C_M1_T1_01")


def test_jaw_is_the_seventh_joint() -> None:
    arm = np.arange(12.0).reshape(2, 6)
    out = joints_with_jaw(arm, np.array([[100.0], [200.0]]))
    assert out.tolist() == [[0, 1, 2, 3, 4, 5, 100], [6, 7, 8, 9, 10, 11, 200]]


def test_jacobian_is_row_major() -> None:
    jac = np.arange(72.0).reshape(2, 6, 6)
    flat = flatten_jacobian(jac)
    assert flat.shape == (2, 36)
    assert flat[0, 6] == jac[0, 1, 0]  # row 1 starts at column 6
