"""The dataset card: ``datasets.load_dataset(DIR)`` sees exactly our four splits, the card is
deterministic and written atomically, and the verifier accepts a dataset that carries it."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as pads
import pytest

from dataset.card import CARD_FILE, CardError, render_dataset_card, write_dataset_card
from dataset.curate import curate_dataset
from dataset.verify import verify_dataset
from schemas.dataset import DatasetInfo
from schemas.manifest import Split, load_manifest
from tests.dataset import fixtures_four_splits as f4

yaml = pytest.importorskip("yaml")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, DatasetInfo]:
    return f4.curate_four_splits(tmp_path_factory.mktemp("card"))


def _front_matter(text: str) -> dict[str, object]:
    assert text.startswith("---\n")
    head, _, _ = text[4:].partition("\n---\n")
    data = yaml.safe_load(head)
    assert isinstance(data, dict)
    return data


@pytest.mark.allow_leaks  # datasets' tqdm monitor thread
def test_load_dataset_of_the_folder_gives_the_four_splits_with_images(
    built: tuple[Path, Path, DatasetInfo],
) -> None:
    datasets = pytest.importorskip("datasets")
    _manifest, out, info = built
    loaded = datasets.load_dataset(str(out), cache_dir=str(out.parent / "hf-cache"))
    assert list(loaded) == ["train", "val", "test_seen", "test_unseen"]
    for split in Split:
        ds = loaded[split.value]
        assert ds.num_rows == info.splits[split].rows
        assert sorted(set(ds["clip"])) == sorted(f4.ASSIGNMENT[split])
    row = loaded["test_unseen"][0]
    assert row["image"].size == (32, 32)  # decoded by the card's features, a PIL image
    assert row["condition"] == "unseen_material"
    assert len(row["state"]) == 54
    assert isinstance(loaded["train"].features["image"], datasets.Image)


def test_card_front_matter_maps_splits_and_leaves_the_license(
    built: tuple[Path, Path, DatasetInfo],
) -> None:
    _manifest, out, info = built
    text = (out / CARD_FILE).read_text(encoding="utf-8")
    meta = _front_matter(text)
    assert "license" in meta and meta["license"] is None
    configs = meta["configs"]
    assert isinstance(configs, list)
    files = {d["split"]: d["path"] for d in configs[0]["data_files"]}
    assert files == {s.value: f"data/{s.value}/*.parquet" for s in Split}
    names = [f["name"] for f in meta["dataset_info"]["features"]]  # type: ignore[index]
    assert names == list(info.columns)
    # The prose: clips per split and condition, rows, rate, trims and the rules.
    assert "| train | 1 | 1 | - | 2 | 120 |" in text
    assert "test_seen drops the first 4 and last 2 frames" in text
    assert f"{info.fps:g} Hz" in text


def test_the_card_is_deterministic_and_a_rerun_gives_the_same_bytes(
    built: tuple[Path, Path, DatasetInfo], tmp_path: Path
) -> None:
    manifest, out, info = built
    again = tmp_path / "again"
    curate_dataset(manifest, again, f4.PARAMS)
    assert (again / CARD_FILE).read_bytes() == (out / CARD_FILE).read_bytes()
    m = load_manifest(manifest)
    assert render_dataset_card(info, m) == render_dataset_card(info, m)
    assert not [p for p in again.iterdir() if p.name.endswith(".tmp")]


def test_a_card_that_cannot_be_written_names_the_file(
    built: tuple[Path, Path, DatasetInfo], tmp_path: Path
) -> None:
    _manifest, _out, info = built
    not_a_folder = tmp_path / "a-file"
    not_a_folder.write_bytes(b"")
    with pytest.raises(CardError, match=r"a-file/README\.md"):
        write_dataset_card(not_a_folder, info)


def test_verify_accepts_the_card(built: tuple[Path, Path, DatasetInfo]) -> None:
    _manifest, out, _info = built
    report = verify_dataset(out)
    assert report.ok, report.problems


def test_pyarrow_dataset_sees_the_split_with_the_readme_partitioning(
    built: tuple[Path, Path, DatasetInfo],
) -> None:
    _manifest, out, info = built
    cwd = Path.cwd()
    os.chdir(out.parent)  # the README's line uses the relative path dataset/data
    try:
        ds = pads.dataset("dataset/data", format="parquet", partitioning=["split"])
        table = ds.to_table(columns=["split", "clip"])
    finally:
        os.chdir(cwd)
    assert table.schema.field("split").type == pa.string()
    counts = table.group_by("split").aggregate([("clip", "count")]).to_pydict()
    got = dict(zip(counts["split"], counts["clip_count"], strict=True))
    assert got == {s.value: info.splits[s].rows for s in Split}
