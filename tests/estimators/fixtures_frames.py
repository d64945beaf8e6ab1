"""A tiny synthetic dataset (contract 4) for the data, model and training tests.

Every row follows ``schemas.dataset.ROW_COLUMNS``. The force is a smooth random curve per clip;
the image shows a bright disc whose radius grows with |F| and whose position follows fx, fy;
the joint efforts and the dVRK wrench are linear in the force plus noise, so both the state
and the image carry the label. ``qw`` is constant (std 0) to exercise the std guard.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dataset.shards import shard_schema
from schemas.conditions import ClipName
from schemas.dataset import (
    CurationParameters,
    DatasetInfo,
    FeatureStats,
    ShardInfo,
    SourceInfo,
    SplitSummary,
)
from schemas.features import N_STATE, SLICES, STATE_FEATURES
from schemas.files import sha256_file
from schemas.manifest import Split

FPS = 30.0

#: Clips per split of the default fixture; train has two shards.
DEFAULT_SPLITS: dict[Split, list[list[str]]] = {
    Split.TRAIN: [["C_M1_T1_00", "L2_M1_T1_00"], ["R2_M1_T1_00"]],
    Split.VAL: [["C_M1_T1_01"]],
    Split.TEST_SEEN: [["C_M1_T1_02"]],
}

#: Force → joint effort map shared by every clip (so the state predicts the force).
_EFFORT_MIX = np.random.default_rng(12345).normal(0.0, 1.0, (7, 3))


@dataclass(frozen=True)
class TinySpec:
    """Sizes of the fixture."""

    frames_per_clip: int = 64
    image_px: int = 32
    row_group_rows: int = 24
    seed: int = 0


def _force_curve(rng: np.random.Generator, n: int) -> np.ndarray:
    t = np.arange(n) / FPS
    f = np.zeros((n, 3))
    for axis, amp in enumerate((0.6, 0.6, 2.0)):
        w = rng.uniform(0.5, 2.0)
        phase = rng.uniform(0, 2 * np.pi)
        f[:, axis] = amp * np.sin(2 * np.pi * w * t / 2 + phase)
    f[:, 2] = -np.abs(f[:, 2])  # pressing into the tissue
    return f


def _image(force_n: np.ndarray, px: int) -> bytes:
    img = np.full((px, px, 3), 40, np.uint8)
    mag = float(np.linalg.norm(force_n))
    radius = max(1, round(px * (0.08 + 0.12 * mag)))
    cx = round(px / 2 + force_n[0] * px / 6)
    cy = round(px / 2 + force_n[1] * px / 6)
    cv2.circle(img, (cx, cy), radius, (230, 200, 80), thickness=-1)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encode failed")
    return bytes(buf)


def clip_rows(name: str, spec: TinySpec, seed: int) -> dict[str, list[object]]:
    """One clip's rows as column lists."""
    rng = np.random.default_rng(seed)
    n = spec.frames_per_clip
    clip = ClipName.parse(name)
    force = _force_curve(rng, n)
    state = rng.normal(0.0, 1.0, (n, N_STATE))
    mix = _EFFORT_MIX
    state[:, SLICES["joint_effort"]] = force @ mix.T + rng.normal(0, 0.05, (n, 7))
    state[:, SLICES["joint_effort_desired"]] = force @ mix.T + rng.normal(0, 0.2, (n, 7))
    state[:, SLICES["psm_force"]] = force + rng.normal(0, 0.1, (n, 3))
    state[:, STATE_FEATURES.index("qw")] = 1.0
    torque = rng.normal(0.0, 0.01, (n, 3))
    return {
        "clip": [name] * n,
        "condition": [str(clip.condition)] * n,
        "configuration": [str(clip.configuration)] * n,
        "material": [str(clip.material)] * n,
        "tool": [str(clip.tool)] * n,
        "frame_index": list(range(n)),
        "timestamp": [i / FPS for i in range(n)],
        "image": [{"bytes": _image(f, spec.image_px), "path": None} for f in force],
        "state": state.astype(np.float32).tolist(),
        "force": force.astype(np.float32).tolist(),
        "torque": torque.astype(np.float32).tolist(),
        "jacobian": np.tile(np.eye(6).reshape(1, 36), (n, 1)).astype(np.float32).tolist(),
        "flags": [0] * n,
    }


def feature_stats(x: np.ndarray) -> FeatureStats:
    """Statistics of ``x`` (n, k) per column, as curation writes them (population std)."""
    x = x.astype(np.float64)
    mean = x.mean(axis=0)
    m2 = ((x - mean) ** 2).sum(axis=0)
    return FeatureStats(
        count=len(x),
        mean=mean.tolist(),
        std=np.sqrt(m2 / len(x)).tolist(),
        min=x.min(axis=0).tolist(),
        max=x.max(axis=0).tolist(),
        m2=m2.tolist(),
    )


def make_tiny_dataset(
    root: Path,
    spec: TinySpec | None = None,
    splits: dict[Split, list[list[str]]] | None = None,
) -> Path:
    """Write the fixture under ``root`` and return ``root``."""
    spec = spec or TinySpec()
    splits = splits or DEFAULT_SPLITS
    schema = shard_schema()
    shards: list[ShardInfo] = []
    sources: list[SourceInfo] = []
    summaries: dict[Split, SplitSummary] = {}
    train_state: list[np.ndarray] = []
    train_force: list[np.ndarray] = []
    train_torque: list[np.ndarray] = []
    seed = spec.seed
    for split, groups in splits.items():
        split_rows = 0
        split_clips: list[str] = []
        for n, clips in enumerate(groups):
            columns: dict[str, list[object]] = {k: [] for k in schema.names}
            for name in clips:
                seed += 1
                rows = clip_rows(name, spec, seed)
                for k, col in columns.items():
                    col.extend(rows[k])
                sources.append(
                    SourceInfo(
                        clip=name,
                        split=split,
                        path=f"{name}.mcap",
                        sha256="0" * 64,
                        rows=spec.frames_per_clip,
                    )
                )
            table = pa.table(columns, schema=schema)
            rel = f"data/{split}/shard-{n:05d}.parquet"
            path = root / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path, row_group_size=spec.row_group_rows)
            shards.append(
                ShardInfo(
                    path=rel,
                    split=split,
                    rows=table.num_rows,
                    sha256=sha256_file(path),
                    size_bytes=path.stat().st_size,
                    clips=list(clips),
                )
            )
            split_rows += table.num_rows
            split_clips.extend(clips)
            if split is Split.TRAIN:
                train_state.append(np.asarray(columns["state"], np.float32))
                train_force.append(np.asarray(columns["force"], np.float32))
                train_torque.append(np.asarray(columns["torque"], np.float32))
        summaries[split] = SplitSummary(rows=split_rows, clips=split_clips)
    info = DatasetInfo(
        fps=FPS,
        image_size=(spec.image_px, spec.image_px),
        splits=summaries,
        shards=shards,
        stats={
            "state": feature_stats(np.concatenate(train_state)),
            "force": feature_stats(np.concatenate(train_force)),
            "torque": feature_stats(np.concatenate(train_torque)),
        },
        sources=sources,
        parameters=CurationParameters(size=spec.image_px),
    )
    (root / "info.json").write_text(
        json.dumps(info.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8"
    )
    return root
