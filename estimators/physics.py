"""The physics-based baseline and the dVRK's own estimate, on a dataset's rows (contract 4).

The joint-space dynamics ``τ_j ≈ φ_j(q, q̇, q̈) · θ_j`` (regressor in
:mod:`estimators.kinematics`) are identified per arm joint (joints 1-6; the jaw is left out) by
least squares on free-space rows of the training clips. q̈ is computed per clip with the
low-pass of :attr:`PhysicsSettings.lowpass_hz`. Free space: sensor force norm below
:attr:`PhysicsSettings.free_force_n` and a clean row (``flags == 0``).

The tip force: the external joint effort ``τ − τ_model`` through the recorded body Jacobian,
``w = pinv(J_bᵀ)·(τ − τ_model)``, whose first three components are the force in the tool-tip
(body) frame, as the dVRK's own estimate. The labels are in the force sensor's frame, so the
body-frame force is rotated into the PSM base frame with the row's tip orientation (state
``qx qy qz qw``) and then mapped by a constant 3×3 matrix fitted on the training rows by
orthogonal Procrustes (least squares over orthogonal matrices; ``frame_map="rotation"``
restricts it to det +1, ``"none"`` keeps the base frame). An orthogonal map may include a sign
flip: a rig whose sensor reports the force on the tool rather than on the tissue needs one.

The dVRK's estimate (state ``psm_fx psm_fy psm_fz``, body frame) goes through the same two
frame steps (:func:`dvrk_estimate`). ``acq score`` gives it the physics baseline's base→sensor
map (one rig calibration for both rows); :func:`fit_dvrk_frame_map` fits one to the dVRK's own
estimate for when the dynamics cannot be identified (that map also absorbs some of the
estimate's pose-dependent bias, so it flatters it slightly).

A fitted model is saved as a run directory by :mod:`estimators.physics_run`, so ``acq score``
takes it beside the networks' runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from estimators.errors import EstimatorError
from estimators.kinematics import (
    F64,
    N_ARM,
    FrameMap,
    body_to_base,
    feature_names,
    fit_frame_map,
    joint_acceleration,
    regressor,
)
from schemas.features import SLICES
from schemas.manifest import Split

#: Columns the baseline reads from a split.
PHYSICS_COLUMNS: tuple[str, ...] = (
    "clip",
    "condition",
    "frame_index",
    "timestamp",
    "state",
    "force",
    "jacobian",
    "flags",
)


@dataclass(frozen=True)
class PhysicsSettings:
    """How the dynamics are identified."""

    free_force_n: float = 0.1
    """Rows whose sensor force norm is below this (N) count as free space."""
    coulomb_velocity: float = 0.01
    """ε of tanh(q̇/ε) (rad/s; m/s for insertion)."""
    lowpass_hz: float = 5.0
    """Cut-off of the zero-phase low-pass applied to q̇ before differentiating it."""
    lowpass_order: int = 4
    ridge: float = 0.0
    """Ridge weight on the column-normalised regressor; 0 gives plain least squares."""
    frame_map: FrameMap = "orthogonal"


@dataclass(frozen=True)
class ForcePredictions:
    """Per-row force estimates: ``force_n`` (n, 3) in N, sensor frame, with the row's keys."""

    force_n: F64
    clip: npt.NDArray[np.str_]
    frame_index: npt.NDArray[np.int64]
    condition: npt.NDArray[np.str_]


