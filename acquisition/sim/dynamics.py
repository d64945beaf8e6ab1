"""Joint efforts, the tracking controller, and the dVRK's own wrench estimate.

The effort the motors deliver (joint space, N·m; N for insertion):

    τ = M·q̈ + g(q) + τ_friction(q̇) + τ_spring(q) + J_bᵀ·w_tip

- ``M``: a diagonal of effective inertias (motor inertia reflected through the drives).
- ``g(q)``: gravity of the insertion carriage and tool, a point mass on the shaft behind the
  RCM (it moves with insertion), plus a residual imbalance of the counterweighted parallelogram
  on outer pitch and yaw.
- Friction: joints 1-3 per joint, ``F_c·tanh(q̇/ε) + F_v·q̇ + F_o`` plus a Stribeck hump at low
  speed (breakaway friction above the Coulomb level, see ``STRIBECK``); the cable-driven tool
  (roll, wrist pitch, wrist yaw, jaw) in *actuator* space, mapped to joints through the tool's
  coupling ``C`` (joint = C · actuator, so τ_joint = C⁻ᵀ·τ_actuator). T2 has its own coupling,
  its own friction (the cannula seal acts on a different shaft; its wrist cables differ) and
  its own roll spring, so the same tip force shows up as different joint efforts.
- Load-dependent friction: the drives (capstans, cables, the insertion stage's bearings and
  the shaft in its cannula) lose a fraction of the load they transmit, so each joint's Coulomb
  friction grows with its external effort, ``c_L·|J_bᵀ·w_tip|·tanh(q̇/ε)`` (a transmission
  efficiency of about 75-95 %). It is zero in free space, so a model identified there (the
  physics baseline) cannot see it, while a network trained on contact data can learn it.
- Position-dependent effort ripple on joints 1-3, ``A·sin(2π·q/λ + φ)``: the cables wrapping
  on their capstans, the counterweight's and the sterile adapter's springs, and the insertion
  stage's cable tension make the effort to hold the arm vary along its travel with periods far
  shorter than the gravity terms'. It is a property of the arm (the same in every clip and for
  both tools); a linear-in-parameters gravity and friction model has no term for it.
- ``w_tip``: the wrench the tool applies to the tissue, in the tool-tip (body) frame.

What the dVRK *reports* as effort is not ``τ`` but its motor currents times the nominal torque
constants and drive ratios (``effort_scale``): each joint's real constant and its cable
transmission's efficiency differ from the nominal by several per cent, a fixed property of the
arm (joints 1-3) and of the tool's cables (joints 4-6), drifting by about 1 % from session to
session as the motors warm. In free space the identified model simply absorbs the scale; in
contact the external part ``J_bᵀ·w_tip`` is reported scaled, so a force mapped back through
``pinv(J_bᵀ)`` is off in proportion to the force itself. Only contact data with a force sensor
reveals it.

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

from acquisition.kinematics import (
    INSERTION_OFFSET_M,
    Chain,
    ToolKinematics,
    body_jacobian,
    frame_chain,
)
from schemas.conditions import Tool

F64 = npt.NDArray[np.float64]

GRAVITY_MPS2 = 9.81
#: Load-dependent Coulomb friction c_L per joint (outer yaw, pitch, insertion, roll, wrist
#: pitch, wrist yaw): the insertion stage and the cable-driven wrist lose most. T2's shaft sits
#: tighter in the cannula and its wrist cables run over smaller pulleys.
LOAD_FRICTION = {
    Tool.T1: (0.04, 0.04, 0.18, 0.08, 0.10, 0.10),
    Tool.T2: (0.04, 0.04, 0.24, 0.10, 0.14, 0.14),
}
#: The arm's effort ripple (A, λ, φ) on outer yaw (N·m, rad), outer pitch (N·m, rad) and
#: insertion (N, m): about 0.1 N at the tip over a few centimetres of travel.
EFFORT_RIPPLE = ((0.012, 0.25, 0.7), (0.015, 0.2, 2.1), (0.12, 0.025, 4.0))
#: σ of the per-session joint calibration error (``ArmDynamics.encoder_offset``): outer yaw and
#: pitch 2 mrad (0.3 mm at the tip), insertion 1.5 mm, roll and wrist 10 mrad; drawn within 2σ.
ENCODER_OFFSET_SIGMA = (0.002, 0.002, 0.0015, 0.01, 0.01, 0.01)
#: Reported over delivered effort per joint (``ArmDynamics.effort_scale``): the arm's outer
#: yaw, pitch and insertion (the same with either tool), then the tool's roll, wrist pitch and
#: wrist yaw; varied by ``EFFORT_SCALE_DRIFT`` (σ, relative) per session.
EFFORT_SCALE = {
    Tool.T1: (0.92, 1.08, 1.12, 1.07, 0.91, 1.1),
    Tool.T2: (0.92, 1.08, 1.12, 0.9, 1.12, 0.93),
}
EFFORT_SCALE_DRIFT = 0.01
#: Stribeck friction of joints 1-3 (``Friction.stribeck``): breakaway friction about 1.8 times
#: the Coulomb level, fading above v_s (0.03 rad/s, 4 mm/s of insertion). Palpation presses and
#: holds run at these speeds, free-space moves above them, so a model identified in free space
#: with one Coulomb level misses it where the force is.
STRIBECK = {Tool.T1: (0.035, 0.05, 0.36), Tool.T2: (0.035, 0.05, 0.6)}
STRIBECK_VELOCITY = (0.03, 0.03, 0.004)


@dataclass(frozen=True)
class Friction:
    """Coulomb, viscous, offset and Stribeck friction of a set of joints or actuators.

    ``(F_c + F_s·exp(-(q̇/v_s)²))·tanh(q̇/ε) + F_v·q̇ + F_o``: the Stribeck term ``F_s`` is the
    extra breakaway friction of a drive at low speed, gone by a few ``v_s``.
    """

    coulomb: tuple[float, ...]
    viscous: tuple[float, ...]
    offset: tuple[float, ...]
    smoothing_velocity: tuple[float, ...]
    """ε of tanh(q̇/ε): rad/s, or m/s for insertion."""
    stribeck: tuple[float, ...] = ()
    """F_s per joint (empty: none), N·m or N."""
    stribeck_velocity: tuple[float, ...] = ()
    """v_s per joint, rad/s or m/s."""

    def effort(self, velocity: F64) -> F64:
        """Friction effort (n, k) for velocities (n, k)."""
        fc = np.asarray(self.coulomb)
        fv = np.asarray(self.viscous)
        fo = np.asarray(self.offset)
        eps = np.asarray(self.smoothing_velocity)
        if self.stribeck:
            vs = np.asarray(self.stribeck_velocity)
            fc = fc + np.asarray(self.stribeck) * np.exp(-((velocity / vs) ** 2))
        out: F64 = fc * np.tanh(velocity / eps) + fv * velocity + fo
        return out

    def scaled(self, factors: F64) -> Friction:
        """The same friction with each Coulomb, viscous and offset term multiplied by a factor
        (the Stribeck term scales with the Coulomb one)."""
        f = [float(x) for x in np.asarray(factors)]
        k = len(self.coulomb)
        return Friction(
            coulomb=tuple(self.coulomb[i] * f[i] for i in range(k)),
            viscous=tuple(self.viscous[i] * f[k + i] for i in range(k)),
            offset=tuple(self.offset[i] * f[2 * k + i] for i in range(k)),
            smoothing_velocity=self.smoothing_velocity,
            stribeck=tuple(self.stribeck[i] * f[i] for i in range(len(self.stribeck))),
            stribeck_velocity=self.stribeck_velocity,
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
    ripple: tuple[tuple[float, float, float], ...] = ((0.0, 1.0, 0.0),) * 3
    """(A, λ, φ) per joint 1-3 of the effort ripple ``A·sin(2π·q/λ + φ)`` (N·m or N; rad or m)."""
    load_friction: tuple[float, ...] = (0.0,) * 6
    """c_L per joint 1-6: Coulomb friction per unit of external joint effort (dimensionless)."""
    encoder_offset: tuple[float, ...] = (0.0,) * 6
    """Calibration error of the reported joint positions, joints 1-6 (rad; m for insertion).

    The dVRK homes its joints on every power-up from potentiometers, so the positions it reports
    (and the pose, Jacobian and gravity model it computes from them) are off the true ones by a
    small constant per session: its tip position is accurate to a few millimetres only. Without
    it the reported insertion would give the indentation to micrometres, and a network could
    read the force off the position with the stiffness of the training material alone."""

    effort_scale: tuple[float, ...] = (1.0,) * 6
    """Reported / delivered effort, joints 1-6 (current sensing and nominal torque constants)."""

    def as_parameters(self) -> dict[str, float | str]:
        """For ``SimulationTruth.parameters``."""
        out: dict[str, float | str] = {
            "arm_tool": str(self.tool),
            "arm_carriage_mass_kg": self.carriage_mass_kg,
            "arm_model_carriage_mass_kg": self.model_carriage_mass_kg,
            "arm_roll_spring_nm_per_rad": self.roll_spring_nm_per_rad,
            "arm_servo_lag_s": self.servo_lag_s,
        }
        for i, (amplitude, period, phase) in enumerate(self.ripple):
            out[f"arm_ripple_q{i + 1}_amplitude"] = amplitude
            out[f"arm_ripple_q{i + 1}_period"] = period
            out[f"arm_ripple_q{i + 1}_phase_rad"] = phase
        for i, value in enumerate(self.load_friction):
            out[f"arm_load_friction_q{i + 1}"] = value
        for i, value in enumerate(self.encoder_offset):
            out[f"arm_encoder_offset_q{i + 1}"] = value
        for i, value in enumerate(self.effort_scale):
            out[f"arm_effort_scale_q{i + 1}"] = value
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
        stribeck=STRIBECK[Tool.T1],
        stribeck_velocity=STRIBECK_VELOCITY,
    ),
    # The Maryland shaft runs through the cannula seal with more drag and a different offset.
    Tool.T2: Friction(
        coulomb=(0.045, 0.06, 0.8),
        viscous=(0.05, 0.06, 3.5),
        offset=(0.01, -0.02, 0.3),
        smoothing_velocity=(0.01, 0.01, 0.002),
        stribeck=STRIBECK[Tool.T2],
        stribeck_velocity=STRIBECK_VELOCITY,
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
        ripple=EFFORT_RIPPLE,
        load_friction=tuple(
            float(v) for v in np.asarray(LOAD_FRICTION[tool]) * rng.uniform(0.9, 1.1, size=6)
        ),
        encoder_offset=tuple(
            float(v)
            for v in np.clip(rng.normal(0.0, 1.0, 6), -2.0, 2.0) * np.asarray(ENCODER_OFFSET_SIGMA)
        ),
        effort_scale=tuple(
            float(v)
            for v in np.asarray(EFFORT_SCALE[tool])
            * (1.0 + EFFORT_SCALE_DRIFT * np.clip(rng.normal(0.0, 1.0, 6), -2.0, 2.0))
        ),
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
    for j, (amplitude, period, phase) in enumerate(dyn.ripple):
        tau[:, j] += amplitude * np.sin(2.0 * np.pi * q[:, j] / period + phase)
    external = np.einsum("nji,nj->ni", jac, wrench_body)
    tau += external
    eps = np.concatenate(
        [dyn.outer_friction.smoothing_velocity, dyn.tool_friction.smoothing_velocity[:3]]
    )
    tau += np.asarray(dyn.load_friction) * np.abs(external) * np.tanh(qd / eps)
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
