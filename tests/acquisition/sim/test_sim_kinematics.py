"""The simulated PSM's kinematics: FK geometry, body Jacobian, inverse kinematics, quaternions."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.kinematics import (
    INSERTION_OFFSET_M,
    SHAFT_D_M,
    KinematicsError,
    body_jacobian,
    body_jacobian_one,
    forward,
    inverse_position,
    tool_kinematics,
)
from schemas.conditions import Tool
from schemas.rotations import matrix_to_quaternion


def _random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    low = np.array([-0.8, -0.6, 0.08, -1.0, -0.8, -0.8])
    high = np.array([0.8, 0.6, 0.2, 1.0, 0.8, 0.8])
    return rng.uniform(low, high, size=(n, 6))


def _skew_vector(m: np.ndarray) -> np.ndarray:
    return np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / 2.0


@pytest.mark.parametrize("tool", [Tool.T1, Tool.T2])
def test_body_jacobian_matches_finite_differences(tool: Tool) -> None:
    kin = tool_kinematics(tool)
    q = _random_joints(np.random.default_rng(7), 8)
    jac = body_jacobian(kin, q)
    h = 1e-6
    for k in range(q.shape[0]):
        pose = forward(kin, q[k])[0]
        rt = pose[:3, :3].T
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            plus = forward(kin, q[k] + dq)[0]
            minus = forward(kin, q[k] - dq)[0]
            linear = rt @ (plus[:3, 3] - minus[:3, 3]) / (2 * h)
            angular = _skew_vector(rt @ (plus[:3, :3] - minus[:3, :3]) / (2 * h))
            np.testing.assert_allclose(jac[k, :3, j], linear, atol=1e-7)
            np.testing.assert_allclose(jac[k, 3:, j], angular, atol=1e-6)


@pytest.mark.parametrize("tool", [Tool.T1, Tool.T2])
def test_scalar_body_jacobian_equals_the_vectorised_one(tool: Tool) -> None:
    """The driver's one-state Jacobian is the same model, row-major, across the joint range."""
    kin = tool_kinematics(tool)
    low, high = np.array(kin.lower), np.array(kin.upper)
    q = np.random.default_rng(3).uniform(low, high, size=(64, 6))
    want = body_jacobian(kin, q).reshape(64, 36)
    got = np.array([body_jacobian_one(kin, row.tolist()) for row in q])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_scalar_body_jacobian_refuses_a_short_joint_vector() -> None:
    with pytest.raises(KinematicsError, match="6 values"):
        body_jacobian_one(tool_kinematics(Tool.T1), [0.0] * 5)


def test_tools_differ_in_wrist_length() -> None:
    q = np.array([[0.2, -0.1, 0.15, 0.3, 0.4, -0.3]])
    j1 = body_jacobian(tool_kinematics(Tool.T1), q)
    j2 = body_jacobian(tool_kinematics(Tool.T2), q)
    assert not np.allclose(j1, j2)
    assert tool_kinematics(Tool.T2).wrist_length_m > tool_kinematics(Tool.T1).wrist_length_m


def test_straight_wrist_tip_lies_on_the_shaft_through_the_rcm() -> None:
    kin = tool_kinematics(Tool.T1)
    q = np.array([[0.3, -0.2, 0.15, 0.5, 0.0, 0.0]])
    pose = forward(kin, q)[0]
    tip = pose[:3, 3]
    axis = pose[:3, 2]
    expected = 0.15 + INSERTION_OFFSET_M + SHAFT_D_M + kin.wrist_length_m
    assert np.linalg.norm(tip) == pytest.approx(expected, abs=1e-12)
    # The jaws (tip z axis) point away from the RCM along the shaft.
    np.testing.assert_allclose(axis, tip / np.linalg.norm(tip), atol=1e-12)
    # At zero outer angles the shaft points straight down (-z of the base frame).
    down = forward(kin, np.array([[0.0, 0.0, 0.15, 0.0, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(down[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)


@pytest.mark.parametrize("tool", [Tool.T1, Tool.T2])
def test_inverse_position_round_trips(tool: Tool) -> None:
    kin = tool_kinematics(tool)
    rng = np.random.default_rng(11)
    target = np.column_stack(
        [rng.uniform(0.0, 0.12, 50), rng.uniform(-0.04, 0.04, 50), rng.uniform(-0.15, -0.09, 50)]
    )
    wrist = rng.uniform(-0.4, 0.4, size=(50, 3))
    q = inverse_position(kin, target, wrist)
    np.testing.assert_allclose(forward(kin, q)[:, :3, 3], target, atol=1e-9)
    np.testing.assert_array_equal(q[:, 3:], wrist)


def test_inverse_position_rejects_unreachable_targets() -> None:
    kin = tool_kinematics(Tool.T1)
    with pytest.raises(KinematicsError, match="joint limits"):
        inverse_position(kin, np.array([[0.0, 0.0, -0.40]]), np.zeros((1, 3)))


def test_quaternion_matches_rotation() -> None:
    kin = tool_kinematics(Tool.T1)
    rot = forward(kin, _random_joints(np.random.default_rng(3), 40))[:, :3, :3]
    quat = matrix_to_quaternion(rot)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    assert np.all(quat[:, 3] >= 0.0)
    x, y, z, w = quat.T
    back = np.empty_like(rot)
    back[:, 0, 0] = 1 - 2 * (y * y + z * z)
    back[:, 0, 1] = 2 * (x * y - z * w)
    back[:, 0, 2] = 2 * (x * z + y * w)
    back[:, 1, 0] = 2 * (x * y + z * w)
    back[:, 1, 1] = 1 - 2 * (x * x + z * z)
    back[:, 1, 2] = 2 * (y * z - x * w)
    back[:, 2, 0] = 2 * (x * z - y * w)
    back[:, 2, 1] = 2 * (y * z + x * w)
    back[:, 2, 2] = 1 - 2 * (x * x + y * y)
    np.testing.assert_allclose(back, rot, atol=1e-12)
