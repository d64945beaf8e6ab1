"""The 54-feature state vector of contract 2 and the study's two ablation groups."""

from __future__ import annotations

from enum import StrEnum

_J = range(1, 8)

#: The state feature names, in contract 2's fixed order.
STATE_FEATURES: tuple[str, ...] = (
    "px",
    "py",
    "pz",
    "qx",
    "qy",
    "qz",
    "qw",
    "vx",
    "vy",
    "vz",
    "wx",
    "wy",
    "wz",
    *(f"q{j}" for j in _J),
    *(f"vq{j}" for j in _J),
    *(f"tq{j}" for j in _J),
    *(f"q{j}d" for j in _J),
    *(f"tq{j}d" for j in _J),
    "psm_fx",
    "psm_fy",
    "psm_fz",
    "psm_tx",
    "psm_ty",
    "psm_tz",
)

N_STATE = len(STATE_FEATURES)

#: Label names (sensor force, N) and the sensor torque kept beside them (N·m).
FORCE_LABELS: tuple[str, ...] = ("fx", "fy", "fz")
TORQUE_NAMES: tuple[str, ...] = ("tx", "ty", "tz")

#: Slices of contract 2.
SLICES: dict[str, slice] = {
    "position": slice(0, 3),
    "orientation": slice(3, 7),
    "linear_velocity": slice(7, 10),
    "angular_velocity": slice(10, 13),
    "joint_position": slice(13, 20),
    "joint_velocity": slice(20, 27),
    "joint_effort": slice(27, 34),
    "joint_position_desired": slice(34, 41),
    "joint_effort_desired": slice(41, 48),
    "psm_force": slice(48, 51),
    "psm_torque": slice(51, 54),
}


class Ablation(StrEnum):
    """The study's feature removals."""

    KINEMATIC = "kinematic"
    FORCE = "force"


def _indices(*names: str) -> tuple[int, ...]:
    out: list[int] = []
    for name in names:
        s = SLICES[name]
        out.extend(range(s.start, s.stop))
    return tuple(sorted(out))


#: "No kinematics" zeroes p, o, v, w, q, q̇ and q_des.
KINEMATIC_GROUP: tuple[int, ...] = _indices(
    "position",
    "orientation",
    "linear_velocity",
    "angular_velocity",
    "joint_position",
    "joint_velocity",
    "joint_position_desired",
)

#: "No force" zeroes q_des, τ, τ_des, f and t.
FORCE_GROUP: tuple[int, ...] = _indices(
    "joint_position_desired",
    "joint_effort",
    "joint_effort_desired",
    "psm_force",
    "psm_torque",
)

#: Indices zeroed by each ablation.
ABLATION_INDICES: dict[Ablation, tuple[int, ...]] = {
    Ablation.KINEMATIC: KINEMATIC_GROUP,
    Ablation.FORCE: FORCE_GROUP,
}
