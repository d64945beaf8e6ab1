"""The physics-based baseline and the dVRK's own estimate, on a dataset's rows (contract 4).

Joint-space dynamics, linear in its parameters, identified per arm joint (joints 1-6; the jaw is
left out) by least squares on free-space rows of the training clips::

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

q̈ comes from q̇ low-passed (zero-phase Butterworth, :attr:`PhysicsSettings.lowpass_hz`) and
differentiated against the row timestamps, per clip. Free space: sensor force norm below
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

A fitted model is a run directory holding ``physics.json`` (:func:`save_run`, :func:`load_run`),
so ``acq score`` takes it beside the networks' runs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pyarrow as pa
from scipy.signal import butter, sosfiltfilt

from estimators.errors import EstimatorError
from schemas.features import SLICES
from schemas.files import write_bytes_atomic
from schemas.manifest import Split

F64 = npt.NDArray[np.float64]

PHYSICS_FILE = "physics.json"
PHYSICS_VERSION = 1

#: Arm joints used by the baseline (0-based: q1..q6; the jaw is excluded).
N_ARM = 6

FrameMap = Literal["orthogonal", "rotation", "none"]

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

_TRIG_NAMES = ("s1", "c1", "s2", "c2", "s1c2", "c1c2", "s1s2", "c1s2")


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
        """Parameters of joint ``joint`` (0-based), in :func:`feature_names` order."""
        return np.asarray(self.parameters[joint], dtype=np.float64)

    @property
    def frame(self) -> F64:
        """(3, 3) map from the PSM base frame to the sensor frame."""
        return np.asarray(self.frame_matrix, dtype=np.float64)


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
        sos = butter(order, lowpass_hz, btype="low", fs=rate_hz, output="sos")
        padlen = 3 * (2 * len(sos) + 1)
        if n > padlen:
            smooth = sosfiltfilt(sos, qd, axis=0)
    return np.asarray(np.gradient(smooth, time_s, axis=0), dtype=np.float64)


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
# Frames


def quaternion_to_matrix(quat_xyzw: F64) -> F64:
    """Rotation matrices (n, 3, 3) from unit quaternions (n, 4) in x y z w order."""
    q = quat_xyzw / np.linalg.norm(quat_xyzw, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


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


# --------------------------------------------------------------------------------------------
# Run directories


def is_physics_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a fitted physics baseline."""
    return (run_dir / PHYSICS_FILE).is_file()


def to_json(model: PhysicsModel) -> dict[str, Any]:
    """The JSON document of ``physics.json``."""
    s = model.settings
    return {
        "kind": "physics",
        "version": PHYSICS_VERSION,
        "label": "physics",
        "settings": {
            "free_force_n": s.free_force_n,
            "coulomb_velocity": s.coulomb_velocity,
            "lowpass_hz": s.lowpass_hz,
            "lowpass_order": s.lowpass_order,
            "ridge": s.ridge,
            "frame_map": s.frame_map,
        },
        "joints": [
            {"joint": j + 1, "features": feature_names(j), "parameters": list(model.parameters[j])}
            for j in range(N_ARM)
        ],
        "frame_matrix": [list(r) for r in model.frame_matrix],
        "fit": model.fit_info,
    }


def from_json(doc: dict[str, Any], source: str) -> PhysicsModel:
    """Parse a ``physics.json`` document; errors name ``source``."""
    try:
        if doc.get("kind") != "physics" or doc.get("version") != PHYSICS_VERSION:
            raise EstimatorError(f"{source}: not a version {PHYSICS_VERSION} physics run")
        raw = doc["settings"]
        frame_map = raw["frame_map"]
        if frame_map not in ("orthogonal", "rotation", "none"):
            raise EstimatorError(f"{source}: settings.frame_map {frame_map!r} unknown")
        settings = PhysicsSettings(
            free_force_n=float(raw["free_force_n"]),
            coulomb_velocity=float(raw["coulomb_velocity"]),
            lowpass_hz=float(raw["lowpass_hz"]),
            lowpass_order=int(raw["lowpass_order"]),
            ridge=float(raw["ridge"]),
            frame_map=frame_map,
        )
        params: list[tuple[float, ...]] = []
        for j, entry in enumerate(doc["joints"]):
            if list(entry["features"]) != feature_names(j):
                raise EstimatorError(f"{source}: joints[{j}].features differ from this regressor")
            params.append(tuple(float(v) for v in entry["parameters"]))
        if len(params) != N_ARM:
            raise EstimatorError(f"{source}: expected {N_ARM} joints, found {len(params)}")
        frame = tuple(tuple(float(v) for v in r) for r in doc["frame_matrix"])
        if len(frame) != 3 or any(len(r) != 3 for r in frame):
            raise EstimatorError(f"{source}: frame_matrix must be 3×3")
    except (KeyError, TypeError, ValueError) as exc:
        raise EstimatorError(f"{source}: malformed physics run: {exc!r}") from exc
    return PhysicsModel(
        parameters=tuple(params),
        frame_matrix=frame,
        settings=settings,
        fit_info=dict(doc.get("fit", {})),
    )


def save_run(model: PhysicsModel, run_dir: Path) -> Path:
    """Write ``run_dir/physics.json`` (directory created); returns the file's path."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / PHYSICS_FILE
    write_bytes_atomic(path, (json.dumps(to_json(model), indent=2) + "\n").encode("utf-8"))
    return path


def load_run(run_dir: Path) -> PhysicsModel:
    """Read a physics run directory written by :func:`save_run`."""
    path = run_dir / PHYSICS_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise EstimatorError(f"{path}: cannot read physics run: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise EstimatorError(f"{path}: not valid JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise EstimatorError(f"{path}: expected a JSON object")
    return from_json(doc, str(path))
