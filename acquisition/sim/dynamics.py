"""Joint efforts, the tracking controller, and the dVRK's own wrench estimate.

The effort the motors deliver (joint space, N·m; N for insertion):

    τ = M·q̈ + g(q) + τ_friction(q̇) + τ_spring(q) + J_bᵀ·w_tip

- ``M``: a diagonal of effective inertias (motor inertia reflected through the drives).
- ``g(q)``: gravity of the insertion carriage and tool, a point mass on the shaft behind the
  RCM (it moves with insertion), plus a residual imbalance of the counterweighted parallelogram
  on outer pitch and yaw.
- Friction: joints 1-3 per joint, ``F_c·tanh(q̇/ε) + F_v·q̇ + F_o``; the cable-driven tool
  (roll, wrist pitch, wrist yaw, jaw) in *actuator* space, mapped to joints through the tool's
  coupling ``C`` (joint = C · actuator, so τ_joint = C⁻ᵀ·τ_actuator). T2 has its own coupling,
  its own friction (the cannula seal acts on a different shaft; its wrist cables differ) and
  its own roll spring, so the same tip force shows up as different joint efforts.
- ``w_tip``: the wrench the tool applies to the tissue, in the tool-tip (body) frame.

The controller: ``setpoint_js`` leads the measured position by a few ms (the servo lag) and
differs from it by the load over the servo stiffness, ``(τ − g_model)/K_p`` (so measured
positions deflect under load). Desired efforts are the controller's command (the delivered
effort, plus a little noise of its own); measured efforts add current-sensing noise.

The dVRK's wrench estimate is ``pinv(J_bᵀ)·(τ_measured − g_model(q))``: its gravity model has a
lighter tool and no parallelogram residual, and it compensates no friction or inertia, so it is
biased (most along the shaft, where the insertion friction and the carriage's weight act) and
noisy (wrist effort noise is amplified by the short wrist lever).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from acquisition.sim.kinematics import (
    INSERTION_OFFSET_M,
    Chain,
    ToolKinematics,
    body_jacobian,
    frame_chain,
)
from schemas.conditions import Tool

F64 = npt.NDArray[np.float64]

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class Friction:
    """Coulomb, viscous and offset friction of a set of joints or actuators."""

    coulomb: tuple[float, ...]
    viscous: tuple[float, ...]
    offset: tuple[float, ...]
    smoothing_velocity: tuple[float, ...]
    """ε of tanh(q̇/ε): rad/s, or m/s for insertion."""

    def effort(self, velocity: F64) -> F64:
        """Friction effort (n, k) for velocities (n, k)."""
        fc = np.asarray(self.coulomb)
        fv = np.asarray(self.viscous)
        fo = np.asarray(self.offset)
        eps = np.asarray(self.smoothing_velocity)
        out: F64 = fc * np.tanh(velocity / eps) + fv * velocity + fo
        return out

    def scaled(self, factors: F64) -> Friction:
        """The same friction with each Coulomb, viscous and offset term multiplied by a factor."""
        f = [float(x) for x in np.asarray(factors)]
        k = len(self.coulomb)
        return Friction(
            coulomb=tuple(self.coulomb[i] * f[i] for i in range(k)),
            viscous=tuple(self.viscous[i] * f[k + i] for i in range(k)),
            offset=tuple(self.offset[i] * f[2 * k + i] for i in range(k)),
            smoothing_velocity=self.smoothing_velocity,
        )


@dataclass(frozen=True)
class ArmDynamics:
    """One clip's arm-and-tool dynamics (SI units)."""

    tool: Tool
    inertia: tuple[float, ...]
    """Diagonal effective inertia: joints 1-6 then jaw (kg·m², kg for insertion)."""
    carriage_mass_kg: float
    carriage_offset_m: float
    """Carriage centre of mass along the shaft from the insertion frame origin, m."""
    parallelogram_residual_nm: tuple[float, float]
    """Residual gravity imbalance amplitudes on outer yaw and outer pitch, N·m."""
    model_carriage_mass_kg: float
    model_carriage_offset_m: float
    outer_friction: Friction
    """Joints 1-3."""
    tool_friction: Friction
    """Actuators of roll, wrist pitch, wrist yaw, jaw."""
    roll_spring_nm_per_rad: float
    servo_stiffness: tuple[float, ...]
    """K_p per joint 1-6 then jaw (N·m/rad; N/m for insertion)."""
    servo_lag_s: float
    effort_noise: tuple[float, ...]
    """Measured-effort noise σ, joints 1-6 then jaw."""
    position_noise: tuple[float, ...]
    velocity_noise: tuple[float, ...]
    jaw_grip_stiffness_nm_per_rad: float
    """Jaw effort per radian of squeeze (setpoint below the jaw's angle on the tissue)."""

    def as_parameters(self) -> dict[str, float | str]:
        """For ``SimulationTruth.parameters``."""
        out: dict[str, float | str] = {
            "arm_tool": str(self.tool),
            "arm_carriage_mass_kg": self.carriage_mass_kg,
            "arm_model_carriage_mass_kg": self.model_carriage_mass_kg,
            "arm_roll_spring_nm_per_rad": self.roll_spring_nm_per_rad,
            "arm_servo_lag_s": self.servo_lag_s,
        }
        for i, name in enumerate(("yaw", "pitch", "insertion")):
            out[f"arm_friction_coulomb_{name}"] = self.outer_friction.coulomb[i]
            out[f"arm_friction_viscous_{name}"] = self.outer_friction.viscous[i]
            out[f"arm_friction_offset_{name}"] = self.outer_friction.offset[i]
        for i, name in enumerate(("roll", "wrist_pitch", "wrist_yaw", "jaw")):
            out[f"tool_friction_coulomb_{name}"] = self.tool_friction.coulomb[i]
            out[f"tool_friction_viscous_{name}"] = self.tool_friction.viscous[i]
            out[f"tool_friction_offset_{name}"] = self.tool_friction.offset[i]
        return out


