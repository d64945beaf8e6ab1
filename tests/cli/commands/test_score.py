"""``acq score`` through the CLI."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.app import app
from tests.estimators import fixtures_physics as fx

runner = CliRunner()


def test_score_prints_table_and_writes_files(scoring_dataset: Path, tmp_path: Path) -> None:
    run = fx.make_run(scoring_dataset, tmp_path / "vs", "vs")
    out = tmp_path / "scores"
    result = runner.invoke(
        app, ["score", "--dataset", str(scoring_dataset), str(run), "--physics", "--out", str(out)]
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
