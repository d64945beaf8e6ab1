"""Arm dynamics: Jᵀ·F in the efforts, gravity from a potential, tool-specific friction."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from acquisition.kinematics import (
    INSERTION_OFFSET_M,
    body_jacobian,
    frame_chain,
    tool_kinematics,
)
from acquisition.sim.dynamics import (
    GRAVITY_MPS2,
    STRIBECK_VELOCITY,
    draw_dynamics,
    gravity_effort,
    joint_efforts,
    wrench_estimate,
)
from acquisition.sim.rig import rig_layout
from schemas.conditions import Configuration, Tool

RATE_HZ = 1000.0


def _trajectory(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / RATE_HZ
    q = np.column_stack(
        [
            0.4 + 0.05 * np.sin(2 * t),
            -0.1 + 0.03 * np.cos(3 * t),
            0.14 + 0.01 * np.sin(5 * t),
            0.2 + 0.2 * t,
            0.1 * np.sin(4 * t),
            -0.1 * np.cos(4 * t),
        ]
    )
    return q, 0.3 + 0.1 * np.sin(t)


def test_contact_wrench_adds_exactly_jacobian_transpose_times_force() -> None:
    kin = tool_kinematics(Tool.T1)
    # Without the drives' load-dependent friction, the load adds Jᵀ·w and nothing else.
    arm = replace(draw_dynamics(np.random.default_rng(0), Tool.T1), load_friction=(0.0,) * 6)
    q, jaw = _trajectory()
    wrench = np.zeros((q.shape[0], 6))
    wrench[:, :3] = [0.5, -1.0, 6.0]
    free = joint_efforts(kin, arm, q, jaw, jaw, np.zeros_like(wrench), RATE_HZ)
    loaded = joint_efforts(kin, arm, q, jaw, jaw, wrench, RATE_HZ)
    jac = body_jacobian(kin, q)
    np.testing.assert_allclose(
        loaded.delivered - free.delivered, np.einsum("nji,nj->ni", jac, wrench), atol=1e-12
    )
    # And the estimate recovers the wrench when nothing else acts.
    residual = loaded.delivered - free.delivered + free.gravity_model
    np.testing.assert_allclose(
        wrench_estimate(jac, residual, free.gravity_model), wrench, atol=1e-9
    )


def test_load_dependent_friction_opposes_motion_in_proportion_to_the_load() -> None:
    kin = tool_kinematics(Tool.T1)
    arm = draw_dynamics(np.random.default_rng(0), Tool.T1)
    assert 0.05 < arm.load_friction[2] < 0.2  # T1 insertion: 80-95 % efficiency
    q, jaw = _trajectory()
    wrench = np.zeros((q.shape[0], 6))
    wrench[:, :3] = [0.5, -1.0, 6.0]
    frictionless = replace(arm, load_friction=(0.0,) * 6)
    extra = (
        joint_efforts(kin, arm, q, jaw, jaw, wrench, RATE_HZ).delivered
        - joint_efforts(kin, frictionless, q, jaw, jaw, wrench, RATE_HZ).delivered
    )
    external = np.einsum("nji,nj->ni", body_jacobian(kin, q), wrench)
    velocity = np.gradient(q, axis=0) * RATE_HZ
    moving = np.abs(velocity[:, 2]) > 0.01
    # On the moving insertion joint it resists the motion, sized c_L·|τ_ext|.
    assert np.all(np.sign(extra[moving, 2]) == np.sign(velocity[moving, 2]))
    np.testing.assert_allclose(
        np.abs(extra[moving, 2]), arm.load_friction[2] * np.abs(external[moving, 2]), rtol=1e-3
    )
    # And it vanishes in free space.
    free = joint_efforts(kin, arm, q, jaw, jaw, np.zeros_like(wrench), RATE_HZ).delivered
    free0 = joint_efforts(kin, frictionless, q, jaw, jaw, np.zeros_like(wrench), RATE_HZ).delivered
    np.testing.assert_allclose(free, free0, atol=1e-12)


def test_effort_ripple_is_a_fixed_property_of_the_arm() -> None:
    kin = tool_kinematics(Tool.T1)
    arms = [draw_dynamics(np.random.default_rng(seed), tool) for seed, tool in
            ((0, Tool.T1), (1, Tool.T1), (0, Tool.T2))]  # fmt: skip
    assert arms[0].ripple == arms[1].ripple == arms[2].ripple
    q, jaw = _trajectory()
    zero = np.zeros((q.shape[0], 6))
    smooth = replace(arms[0], ripple=((0.0, 1.0, 0.0),) * 3)
    diff = (
        joint_efforts(kin, arms[0], q, jaw, jaw, zero, RATE_HZ).delivered
        - joint_efforts(kin, smooth, q, jaw, jaw, zero, RATE_HZ).delivered
    )
    amplitude, period, phase = arms[0].ripple[2]
    np.testing.assert_allclose(
        diff[:, 2], amplitude * np.sin(2 * np.pi * q[:, 2] / period + phase), atol=1e-12
    )
    np.testing.assert_allclose(diff[:, 3:], 0.0, atol=1e-12)


def test_gravity_effort_is_the_gradient_of_the_potential() -> None:
    kin = tool_kinematics(Tool.T1)
    mass, offset = 0.3, -0.02
    q = np.array([[0.35, -0.15, 0.13, 0.1, 0.2, -0.1]])

    def potential(qq: np.ndarray) -> float:
        chain = frame_chain(kin, qq)
        s = qq[0, 2] + INSERTION_OFFSET_M + offset
        return float(mass * GRAVITY_MPS2 * s * chain[2][2][0, 2])

    tau = gravity_effort(q, frame_chain(kin, q), mass, offset, (0.0, 0.0))[0]
    h = 1e-6
    for j in range(6):
        dq = np.zeros((1, 6))
        dq[0, j] = h
        assert tau[j] == pytest.approx((potential(q + dq) - potential(q - dq)) / (2 * h), abs=1e-7)


def test_tool_t2_maps_the_same_motion_to_other_efforts() -> None:
    q, jaw = _trajectory()
    wrench = np.zeros((q.shape[0], 6))
    wrench[:, 2] = 4.0
    efforts = {}
    for tool in (Tool.T1, Tool.T2):
        kin = tool_kinematics(tool)
        arm = draw_dynamics(np.random.default_rng(0), tool)
        efforts[tool] = joint_efforts(kin, arm, q, jaw, jaw, wrench, RATE_HZ).delivered
    diff = np.abs(efforts[Tool.T1] - efforts[Tool.T2]).mean(axis=0)
    assert diff[2] > 0.2  # insertion: the shaft's seal friction and offset differ
    assert np.all(diff[3:] > 1e-3)  # wrist: coupling, cable friction, roll spring differ


def test_rig_layouts_keep_the_tissue_within_reach() -> None:
    for configuration in Configuration:
        layout = rig_layout(configuration)
        reach = float(np.linalg.norm(layout.tissue_centre_base_m))
        assert 0.10 < reach < 0.18, configuration
        np.testing.assert_allclose(layout.base_to_stage(layout.stage_to_base(np.ones(3))), 1.0)
    lowered = rig_layout(Configuration.Z3).tissue_centre_base_m[2]
    assert lowered == pytest.approx(rig_layout(Configuration.C).tissue_centre_base_m[2] - 0.01905)
    left = rig_layout(Configuration.L3).tissue_centre_base_m[0]
    assert left == pytest.approx(rig_layout(Configuration.C).tissue_centre_base_m[0] - 0.04)


@pytest.mark.parametrize("tool", [Tool.T1, Tool.T2])
def test_outer_joints_break_away_above_their_coulomb_friction(tool: Tool) -> None:
    """Stribeck: more friction at a creep than when moving; odd in velocity (offset aside)."""
    fr = draw_dynamics(np.random.default_rng(3), tool).outer_friction
    v_s = np.asarray(STRIBECK_VELOCITY)
    creep, moving = np.stack([1.5 * np.asarray(fr.smoothing_velocity), 5.0 * v_s])
    viscous = np.asarray(fr.viscous)
    offset = np.asarray(fr.offset)
    coulomb = np.asarray(fr.coulomb)
    slow = fr.effort(creep[None, :])[0] - viscous * creep - offset
    fast = fr.effort(moving[None, :])[0] - viscous * moving - offset
    assert np.all(slow > 1.4 * coulomb * np.tanh(1.5))
    np.testing.assert_allclose(fast, coulomb, rtol=1e-3)
    back = fr.effort(-creep[None, :])[0] - offset
    np.testing.assert_allclose(back, -(slow + viscous * creep))
