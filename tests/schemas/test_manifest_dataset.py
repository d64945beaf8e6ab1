from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from schemas.dataset import (
    CurationParameters,
    DatasetInfo,
    FeatureStats,
    ShardInfo,
    SplitSummary,
    load_dataset_info,
)
from schemas.errors import SchemaError
from schemas.manifest import ManifestSource, Split, SplitManifest, load_manifest

H = "a" * 64


def _src(clip: str, path: str | None = None) -> ManifestSource:
    return ManifestSource.model_validate(
        {"clip": clip, "path": f"{clip}.mcap" if path is None else path, "sha256": H}
    )


def test_manifest_round_trip(tmp_path: Path) -> None:
    m = SplitManifest(
        sessions_root="sessions",
        preset="paper",
        splits={Split.TRAIN: [_src("C_M1_T1_01")], Split.VAL: [_src("C_M1_T1_02")]},
        trims={Split.TEST_SEEN: {"head_frames": 80, "tail_frames": 10}},  # type: ignore[dict-item]
    )
    path = tmp_path / "manifest.json"
    path.write_text(m.model_dump_json())
    again = load_manifest(path)
    assert again == m
    assert again.trim(Split.TEST_SEEN).head_frames == 80
    assert again.trim(Split.TRAIN).head_frames == 0
    assert [s.clip.name for _, s in again.sources()] == ["C_M1_T1_01", "C_M1_T1_02"]


def test_a_clip_in_two_splits_is_refused() -> None:
    with pytest.raises(ValidationError, match="C_M1_T1_01 is in both train and val"):
        SplitManifest(
            sessions_root=".",
            splits={Split.TRAIN: [_src("C_M1_T1_01")], Split.VAL: [_src("C_M1_T1_01")]},
        )


@pytest.mark.parametrize("path", ["/abs/C.mcap", "../C.mcap", "a/../../C.mcap", "", "C:\\x.mcap"])
def test_paths_must_stay_inside_the_root(path: str) -> None:
    with pytest.raises(ValidationError):
        _src("C_M1_T1_01", path)


def test_resolve_refuses_a_link_out_of_the_root(tmp_path: Path) -> None:
    root = tmp_path / "root"
    root.mkdir()
    outside = tmp_path / "elsewhere.mcap"
    outside.write_bytes(b"x")
    (root / "C_M1_T1_01.mcap").symlink_to(outside)
    with pytest.raises(SchemaError, match="outside"):
        _src("C_M1_T1_01").resolve(root)


def test_bad_manifest_file_names_file_and_field(tmp_path: Path) -> None:
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps({"sessions_root": ".", "splits": {"train": [{"clip": "nope"}]}}))
    with pytest.raises(SchemaError) as info:
        load_manifest(path)
    assert str(path) in str(info.value) and "splits.train.0" in str(info.value)
    path.write_text("{")
    with pytest.raises(SchemaError, match="not valid JSON"):
        load_manifest(path)


def _stats(n: int) -> FeatureStats:
    z = [0.0] * n
    return FeatureStats(count=1, mean=z, std=z, min=z, max=z, m2=z)


def _info(**over: object) -> dict[str, object]:
    shard = ShardInfo(
        path="data/train/shard-00000.parquet",
        split=Split.TRAIN,
        rows=10,
        sha256=H,
        size_bytes=100,
        clips=["C_M1_T1_01"],
    )
    base: dict[str, object] = {
        "fps": 30.0,
        "splits": {"train": SplitSummary(rows=10, clips=["C_M1_T1_01"])},
        "shards": [shard],
        "stats": {"state": _stats(54), "force": _stats(3)},
        "sources": [],
        "parameters": CurationParameters(),
    }
    base.update(over)
    return base


def test_dataset_info_round_trip(tmp_path: Path) -> None:
    info = DatasetInfo.model_validate(_info())
    path = tmp_path / "info.json"
    path.write_text(info.model_dump_json())
    assert load_dataset_info(path) == info
    assert info.shards_of(Split.TRAIN)[0].rows == 10


def test_dataset_info_rows_must_add_up() -> None:
    with pytest.raises(ValidationError, match="shards hold 10 rows"):
        DatasetInfo.model_validate(
            _info(splits={"train": SplitSummary(rows=11, clips=["C_M1_T1_01"])})
        )


def test_dataset_info_refuses_shard_paths_outside() -> None:
    with pytest.raises(ValidationError):
        ShardInfo(path="../x.parquet", split=Split.TRAIN, rows=0, sha256=H, size_bytes=0, clips=[])


def test_dataset_info_refuses_reordered_features() -> None:
    from schemas.features import STATE_FEATURES

    names = list(STATE_FEATURES)
    names[0], names[1] = names[1], names[0]
    with pytest.raises(ValidationError, match="54 names in order"):
        DatasetInfo.model_validate(_info(state_features=names))
