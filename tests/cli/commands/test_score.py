"""``acq score`` through the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.app import app
from tests.estimators import fixtures_physics as fx

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    params = fx.true_parameters(seed=5)
    root = tmp_path_factory.mktemp("cli") / "ds"
    return fx.write_dataset(
        root,
        {
            "train": fx.clips_for(["C_M1_T1_00", "L2_M1_T1_00"], 120, params, 1),
            "test_seen": fx.clips_for(["C_M1_T1_05"], 40, params, 2),
            "test_unseen": fx.clips_for(["C_M1_T2_00"], 40, params, 3),
        },
        trims={"test_seen": (5, 2), "test_unseen": (5, 2)},
        image_size=32,
    )


def test_score_prints_table_and_writes_files(dataset: Path, tmp_path: Path) -> None:
    run = fx.make_run(dataset, tmp_path / "vs", "vs")
    out = tmp_path / "scores"
    result = runner.invoke(
        app, ["score", "--dataset", str(dataset), str(run), "--physics", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    for text in ("V+S", "physics", "dVRK estimate", "unseen tool", "Mean"):
        assert text in result.output
    lines = (out / "table.md").read_text().splitlines()
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["V+S", "physics", "dVRK estimate"]
    for name in ("table.csv", "scores.json", "rmse_bars.png", "trajectory.png"):
        assert (out / name).is_file()
    assert (out / "physics-run" / "physics.json").is_file()


def test_score_missing_dataset_exits_with_model_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["score", "--dataset", str(tmp_path / "nope")])
    assert result.exit_code == 5
    assert "info.json" in result.output