@dataclass(frozen=True)
class PhysicsModel:
    """Identified dynamics: one parameter vector per arm joint, and the sensor-frame map."""

    parameters: tuple[tuple[float, ...], ...]
    frame_matrix: tuple[tuple[float, ...], ...]
    settings: PhysicsSettings = field(default_factory=PhysicsSettings)
    fit_info: dict[str, Any] = field(default_factory=dict)

    def theta(self, joint: int) -> F64:
        """Parameters of joint ``joint`` (0-based), in ``kinematics.feature_names`` order."""
        return np.asarray(self.parameters[joint], dtype=np.float64)

    @property
    def frame(self) -> F64:
        """(3, 3) map from the PSM base frame to the sensor frame."""
        return np.asarray(self.frame_matrix, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Rows


@dataclass(frozen=True)
class ArmRows:
    """A split's rows as arrays, sorted by clip then frame, with q̈ computed per clip."""

    clip: npt.NDArray[np.str_]
    condition: npt.NDArray[np.str_]
    frame_index: npt.NDArray[np.int64]
    state: F64  # (n, 54)
    force_n: F64  # (n, 3) sensor frame
    jacobian: F64  # (n, 6, 6) body Jacobian, linear rows first
    flags: npt.NDArray[np.int64]
    qdd: F64  # (n, 6)

    @property
    def q(self) -> F64:
        """Joint positions q1..q6 (n, 6)."""
        return self.state[:, SLICES["joint_position"]][:, :N_ARM]

    @property
    def qd(self) -> F64:
        """Joint velocities q̇1..q̇6 and the jaw's (n, 7)."""
        return self.state[:, SLICES["joint_velocity"]]

    @property
    def tau(self) -> F64:
        """Measured joint efforts of joints 1..6 (n, 6), N·m (N for insertion)."""
        return self.state[:, SLICES["joint_effort"]][:, :N_ARM]

    @property
    def quaternion_xyzw(self) -> F64:
        """Tip orientation (n, 4), PSM base frame."""
        return self.state[:, SLICES["orientation"]]

    @property
    def dvrk_force_n(self) -> F64:
        """The dVRK's own force estimate (n, 3), body frame."""
        return self.state[:, SLICES["psm_force"]]


def read_split(root: Path, split: str, columns: Sequence[str]) -> pa.Table:
    """A split's rows, only ``columns`` (the dataset's shard reader); empty if it has none."""
    from dataset.shards import read_split as shard_reader

    table: pa.Table = shard_reader(root, Split(split), list(columns))
    return table


def _fixed(table: pa.Table, name: str, width: int) -> F64:
    col = table.column(name).combine_chunks()
    values = np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    if values.size != len(table) * width:
        raise EstimatorError(f"column {name!r}: expected {width} values per row")
    return values.reshape(len(table), width)


def arm_rows(table: pa.Table, settings: PhysicsSettings) -> ArmRows:
    """Arrays of a table with :data:`PHYSICS_COLUMNS`, sorted by clip and frame, q̈ per clip."""
    missing = [c for c in PHYSICS_COLUMNS if c not in table.column_names]
    if missing:
        raise EstimatorError(f"rows lack the columns {missing} the physics baseline needs")
    clip = np.asarray(table.column("clip").to_pylist(), dtype=np.str_)
    frame = np.asarray(table.column("frame_index").to_numpy(), dtype=np.int64)
    order = np.lexsort((frame, clip))
    clip, frame = clip[order], frame[order]
    time_s = np.asarray(table.column("timestamp").to_numpy(), dtype=np.float64)[order]
    state = _fixed(table, "state", 54)[order]
    jac = _fixed(table, "jacobian", 36)[order].reshape(-1, 6, 6)
    qd = state[:, SLICES["joint_velocity"]][:, :N_ARM]
    qdd = np.zeros_like(qd)
    for name in np.unique(clip):
        idx = np.flatnonzero(clip == name)
        qdd[idx] = joint_acceleration(
            qd[idx], time_s[idx], settings.lowpass_hz, settings.lowpass_order
        )
    return ArmRows(
        clip=clip,
        condition=np.asarray(table.column("condition").to_pylist(), dtype=np.str_)[order],
        frame_index=frame,
        state=state,
        force_n=_fixed(table, "force", 3)[order],
        jacobian=jac,
        flags=np.asarray(table.column("flags").to_numpy(), dtype=np.int64)[order],
        qdd=qdd,
    )


# --------------------------------------------------------------------------------------------
# Fit and predict


def _free_mask(rows: ArmRows, settings: PhysicsSettings) -> npt.NDArray[np.bool_]:
    norm = np.linalg.norm(rows.force_n, axis=1)
    finite = np.all(np.isfinite(rows.state), axis=1) & np.all(np.isfinite(rows.force_n), axis=1)
    mask = (norm < settings.free_force_n) & (rows.flags == 0) & finite
    return np.asarray(mask, dtype=np.bool_)


def _solve(phi: F64, tau: F64, ridge: float) -> F64:
    if ridge <= 0.0:
        theta, *_ = np.linalg.lstsq(phi, tau, rcond=None)
        return np.asarray(theta, dtype=np.float64)
    scale = np.linalg.norm(phi, axis=0) / math.sqrt(phi.shape[0])
    scale[scale == 0] = 1.0
    a = np.vstack([phi / scale, math.sqrt(ridge) * np.eye(phi.shape[1])])
    b = np.concatenate([tau, np.zeros(phi.shape[1])])
    theta, *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.asarray(theta / scale, dtype=np.float64)


def model_efforts(model: PhysicsModel, rows: ArmRows) -> F64:
    """τ_model (n, 6) of the identified dynamics on ``rows``."""
    out = np.zeros((len(rows.clip), N_ARM))
    for j in range(N_ARM):
        phi = regressor(rows.q, rows.qd, rows.qdd, j, model.settings.coulomb_velocity)
        out[:, j] = phi @ model.theta(j)
    return out


def tip_force_body(rows: ArmRows, tau_model: F64) -> F64:
    """Body-frame tip force (n, 3): the first three components of pinv(J_bᵀ)·(τ − τ_model)."""
    residual = rows.tau - tau_model
    pinv = np.linalg.pinv(np.swapaxes(rows.jacobian, 1, 2))
    wrench = np.einsum("nij,nj->ni", pinv, residual)
    return np.asarray(wrench[:, :3], dtype=np.float64)


def fit(rows: ArmRows, settings: PhysicsSettings | None = None) -> PhysicsModel:
    """Identify the dynamics on the free-space rows of ``rows`` and fit the frame map."""
    settings = settings or PhysicsSettings()
    free = _free_mask(rows, settings)
    n_free = int(free.sum())
    n_params = max(len(feature_names(j)) for j in range(N_ARM))
    if n_free < n_params:
        raise EstimatorError(
            f"only {n_free} free-space rows (sensor force below {settings.free_force_n} N); "
            f"the dynamics need at least {n_params}"
        )
    params: list[tuple[float, ...]] = []
    residual_rms: list[float] = []
    for j in range(N_ARM):
        phi = regressor(rows.q[free], rows.qd[free], rows.qdd[free], j, settings.coulomb_velocity)
        tau = rows.tau[free, j]
        theta = _solve(phi, tau, settings.ridge)
        params.append(tuple(float(v) for v in theta))
        residual_rms.append(float(np.sqrt(np.mean((phi @ theta - tau) ** 2))))
    partial = PhysicsModel(
        parameters=tuple(params), frame_matrix=tuple(map(tuple, np.eye(3))), settings=settings
    )
    clean = (rows.flags == 0) & np.all(np.isfinite(rows.state), axis=1)
    body = tip_force_body(rows, model_efforts(partial, rows))
    base = body_to_base(body, rows.quaternion_xyzw)
    frame = fit_frame_map(base[clean], rows.force_n[clean], settings.frame_map)
    return PhysicsModel(
        parameters=tuple(params),
        frame_matrix=tuple(tuple(float(v) for v in r) for r in frame),
        settings=settings,
        fit_info={
            "free_rows": n_free,
            "rows": len(rows.clip),
            "clips": sorted(set(rows.clip.tolist())),
            "residual_rms": residual_rms,
        },
    )


def estimate(model: PhysicsModel, rows: ArmRows) -> F64:
    """Sensor-frame tip force (n, 3), N, for ``rows`` (in ``rows``' order)."""
    body = tip_force_body(rows, model_efforts(model, rows))
    return np.asarray(body_to_base(body, rows.quaternion_xyzw) @ model.frame.T, dtype=np.float64)


def predictions(rows: ArmRows, force_n: F64) -> ForcePredictions:
    """Wrap per-row forces with the rows' keys."""
    return ForcePredictions(
        force_n=force_n, clip=rows.clip, frame_index=rows.frame_index, condition=rows.condition
    )


def fit_dvrk_frame_map(rows: ArmRows, kind: FrameMap = "orthogonal") -> F64:
    """The constant base→sensor map for the dVRK's own estimate, fitted on ``rows``."""
    clean = (rows.flags == 0) & np.all(np.isfinite(rows.state), axis=1)
    base = body_to_base(rows.dvrk_force_n, rows.quaternion_xyzw)
    return fit_frame_map(base[clean], rows.force_n[clean], kind)


def dvrk_estimate(rows: ArmRows, frame: F64) -> F64:
    """The dVRK's own force estimate (n, 3) mapped to the sensor frame."""
    base = body_to_base(rows.dvrk_force_n, rows.quaternion_xyzw)
    return np.asarray(base @ frame.T, dtype=np.float64)


def load_rows(dataset_root: Path, split: str, settings: PhysicsSettings | None = None) -> ArmRows:
    """Read a split's rows for the baseline."""
    return arm_rows(read_split(dataset_root, split, PHYSICS_COLUMNS), settings or PhysicsSettings())


def fit_dataset(
    dataset_root: Path, settings: PhysicsSettings | None = None, split: str = "train"
) -> PhysicsModel:
    """Identify the dynamics on a dataset's ``split`` (train by default)."""
    settings = settings or PhysicsSettings()
    model = fit(load_rows(dataset_root, split, settings), settings)
    model.fit_info["dataset"] = str(dataset_root)
    model.fit_info["split"] = split
    return model


def predict(model: PhysicsModel, dataset_root: Path, split: str) -> ForcePredictions:
    """The baseline's sensor-frame force on every row of a split."""
    rows = load_rows(dataset_root, split, model.settings)
    return predictions(rows, estimate(model, rows))
