"""``acq explain`` through the CLI."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.app import app
from tests.estimators import fixtures_physics as fx

runner = CliRunner()


def test_explain_writes_pngs(scoring_dataset: Path, tmp_path: Path) -> None:
    run = fx.make_run(scoring_dataset, tmp_path / "v", "v")
    out = tmp_path / "cam"
    result = runner.invoke(
        app,
        [
            "explain",
            str(run),
            "--dataset",
            str(scoring_dataset),
            "--frames",
            "1",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name.rsplit("_", 1)[-1] for p in out.glob("*.png")) == sorted(
        ["fx.png", "fy.png", "fz.png", f"{0:06d}.png"]
    )


def test_explain_refuses_a_state_model(scoring_dataset: Path, tmp_path: Path) -> None:
    run = fx.make_run(scoring_dataset, tmp_path / "s", "s")
    result = runner.invoke(
        app, ["explain", str(run), "--dataset", str(scoring_dataset), "--out", str(tmp_path / "x")]
    )
    assert result.exit_code == 5
    assert "V and V+S" in result.output
