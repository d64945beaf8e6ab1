from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from dataset.verify import check_schema, verify_dataset
from schemas.dataset import ROW_COLUMNS
from tests.dataset import fixtures_datasets as fd


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    return fd.make_dataset(tmp_path / "ds")


def _messages(root: Path, **kwargs: bool) -> list[str]:
    return [str(p) for p in verify_dataset(root, **kwargs).problems]


def test_a_good_dataset_passes(ds: Path) -> None:
    report = verify_dataset(ds)
    assert report.ok, report.problems
    assert report.shards_checked == 3
    assert report.rows_checked == 9


@pytest.mark.allow_leaks  # datasets' progress bars leave tqdm's monitor thread
def test_the_fixture_reads_in_datasets_with_images(ds: Path, tmp_path: Path) -> None:
    """The fixture is a faithful contract-4 layout: ``datasets`` decodes its images."""
    datasets = pytest.importorskip("datasets")
    files = sorted(str(p) for p in (ds / "data" / "train").glob("*.parquet"))
    loaded = datasets.load_dataset(
        "parquet", data_files=files, split="train", cache_dir=str(tmp_path / "hf")
    )
    assert loaded.features["image"].__class__.__name__ == "Image"
    assert loaded[0]["image"].size == (8, 8)


def test_missing_shard(ds: Path) -> None:
    (ds / "data" / "train" / "shard-00001.parquet").unlink()
    assert _messages(ds) == ["data/train/shard-00001.parquet: listed in info.json but missing"]


def test_size_sha_and_rows_mismatches(ds: Path) -> None:
    fd.edit_info(ds, {"size_bytes": 12, "sha256": "0" * 64, "rows": 5})
    msgs = _messages(ds)
    assert len(msgs) == 3
    assert any("size is" in m and "info.json says 12" in m for m in msgs)
    assert any("sha256 is" in m and "info.json says " + "0" * 64 in m for m in msgs)
    assert any("holds 4 rows, info.json says 5" in m for m in msgs)
    assert all(m.startswith("data/train/shard-00000.parquet: ") for m in msgs)


def test_no_hash_skips_only_the_sha(ds: Path) -> None:
    fd.edit_info(ds, {"sha256": "0" * 64})
    assert _messages(ds, hash_files=False) == []


def _rewrite_shard(ds: Path, table: pa.Table, shard: int = 0) -> None:
    info = json.loads((ds / "info.json").read_text())
    path = ds / info["shards"][shard]["path"]
    pq.write_table(table, path)
    data = path.read_bytes()
    fd.edit_info(ds, {"size_bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}, shard)


def test_wrong_column_type(ds: Path) -> None:
    schema = fd.row_schema(state_type=pa.list_(pa.float64()))
    _rewrite_shard(ds, fd.shard_table("C_M1_T1_00", 4, schema))
    msgs = _messages(ds)
    assert len(msgs) == 1
    assert re.search(r"column 'state' has type list<\w+: double>", msgs[0])
    assert "fixed_size_list<item: float>[54]" in msgs[0]


def test_missing_and_extra_columns(ds: Path) -> None:
    table = fd.shard_table("C_M1_T1_00", 4).drop_columns(["flags"])
    table = table.append_column("colour", pa.array(["red"] * 4))
    _rewrite_shard(ds, table)
    msgs = _messages(ds)
    assert any("column 'flags' is missing" in m for m in msgs)
    assert any("column 'colour' is not in the contract" in m for m in msgs)


def test_missing_huggingface_metadata(ds: Path) -> None:
    _rewrite_shard(ds, fd.shard_table("C_M1_T1_00", 4, fd.row_schema(hf=False)))
    assert _messages(ds) == [
        "data/train/shard-00000.parquet: no 'huggingface' schema metadata "
        "(datasets would not decode the images)"
    ]


def test_huggingface_image_feature_must_be_image() -> None:
    schema = fd.row_schema()
    meta = json.loads(schema.metadata[b"huggingface"])
    meta["info"]["features"]["image"] = {"_type": "Value", "dtype": "binary"}
    bad = schema.with_metadata({b"huggingface": json.dumps(meta).encode()})
    assert check_schema(bad) == ["'huggingface' feature 'image' is not {'_type': 'Image'}"]
    assert check_schema(fd.row_schema()) == []
    assert list(fd.row_schema().names) == list(ROW_COLUMNS)


def test_shard_clips_must_match_info(ds: Path) -> None:
    fd.edit_info(ds, {"clips": ["R1_M1_T1_05"]})
    msgs = _messages(ds)
    assert msgs == [
        "data/train/shard-00000.parquet: holds clips ['C_M1_T1_00'], info.json lists "
        "['R1_M1_T1_05']"
    ]


def test_unlisted_shard_and_leftover_temporary(ds: Path) -> None:
    src = ds / "data" / "train" / "shard-00000.parquet"
    (ds / "data" / "train" / "shard-00002.parquet").write_bytes(src.read_bytes())
    (ds / "data" / "val").mkdir()
    (ds / "data" / "val" / ".shard-00000.parquet.tmp").write_bytes(b"half")
    assert sorted(_messages(ds)) == [
        "data/train/shard-00002.parquet: not listed in info.json",
        "data/val/.shard-00000.parquet.tmp: leftover temporary file (an interrupted write?)",
    ]


def test_a_corrupt_shard(ds: Path) -> None:
    path = ds / "data" / "test_unseen" / "shard-00000.parquet"
    path.write_bytes(b"PAR1 this is not a parquet file")
    msgs = _messages(ds, hash_files=False)
    assert any("size is" in m for m in msgs)
    assert any("not a readable Parquet file" in m for m in msgs)


def test_info_json_missing_or_invalid(ds: Path) -> None:
    info = ds / "info.json"
    text = info.read_text()
    info.unlink()
    msgs = _messages(ds)
    assert msgs[0].startswith("info.json: cannot read dataset info")
    assert any("not listed in info.json" in m for m in msgs)  # the shards are then unlisted
    bad = json.loads(text)
    bad["fps"] = -1
    info.write_text(json.dumps(bad))
    assert any(m.startswith("info.json: fps: ") for m in _messages(ds))


def test_manifest_missing_invalid_or_disagreeing(ds: Path) -> None:
    manifest = ds / "manifest.json"
    text = manifest.read_text()
    manifest.unlink()
    assert _messages(ds) == ["manifest.json: missing (the manifest the dataset was built from)"]
    manifest.write_text("{")
    assert _messages(ds)[0].startswith("manifest.json: invalid:")
    data = json.loads(text)
    data["splits"]["train"][0]["sha256"] = "1" * 64
    manifest.write_text(json.dumps(data))
    msgs = _messages(ds)
    assert len(msgs) == 1 and "source C_M1_T1_00" in msgs[0] and "manifest.json says" in msgs[0]


def test_shard_listed_under_the_wrong_split_folder(ds: Path) -> None:
    fd.edit_info(ds, {"split": "test_unseen", "rows": 4}, shard=0)
    info = json.loads((ds / "info.json").read_text())
    info["splits"]["train"]["rows"] -= 4
    info["splits"]["test_unseen"]["rows"] += 4
    (ds / "info.json").write_text(json.dumps(info))
    msgs = _messages(ds)
    assert any("listed for split test_unseen but not under data/test_unseen/" in m for m in msgs)


def test_not_a_folder(tmp_path: Path) -> None:
    assert _messages(tmp_path / "nope") == [f"{tmp_path / 'nope'}: not a dataset folder"]
