"""A small curated dataset built with pyarrow directly (not with ``dataset.shards``), following
contract 4's ``ROW_COLUMNS`` and the Hugging Face metadata, for the verifier's tests."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas.conditions import ClipName
from schemas.dataset import (
    ROW_COLUMNS,
    CurationParameters,
    DatasetInfo,
    FeatureStats,
    ShardInfo,
    SourceInfo,
    SplitSummary,
)
from schemas.manifest import ManifestSource, Split, SplitManifest

IMAGE = pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])
_ARROW = {"string": pa.string(), "int32": pa.int32(), "float64": pa.float64()}


def row_schema(*, hf: bool = True, state_type: pa.DataType | None = None) -> pa.Schema:
    """Contract 4's Arrow schema; ``state_type`` swaps the state column's type (for errors)."""
    fields = []
    features: dict[str, object] = {}
    for name, (kind, n) in ROW_COLUMNS.items():
        if kind == "image":
            typ: pa.DataType = IMAGE
            features[name] = {"_type": "Image"}
        elif n is None:
            typ = _ARROW[kind]
            features[name] = {"dtype": kind, "_type": "Value"}
        else:
            typ = pa.list_(pa.float32(), n)
            features[name] = {
                "feature": {"dtype": "float32", "_type": "Value"},
                "length": n,
                "_type": "List",
            }
        if name == "state" and state_type is not None:
            typ = state_type
        fields.append(pa.field(name, typ))
    meta = {b"huggingface": json.dumps({"info": {"features": features}}).encode()} if hf else None
    return pa.schema(fields, metadata=meta)


def _png(value: int) -> bytes:
    ok, buf = cv2.imencode(".png", np.full((8, 8, 3), value, np.uint8))
    if not ok:  # pragma: no cover
        raise RuntimeError("png encode failed")
    return bytes(buf)


def shard_table(clip: str, rows: int, schema: pa.Schema | None = None) -> pa.Table:
    """``rows`` rows of ``clip`` in the contract's layout."""
    name = ClipName.parse(clip)
    schema = schema or row_schema()
    cols: dict[str, list[object]] = {
        "clip": [clip] * rows,
        "condition": [str(name.condition)] * rows,
        "configuration": [str(name.configuration)] * rows,
        "material": [str(name.material)] * rows,
        "tool": [str(name.tool)] * rows,
        "frame_index": list(range(rows)),
        "timestamp": [i / 30.0 for i in range(rows)],
        "image": [{"bytes": _png(i), "path": f"{clip}/{i:06d}.png"} for i in range(rows)],
        "state": [[float(i)] * 54 for i in range(rows)],
        "force": [[0.1, 0.2, float(i)] for i in range(rows)],
        "torque": [[0.0, 0.0, 0.0] for _ in range(rows)],
        "jacobian": [[1.0] * 36 for _ in range(rows)],
        "flags": [0] * rows,
    }
    if pa.types.is_list(schema.field("state").type):
        cols["state"] = [[float(i)] * 54 for i in range(rows)]
    return pa.Table.from_pydict(cols, schema=schema)


def _stats(width: int) -> FeatureStats:
    zeros = [0.0] * width
    return FeatureStats(count=1, mean=zeros, std=zeros, min=zeros, max=zeros, m2=zeros)


#: (split, clip, rows) of the fixture dataset: one shard per entry.
LAYOUT: tuple[tuple[Split, str, int], ...] = (
    (Split.TRAIN, "C_M1_T1_00", 4),
    (Split.TRAIN, "L2_M1_T1_00", 3),
    (Split.TEST_UNSEEN, "C_M2_T1_00", 2),
)


def make_dataset(root: Path) -> Path:
    """Write a valid dataset (info.json, manifest.json, three shards) under ``root``."""
    shards: list[ShardInfo] = []
    sources: list[SourceInfo] = []
    manifest_splits: dict[Split, list[ManifestSource]] = {s: [] for s in Split}
    counters: dict[Split, int] = {}
    for split, clip, rows in LAYOUT:
        index = counters.get(split, 0)
        counters[split] = index + 1
        rel = f"data/{split}/shard-{index:05d}.parquet"
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(shard_table(clip, rows), path)
        data = path.read_bytes()
        shards.append(
            ShardInfo(
                path=rel,
                split=split,
                rows=rows,
                sha256=hashlib.sha256(data).hexdigest(),
                size_bytes=len(data),
                clips=[clip],
            )
        )
        sha = hashlib.sha256(clip.encode()).hexdigest()
        sources.append(
            SourceInfo(clip=ClipName.parse(clip), split=split, path=f"{clip}.mcap", sha256=sha,
                       rows=rows)
        )  # fmt: skip
        manifest_splits[split].append(
            ManifestSource(clip=ClipName.parse(clip), path=f"{clip}.mcap", sha256=sha)
        )
    splits = {
        s: SplitSummary(
            rows=sum(r for sp, _c, r in LAYOUT if sp == s),
            clips=[c for sp, c, _r in LAYOUT if sp == s],
        )
        for s in {sp for sp, _c, _r in LAYOUT}
    }
    info = DatasetInfo(
        fps=30.0,
        splits=splits,
        shards=shards,
        stats={"state": _stats(54), "force": _stats(3), "torque": _stats(3)},
        sources=sources,
        parameters=CurationParameters(),
    )
    (root / "info.json").write_text(info.model_dump_json(indent=2))
    manifest = SplitManifest(sessions_root="sessions", splits=manifest_splits)
    (root / "manifest.json").write_text(manifest.model_dump_json(indent=2))
    return root


def edit_info(root: Path, change: dict[str, object], shard: int = 0) -> None:
    """Change fields of shard ``shard`` in ``info.json`` (and the split's rows to match)."""
    info = json.loads((root / "info.json").read_text())
    entry = info["shards"][shard]
    if "rows" in change:
        info["splits"][entry["split"]]["rows"] += int(change["rows"]) - entry["rows"]  # type: ignore[call-overload]
    entry.update(change)
    (root / "info.json").write_text(json.dumps(info))
