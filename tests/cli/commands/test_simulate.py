"""``acq simulate`` through the CLI."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.app import app

WIDE = {"COLUMNS": "200"}


def test_simulate_writes_and_refuses_to_overwrite(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "sessions"
    args = ["simulate", "--out", str(out), "--clip-seconds", "1", "--size", "64x36"]
    result = runner.invoke(app, [*args, "--clip", "L3_M1_T1_04", "--clip", "Z1_M1_T1_02"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["L3_M1_T1_04.mcap", "Z1_M1_T1_02.mcap"]
    again = runner.invoke(app, [*args, "--clip", "Z1_M1_T1_02"])
    assert again.exit_code == 3
    assert "not overwriting" in again.output


def test_simulate_refuses_a_bad_size(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path), "--size", "big"])
    assert result.exit_code == 2
    assert "WIDTHxHEIGHT" in result.output
