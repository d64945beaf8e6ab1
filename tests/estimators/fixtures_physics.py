"""Builders of tiny datasets (contract 4) for the physics, scoring and explain tests.

Rows follow ``schemas.dataset.ROW_COLUMNS``. Joint efforts come from a known linear dynamics
model (``estimators.kinematics``' regressor with known parameters) plus ``J_bᵀ·w`` for a known
body-frame tip force, so a fit can be checked against the truth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from dataset.shards import shard_schema
from estimators import kinematics, physics
from schemas.conditions import ClipName
from schemas.dataset import (
    CurationParameters,
    DatasetInfo,
    ShardInfo,
    SourceInfo,
    SplitSummary,
)
from schemas.features import SLICES
from schemas.files import sha256_file
from schemas.manifest import Split
from tests.estimators.fixtures_frames import feature_stats

F64 = npt.NDArray[np.float64]

FPS = 30.0


def true_parameters(seed: int = 0) -> list[F64]:
    """Known parameters per arm joint, sized as the regressor."""
    rng = np.random.default_rng(seed)
    return [rng.normal(0.0, 0.3, len(kinematics.feature_names(j))) for j in range(kinematics.N_ARM)]


def random_rotations(rng: np.random.Generator, n: int) -> F64:
    """Unit quaternions (n, 4), x y z w, slowly varying."""
    base = rng.normal(size=4)
    drift = np.cumsum(rng.normal(0.0, 0.02, (n, 4)), axis=0)
    quat = base + drift
    return np.asarray(quat / np.linalg.norm(quat, axis=1, keepdims=True), dtype=np.float64)


@dataclass
class ClipRows:
    """Rows of one synthetic clip before they become a table."""

    name: str
    state: F64
    force_n: F64
    jacobian: F64
    timestamp: F64
    frame_index: npt.NDArray[np.int64]
    flags: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def synthetic_clip(
    name: str,
    n: int,
    params: Sequence[F64],
    rng: np.random.Generator,
    frame_map: F64 | None = None,
    contact_fraction: float = 0.5,
    settings: physics.PhysicsSettings | None = None,
) -> ClipRows:
    """A clip whose efforts are the known model plus Jᵀ·F; sensor force = M·R(quat)·F_body."""
    settings = settings or physics.PhysicsSettings()
    t = np.arange(n) / FPS
    q = np.zeros((n, 7))
    qd = np.zeros((n, 7))
    for j in range(7):
        amp, freq, phase = rng.uniform(0.2, 0.8), rng.uniform(0.05, 0.4), rng.uniform(0, 6.28)
        q[:, j] = amp * np.sin(2 * np.pi * freq * t + phase)
        qd[:, j] = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t + phase)
    q[:, 2] = 0.12 + 0.03 * np.sin(2 * np.pi * 0.2 * t)
    qd[:, 2] = 0.03 * 2 * np.pi * 0.2 * np.cos(2 * np.pi * 0.2 * t)
    qdd = kinematics.joint_acceleration(qd[:, :6], t, settings.lowpass_hz, settings.lowpass_order)
    jac = rng.normal(size=(n, 6, 6)) + 3.0 * np.eye(6)
    force_body = np.zeros((n, 3))
    contact = np.zeros(n, dtype=bool)
    start = int(n * (1 - contact_fraction) / 2)
    contact[start : start + int(n * contact_fraction)] = True
    force_body[contact] = rng.normal(0.0, 2.0, (int(contact.sum()), 3))
    wrench = np.column_stack([force_body, np.zeros((n, 3))])
    tau = np.zeros((n, 6))
    for j in range(6):
        phi = kinematics.regressor(q[:, :6], qd, qdd, j, settings.coulomb_velocity)
        tau[:, j] = phi @ params[j]
    tau += np.einsum("nji,nj->ni", jac, wrench)
    quat = random_rotations(rng, n)
    frame = np.eye(3) if frame_map is None else frame_map
    force_sensor = kinematics.body_to_base(force_body, quat) @ frame.T
    state = np.zeros((n, 54))
    state[:, SLICES["orientation"]] = quat
    state[:, SLICES["joint_position"]] = q
    state[:, SLICES["joint_velocity"]] = qd
    state[:, SLICES["joint_effort"]][:, :] = 0.0
    effort = np.zeros((n, 7))
    effort[:, :6] = tau
    state[:, SLICES["joint_effort"]] = effort
    # The dVRK's own estimate: body-frame force with a bias, so it scores worse than the truth.
    state[:, SLICES["psm_force"]] = force_body + 0.3
    return ClipRows(
        name=name,
        state=state,
        force_n=force_sensor,
        jacobian=jac.reshape(n, 36),
        timestamp=t,
        frame_index=np.arange(n, dtype=np.int64),
        flags=np.zeros(n, dtype=np.int64),
    )


def _png(rng: np.random.Generator, size: int) -> bytes:
    img = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encode failed")
    return bytes(buf.tobytes())


def rows_table(clips: Sequence[ClipRows], image_size: int = 0, seed: int = 0) -> pa.Table:
    """A table with ``ROW_COLUMNS`` from synthetic clips (images: random PNGs, or empty)."""
    rng = np.random.default_rng(seed)
    schema = shard_schema()
    cols: dict[str, list[object]] = {k: [] for k in schema.names}
    for c in clips:
        parsed = ClipName.parse(c.name)
        n = len(c.timestamp)
        for i in range(n):
            cols["clip"].append(c.name)
            cols["condition"].append(parsed.condition.value)
            cols["configuration"].append(parsed.configuration.value)
            cols["material"].append(parsed.material.value)
            cols["tool"].append(parsed.tool.value)
            cols["frame_index"].append(int(c.frame_index[i]))
            cols["timestamp"].append(float(c.timestamp[i]))
            png = _png(rng, image_size) if image_size else b""
            cols["image"].append({"bytes": png, "path": f"{c.name}/{i:06d}.png"})
            cols["state"].append(c.state[i].astype(np.float32).tolist())
            cols["force"].append(c.force_n[i].astype(np.float32).tolist())
            cols["torque"].append([0.0, 0.0, 0.0])
            cols["jacobian"].append(c.jacobian[i].astype(np.float32).tolist())
            cols["flags"].append(int(c.flags[i]))
    return pa.Table.from_pydict(cols, schema=schema)


def write_dataset(
    root: Path,
    splits: dict[str, Sequence[ClipRows]],
    trims: dict[str, tuple[int, int]] | None = None,
    image_size: int = 0,
) -> Path:
    """A dataset directory: one shard per split and a valid ``info.json`` (stats over train)."""
    shards: list[ShardInfo] = []
    sources: list[SourceInfo] = []
    summaries: dict[Split, SplitSummary] = {}
    for i, (split, clips) in enumerate(splits.items()):
        d = root / "data" / split
        d.mkdir(parents=True, exist_ok=True)
        path = d / "shard-00000.parquet"
        table = rows_table(clips, image_size, seed=i)
        pq.write_table(table, path)
        names = [c.name for c in clips]
        shards.append(
            ShardInfo(
                path=f"data/{split}/shard-00000.parquet",
                split=Split(split),
                rows=len(table),
                sha256=sha256_file(path),
                size_bytes=path.stat().st_size,
                clips=names,
            )
        )
        summaries[Split(split)] = SplitSummary(rows=len(table), clips=names)
        sources.extend(
            SourceInfo.model_validate(
                {
                    "clip": c.name,
                    "split": split,
                    "path": f"{c.name}.mcap",
                    "sha256": "0" * 64,
                    "rows": len(c.timestamp),
                }
            )
            for c in clips
        )
    train = list(splits.get("train", next(iter(splits.values()))))
    stats = {
        "state": feature_stats(np.concatenate([c.state for c in train])),
        "force": feature_stats(np.concatenate([c.force_n for c in train])),
        "torque": feature_stats(np.zeros((1, 3))),
    }
    info = DatasetInfo(
        fps=FPS,
        image_size=(image_size, image_size) if image_size else None,
        splits=summaries,
        shards=shards,
        stats=stats,
        sources=sources,
        parameters=CurationParameters(),
        trims={Split(k): v for k, v in (trims or {}).items()},
    )
    (root / "info.json").write_text(info.model_dump_json(indent=1), encoding="utf-8")
    return root


def clips_for(
    names: Sequence[str],
    n: int,
    params: Sequence[F64],
    seed: int,
    make: Callable[..., ClipRows] = synthetic_clip,
) -> list[ClipRows]:
    """Synthetic clips named ``names``, each ``n`` rows."""
    rng = np.random.default_rng(seed)
    return [make(name, n, params, rng) for name in names]


def make_run(dataset_root: Path, run_dir: Path, kind: str, seed: int = 0) -> Path:
    """An untrained run directory (config and best checkpoint) of a tiny network of ``kind``."""
    import torch

    from estimators import runs
    from estimators.data import Normalisation
    from estimators.info import load_info
    from estimators.models import ModelConfig, build_model

    torch.manual_seed(seed)
    cfg = ModelConfig.model_validate(
        {
            "kind": kind,
            "backbone": "resnet18",
            "backbone_width": 8,
            "image_size": 32,
            "s_hidden": [16, 16],
            "rnn_encoding": 8,
            "rnn_hidden": 8,
            "seq_len": 4,
        }
    )
    train = runs.TrainConfig(
        dataset=str(dataset_root), out=str(run_dir), model=cfg, epochs=1, batch_size=4, lr=1e-3
    )
    paths = runs.prepare_run_dir(run_dir, resume=False, force=False)
    norm = Normalisation.from_info(load_info(dataset_root))
    runs.write_run_config(paths, runs.new_run_config(train, norm))
    model = build_model(cfg).eval()
    runs.save_checkpoint(
        paths.best,
        {
            "format": runs.RUN_FORMAT,
            "epoch": 0,
            "model": model.state_dict(),
            "model_config": cfg.model_dump(mode="json"),
            "normalisation": norm.to_dict(),
        },
    )
    return run_dir