_OUTER_FRICTION = {
    Tool.T1: Friction(
        coulomb=(0.045, 0.06, 0.45),
        viscous=(0.05, 0.06, 2.0),
        offset=(0.01, -0.02, -0.4),
        smoothing_velocity=(0.01, 0.01, 0.002),
    ),
    # The Maryland shaft runs through the cannula seal with more drag and a different offset.
    Tool.T2: Friction(
        coulomb=(0.045, 0.06, 0.8),
        viscous=(0.05, 0.06, 3.5),
        offset=(0.01, -0.02, 0.3),
        smoothing_velocity=(0.01, 0.01, 0.002),
    ),
}
_TOOL_FRICTION = {
    Tool.T1: Friction(
        coulomb=(0.004, 0.006, 0.005, 0.005),
        viscous=(0.002, 0.003, 0.003, 0.003),
        offset=(0.001, 0.0015, -0.001, 0.0),
        smoothing_velocity=(0.05, 0.05, 0.05, 0.05),
    ),
    Tool.T2: Friction(
        coulomb=(0.006, 0.010, 0.009, 0.007),
        viscous=(0.003, 0.005, 0.005, 0.004),
        offset=(-0.002, 0.003, 0.002, 0.001),
        smoothing_velocity=(0.05, 0.05, 0.05, 0.05),
    ),
}


def draw_dynamics(rng: np.random.Generator, tool: Tool) -> ArmDynamics:
    """One clip's dynamics: nominal values of the tool, friction varied ±10 % per clip."""
    outer = _OUTER_FRICTION[tool].scaled(rng.uniform(0.9, 1.1, size=9))
    wrist = _TOOL_FRICTION[tool].scaled(rng.uniform(0.9, 1.1, size=12))
    mass = {Tool.T1: 0.32, Tool.T2: 0.30}[tool] * rng.uniform(0.97, 1.03)
    return ArmDynamics(
        tool=tool,
        inertia=(0.008, 0.008, 0.12, 2e-5, 1.5e-5, 1.5e-5, 1e-5),
        carriage_mass_kg=mass,
        carriage_offset_m=-0.02,
        parallelogram_residual_nm=(float(rng.uniform(-0.03, 0.03)), float(rng.uniform(0.02, 0.05))),
        model_carriage_mass_kg=0.30,
        model_carriage_offset_m=0.0,
        outer_friction=outer,
        tool_friction=wrist,
        roll_spring_nm_per_rad={Tool.T1: 0.012, Tool.T2: 0.02}[tool] * rng.uniform(0.9, 1.1),
        servo_stiffness=(150.0, 150.0, 3000.0, 3.0, 3.0, 3.0, 1.5),
        servo_lag_s=float(rng.uniform(0.003, 0.006)),
        effort_noise=(0.008, 0.008, 0.04, 0.0015, 0.0015, 0.0015, 0.0015),
        position_noise=(2e-5, 2e-5, 2e-6, 5e-5, 5e-5, 5e-5, 5e-5),
        velocity_noise=(2e-3, 2e-3, 2e-4, 5e-3, 5e-3, 5e-3, 5e-3),
        jaw_grip_stiffness_nm_per_rad=0.5,
    )


