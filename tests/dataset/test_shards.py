"""Shard writing and reading: sizes, atomicity, determinism, and third-party readers."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from dataset.shards import (
    ROW_GROUP_ROWS,
    ROW_OVERHEAD_BYTES,
    ShardError,
    SplitShardWriter,
    iter_split_batches,
    read_split,
    row_bytes,
    shard_schema,
)
from schemas.dataset import ROW_COLUMNS
from schemas.manifest import Split

ROW_COLUMNS_INDEX = {name: i for i, name in enumerate(ROW_COLUMNS)}


def _png(value: int, side: int = 8) -> bytes:
    return bytes(cv2.imencode(".png", np.full((side, side, 3), value, dtype=np.uint8))[1])


def _table(clip: str, n: int, image_side: int = 8) -> pa.Table:
    rows = np.arange(n)
    fixed = {
        name: pa.FixedSizeListArray.from_arrays(
            pa.array(np.repeat(rows, width).astype(np.float32) + i), width
        )
        for i, (name, width) in enumerate(
            [("state", 54), ("force", 3), ("torque", 3), ("jacobian", 36)]
        )
    }
    image = pa.StructArray.from_arrays(
        [
            pa.array([_png(int(r) % 256, image_side) for r in rows]),
            pa.array([f"{clip}_{r}.png" for r in rows]),
        ],
        fields=list(shard_schema().field("image").type),
    )
    columns = {
        "clip": pa.array([clip] * n),
        "condition": pa.array(["C"] * n),
        "configuration": pa.array(["C"] * n),
        "material": pa.array(["M1"] * n),
        "tool": pa.array(["T1"] * n),
        "frame_index": pa.array(rows.astype(np.int32)),
        "timestamp": pa.array(rows / 30.0),
        "image": image,
        **fixed,
        "flags": pa.array(np.zeros(n, dtype=np.int32)),
    }
    return pa.Table.from_arrays([columns[c] for c in ROW_COLUMNS], schema=shard_schema())


def _write(root: Path, max_rows: int = 300, max_bytes: int = 1 << 30) -> list:
    writer = SplitShardWriter(root, Split.TRAIN, max_rows, max_bytes)
    writer.add("C_M1_T1_01", _table("C_M1_T1_01", 250))
    writer.add("C_M1_T1_02", _table("C_M1_T1_02", 400))
    return writer.close()


def test_shards_are_bounded_in_rows_and_list_their_clips(tmp_path: Path) -> None:
    shards = _write(tmp_path)
    assert [s.rows for s in shards] == [300, 300, 50]
    assert shards[0].clips == ["C_M1_T1_01", "C_M1_T1_02"]
    assert shards[2].clips == ["C_M1_T1_02"]
    assert [s.path for s in shards] == [f"data/train/shard-{i:05d}.parquet" for i in range(3)]
    assert not list(tmp_path.rglob("*.tmp"))
    meta = pq.ParquetFile(tmp_path / shards[0].path).metadata
    assert meta.num_row_groups == 2  # 256 + 44
    assert meta.row_group(0).num_rows == ROW_GROUP_ROWS


def test_shards_are_bounded_in_bytes(tmp_path: Path) -> None:
    writer = SplitShardWriter(tmp_path, Split.VAL, 10_000, 40_000)
    writer.add("C_M1_T1_01", _table("C_M1_T1_01", 200, image_side=32))
    shards = writer.close()
    assert len(shards) > 1
    assert all(s.size_bytes < 60_000 for s in shards)
    assert sum(s.rows for s in shards) == 200


def test_same_rows_give_the_same_bytes(tmp_path: Path) -> None:
    a = _write(tmp_path / "a")
    b = _write(tmp_path / "b")
    assert [s.sha256 for s in a] == [s.sha256 for s in b]


def test_read_split_and_batches_return_the_rows_in_order(tmp_path: Path) -> None:
    _write(tmp_path)
    table = read_split(tmp_path, Split.TRAIN, columns=["clip", "frame_index", "force"])
    assert table.num_rows == 650
    assert table.column_names == ["clip", "frame_index", "force"]
    assert table.column("frame_index").to_pylist()[248:252] == [248, 249, 0, 1]
    batches = list(iter_split_batches(tmp_path, Split.TRAIN, columns=["frame_index"]))
    assert [b.num_rows for b in batches] == [256, 44, 256, 44, 50]
    assert read_split(tmp_path, Split.TEST_SEEN).num_rows == 0
    assert read_split(tmp_path, Split.TEST_SEEN).schema.names == list(ROW_COLUMNS)
    with pytest.raises(ShardError, match="unknown shard columns"):
        read_split(tmp_path, Split.TRAIN, columns=["forces"])


def test_schema_carries_the_hugging_face_features(tmp_path: Path) -> None:
    shards = _write(tmp_path)
    schema = pq.read_schema(tmp_path / shards[0].path)
    assert schema.remove_metadata().equals(shard_schema().remove_metadata())
    features = json.loads(schema.metadata[b"huggingface"])["info"]["features"]
    assert features["image"] == {"_type": "Image"}
    assert features["state"]["length"] == 54


def test_duckdb_reads_shards_as_they_are(tmp_path: Path) -> None:
    _write(tmp_path)
    glob = str(tmp_path / "data" / "train" / "*.parquet")
    rows = duckdb.sql(
        f"SELECT clip, count(*), max(frame_index), max(state[54]) FROM '{glob}' "
        "GROUP BY clip ORDER BY clip"
    ).fetchall()
    assert rows == [("C_M1_T1_01", 250, 249, 249.0), ("C_M1_T1_02", 400, 399, 399.0)]


@pytest.mark.allow_leaks  # datasets' tqdm monitor thread
def test_hugging_face_datasets_decodes_images(tmp_path: Path) -> None:
    datasets = pytest.importorskip("datasets")
    _write(tmp_path)
    ds = datasets.load_dataset(
        "parquet",
        data_files={"train": str(tmp_path / "data" / "train" / "*.parquet")},
        cache_dir=str(tmp_path / "hf-cache"),
    )["train"]
    assert ds.num_rows == 650
    row = ds[251]
    assert row["image"].size == (8, 8)
    assert np.asarray(row["image"])[0, 0, 0] == 1  # frame 1 of the second clip
    assert len(row["state"]) == 54


def test_row_bytes_counts_a_missing_image_as_its_overhead_alone() -> None:
    table = _table("C_M1_T1_01", 3)
    images = table.column("image").combine_chunks()
    data = pa.array([_png(1), None, _png(2)], type=pa.binary())
    holed = table.set_column(
        ROW_COLUMNS_INDEX["image"],
        table.schema.field("image"),
        pa.StructArray.from_arrays([data, images.field("path")], fields=list(images.type)),
    )
    assert row_bytes(holed) == [
        len(_png(1)) + ROW_OVERHEAD_BYTES,
        ROW_OVERHEAD_BYTES,
        len(_png(2)) + ROW_OVERHEAD_BYTES,
    ]
    assert row_bytes(table) == [len(_png(r)) + ROW_OVERHEAD_BYTES for r in range(3)]
