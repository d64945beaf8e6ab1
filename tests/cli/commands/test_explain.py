"""``acq explain`` through the CLI."""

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


def test_explain_writes_pngs(dataset: Path, tmp_path: Path) -> None:
    run = fx.make_run(dataset, tmp_path / "v", "v")
    out = tmp_path / "cam"
    result = runner.invoke(
        app, ["explain", str(run), "--dataset", str(dataset), "--frames", "1", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name.rsplit("_", 1)[-1] for p in out.glob("*.png")) == sorted(
        ["fx.png", "fy.png", "fz.png", f"{0:06d}.png"]
    )


def test_explain_refuses_a_state_model(dataset: Path, tmp_path: Path) -> None:
    run = fx.make_run(dataset, tmp_path / "s", "s")
    result = runner.invoke(
        app, ["explain", str(run), "--dataset", str(dataset), "--out", str(tmp_path / "x")]
    )
    assert result.exit_code == 5
    assert "V and V+S" in result.output