def gravity_effort(
    q: F64, chain: Chain, mass_kg: float, offset_m: float, residual_nm: tuple[float, float]
) -> F64:
    """Effort (n, 6) that holds the arm against gravity.

    A point mass on the insertion axis at ``q3 + INSERTION_OFFSET_M + offset_m`` from the RCM
    (negative: behind it, outside the patient), plus a residual parallelogram imbalance
    ``r1·sin q1`` on outer yaw and ``r2·sin(q2 + 0.3)`` on outer pitch.
    """
    n = q.shape[0]
    u = chain[2][2]  # insertion axis
    s = q[:, 2] + INSERTION_OFFSET_M + offset_m
    weight = mass_kg * GRAVITY_MPS2
    tau = np.zeros((n, 6))
    for i in range(2):
        z = chain[i][2]
        tau[:, i] = weight * s * np.cross(z, u)[:, 2]
    tau[:, 2] = weight * u[:, 2]
    tau[:, 0] += residual_nm[0] * np.sin(q[:, 0])
    tau[:, 1] += residual_nm[1] * np.sin(q[:, 1] + 0.3)
    return tau


def tool_friction_joint_effort(kin: ToolKinematics, dyn: ArmDynamics, velocity: F64) -> F64:
    """Friction of the cable-driven tool mapped to joints: (n, 4) roll, pitch, yaw, jaw."""
    coupling = np.asarray(kin.coupling)
    inverse = np.linalg.inv(coupling)
    actuator_velocity = velocity @ inverse.T
    actuator_effort = dyn.tool_friction.effort(actuator_velocity)
    return actuator_effort @ inverse  # τ_joint = C⁻ᵀ·τ_act, row-wise


@dataclass(frozen=True)
class JointEfforts:
    """Efforts on the physics grid (n samples): joints 1-6 and the jaw."""

    delivered: F64
    """(n, 6) the effort the motors deliver (noise-free)."""
    jaw_delivered: F64
    """(n,)"""
    gravity_model: F64
    """(n, 6) the dVRK's gravity compensation at the true q."""
    velocity: F64
    """(n, 6) true joint velocities."""
    jaw_velocity: F64


def joint_efforts(
    kin: ToolKinematics,
    dyn: ArmDynamics,
    q: F64,
    jaw: F64,
    jaw_setpoint: F64,
    wrench_body: F64,
    rate_hz: float,
) -> JointEfforts:
    """Efforts for a joint trajectory (n, 6) on a uniform grid, under the body wrench (n, 6)."""
    frames = frame_chain(kin, q)
    jac = body_jacobian(kin, q, frames)
    qd = np.gradient(q, axis=0) * rate_hz
    qdd = np.gradient(qd, axis=0) * rate_hz
    jd = np.gradient(jaw) * rate_hz
    jdd = np.gradient(jd) * rate_hz
    inertia = np.asarray(dyn.inertia)
    tau = qdd * inertia[:6]
    tau += gravity_effort(
        q, frames, dyn.carriage_mass_kg, dyn.carriage_offset_m, dyn.parallelogram_residual_nm
    )
    tau[:, :3] += dyn.outer_friction.effort(qd[:, :3])
    tool_vel = np.column_stack([qd[:, 3:6], jd])
    tool_f = tool_friction_joint_effort(kin, dyn, tool_vel)
    tau[:, 3:6] += tool_f[:, :3]
    tau[:, 3] += dyn.roll_spring_nm_per_rad * q[:, 3]
    tau += np.einsum("nji,nj->ni", jac, wrench_body)
    squeeze = np.maximum(jaw - jaw_setpoint, 0.0)
    jaw_tau = inertia[6] * jdd + tool_f[:, 3] - dyn.jaw_grip_stiffness_nm_per_rad * squeeze
    g_model = gravity_effort(
        q, frames, dyn.model_carriage_mass_kg, dyn.model_carriage_offset_m, (0.0, 0.0)
    )
    return JointEfforts(
        delivered=tau,
        jaw_delivered=jaw_tau,
        gravity_model=g_model,
        velocity=qd,
        jaw_velocity=jd,
    )


def wrench_estimate(jacobian: F64, effort: F64, gravity_model: F64) -> F64:
    """The dVRK's body wrench estimate (n, 6): ``pinv(J_bᵀ)·(τ − g_model)``."""
    residual = effort - gravity_model
    pinv = np.linalg.pinv(np.swapaxes(jacobian, 1, 2))
    wrench: F64 = np.einsum("nij,nj->ni", pinv, residual)
    return wrench
