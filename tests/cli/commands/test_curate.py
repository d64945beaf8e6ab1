"""``acq curate`` through the CLI: a dataset, and its errors' exit codes and messages."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.app import app
from schemas.manifest import Split
from tests.dataset import fixtures_curation as fx

CLIPS = {Split.TRAIN: ["C_M1_T1_01"], Split.TEST_SEEN: ["C_M1_T1_02"]}


@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cli-sessions")
    for clips in CLIPS.values():
        for clip in clips:
            fx.write_clip(root, clip)
    return fx.write_manifest(root, CLIPS, root.parent / "manifest.json")


def test_curate_writes_a_dataset_with_the_given_crop_and_size(
    manifest: Path, tmp_path: Path
) -> None:
    out = tmp_path / "dataset"
    result = CliRunner().invoke(
        app,
        [
            "curate",
            "--manifest",
            str(manifest),
            "--out",
            str(out),
            "--crop",
            "10,5,60,60",
            "--size",
            "24",
            "--method",
            "hold",
            "--camera-latency-ms",
            "15",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "C_M1_T1_01:" in result.output  # per-clip progress lines
    info = json.loads((out / "info.json").read_text())
    assert info["image_size"] == [24, 24]
    assert info["parameters"]["method"] == "hold"
    assert info["parameters"]["crop"] == {"x": 10, "y": 5, "width": 60, "height": 60}
    assert info["sources"][0]["clock_fit"]["camera"]["latency_s"] == pytest.approx(0.015)
    assert (out / "data" / "train" / "shard-00000.parquet").exists()


def test_no_crop_keeps_the_recorded_size(manifest: Path, tmp_path: Path) -> None:
    out = tmp_path / "whole"
    result = CliRunner().invoke(
        app, ["curate", "--manifest", str(manifest), "--out", str(out), "--no-crop"]
    )
    assert result.exit_code == 0, result.output
    assert json.loads((out / "info.json").read_text())["image_size"] == list(fx.SIZE)


def test_rerunning_on_a_finished_dataset_says_complete_and_exits_0(
    manifest: Path, tmp_path: Path
) -> None:
    out = tmp_path / "twice"
    args = ["curate", "--manifest", str(manifest), "--out", str(out), "--size", "16"]
    assert CliRunner().invoke(app, args).exit_code == 0
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    assert f"{out}: complete: 2 intact shards of {manifest}, same parameters" in said
    assert "wrote" not in said
    other = CliRunner().invoke(app, [*args[:-1], "32"])
    assert other.exit_code == 4
    assert "other parameters" in other.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--method", "nearest"], "--method 'nearest'"),
        (["--crop", "1,2,3", "--size", "8"], "crop box '1,2,3'"),
        (["--crop", "0,0,8,8", "--no-crop"], "exclude each other"),
        (["--workers", "0"], "--workers"),
        (["--executor", "dask"], "--executor 'dask': expected process or ray"),
        (["--ray-address", "head:6379"], "--ray-address needs --executor ray"),
    ],
)
def test_bad_options_exit_2(manifest: Path, tmp_path: Path, args: list[str], message: str) -> None:
    result = CliRunner().invoke(
        app, ["curate", "--manifest", str(manifest), "--out", str(tmp_path / "o"), *args]
    )
    assert result.exit_code == 2
    assert message in result.output


def test_a_changed_source_exits_4_naming_the_clip(tmp_path: Path) -> None:
    root = tmp_path / "sessions"
    fx.write_clip(root, "C_M1_T1_01")
    manifest = fx.write_manifest(root, {Split.TRAIN: ["C_M1_T1_01"]}, tmp_path / "m.json")
    with open(root / "C_M1_T1_01.mcap", "ab") as f:
        f.write(b"x")
    result = CliRunner().invoke(
        app, ["curate", "--manifest", str(manifest), "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 4
    assert "clip C_M1_T1_01" in result.output
    assert "sha256" in result.output


def test_help_has_an_example() -> None:
    result = CliRunner().invoke(app, ["curate", "--help"])
    assert result.exit_code == 0
    assert "acq curate --manifest" in result.output
