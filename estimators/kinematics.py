"""The arm's kinematics for the physics baseline: the dynamics regressor, q̈, and frame changes.

Joint-space dynamics, linear in its parameters, per arm joint (joints 1-6; the jaw is left
out)::

    τ_j ≈ φ_j(q, q̇, q̈) · θ_j

The regressor ``φ_j`` (names in :func:`feature_names`):

- joints 1-3 (outer yaw, outer pitch, insertion): ``offset`` (F_o), ``viscous`` (q̇_j),
  ``coulomb`` (tanh(q̇_j/ε)), ``inertia`` (q̈_j), and gravity terms of the counterweighted
  parallelogram and the insertion carriage: the products ``s1 c1 s2 c2 s1c2 c1c2 s1s2 c1s2`` of
  sin/cos of q1 and q2 (the direction of the shaft), each alone and times the insertion q3 (the
  carriage's lever arm moves with insertion), plus ``q3``;
- joints 4-6 (roll, wrist pitch, wrist yaw: cable-driven, so their friction couples through
  the tool's actuator coupling): ``offset``, ``inertia`` (q̈_j), ``spring`` (q_j: the roll
  spring), and viscous and Coulomb terms of the velocities of joints 4-6 and of the jaw (its
  cables share the wrist's actuators; the jaw's own effort is not used).

q̈ comes from q̇ low-passed (zero-phase Butterworth) and differentiated against the row
timestamps, per clip (:func:`joint_acceleration`).

Frames: a force in the tool-tip (body) frame goes to the PSM base frame with the tip
orientation (:func:`body_to_base`); a constant 3×3 base→sensor map is fitted by orthogonal
Procrustes (:func:`fit_frame_map`). The fit itself is :mod:`estimators.physics`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from estimators.errors import EstimatorError
from schemas.filters import butter_sos, sosfiltfilt
from schemas.rotations import quaternion_to_matrix

F64 = npt.NDArray[np.float64]

#: Arm joints used by the baseline (0-based: q1..q6; the jaw is excluded).
N_ARM = 6

#: The base→sensor map allowed: any orthogonal matrix, a rotation (det +1), or the identity.
FrameMap = Literal["orthogonal", "rotation", "none"]

_TRIG_NAMES = ("s1", "c1", "s2", "c2", "s1c2", "c1c2", "s1s2", "c1s2")


# --------------------------------------------------------------------------------------------
# The regressor


def feature_names(joint: int) -> list[str]:
    """Regressor column names of arm joint ``joint`` (0-based, 0..5)."""
    if not 0 <= joint < N_ARM:
        raise EstimatorError(f"arm joint {joint} out of range 0..{N_ARM - 1}")
    if joint < 3:
        return [
            "offset",
            "viscous",
            "coulomb",
            "inertia",
            *(f"g:{t}" for t in _TRIG_NAMES),
            "g:q3",
            *(f"g:q3*{t}" for t in _TRIG_NAMES),
        ]
    return [
        "offset",
        "inertia",
        "spring",
        *(f"viscous:q{k + 1}" for k in range(3, 7)),
        *(f"coulomb:q{k + 1}" for k in range(3, 7)),
    ]


def regressor(q: F64, qd: F64, qdd: F64, joint: int, coulomb_velocity: float) -> F64:
    """Regressor matrix (n, p) of arm joint ``joint`` (0-based).

    ``q`` (n, ≥6) and ``qdd`` (n, ≥6) of joints 1..6; ``qd`` (n, 7) of joints 1..6 and the jaw.
    """
    if qd.shape[1] < 7:
        raise EstimatorError(f"regressor needs 7 joint velocities (jaw last), got {qd.shape[1]}")
    n = q.shape[0]
    ones = np.ones(n)
    if joint < 3:
        s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
        s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
        trig = [s1, c1, s2, c2, s1 * c2, c1 * c2, s1 * s2, c1 * s2]
        q3 = q[:, 2]
        cols = [
            ones,
            qd[:, joint],
            np.tanh(qd[:, joint] / coulomb_velocity),
            qdd[:, joint],
            *trig,
            q3,
            *(q3 * t for t in trig),
        ]
    else:
        cols = [
            ones,
            qdd[:, joint],
            q[:, joint],
            *(qd[:, k] for k in range(3, 7)),
            *(np.tanh(qd[:, k] / coulomb_velocity) for k in range(3, 7)),
        ]
    return np.column_stack(cols)


def joint_acceleration(qd: F64, time_s: F64, lowpass_hz: float, order: int) -> F64:
    """q̈ (n, k) of one clip: q̇ (n, k) low-passed (zero phase) and differentiated in time.

    Clips too short for the filter's padding are differentiated unfiltered; a single row gets
    zero acceleration.
    """
    n = qd.shape[0]
    if n < 2:
        return np.zeros_like(qd)
    dt = np.diff(time_s)
    if np.any(dt <= 0):
        raise EstimatorError("timestamps must increase within a clip to differentiate q̇")
    rate_hz = 1.0 / float(np.median(dt))
    smooth = qd
    if lowpass_hz < 0.5 * rate_hz:
        sos = butter_sos(order, lowpass_hz, fs=rate_hz)
        padlen = 3 * (2 * len(sos) + 1)
        if n > padlen:
            smooth = sosfiltfilt(sos, qd, axis=0)
    return np.asarray(np.gradient(smooth, time_s, axis=0), dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Frames


def body_to_base(force_body_n: F64, quat_xyzw: F64) -> F64:
    """Force (n, 3) from the tool-tip (body) frame to the PSM base frame."""
    out = np.einsum("nij,nj->ni", quaternion_to_matrix(quat_xyzw), force_body_n)
    return np.asarray(out, dtype=np.float64)


def fit_frame_map(source_n: F64, target_n: F64, kind: FrameMap) -> F64:
    """The 3×3 matrix M minimising ‖M·source − target‖ over rows (orthogonal Procrustes)."""
    if kind == "none" or source_n.shape[0] == 0:
        return np.eye(3)
    u, _, vt = np.linalg.svd(target_n.T @ source_n)
    if kind == "rotation" and np.linalg.det(u @ vt) < 0:
        u[:, -1] *= -1.0
    return np.asarray(u @ vt, dtype=np.float64)
