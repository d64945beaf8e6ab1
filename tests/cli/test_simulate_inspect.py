from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.app import app


def test_simulate_then_inspect(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "sessions"
    result = runner.invoke(
        app, ["simulate", "--out", str(out), "--clip-seconds", "2", "--size", "160x90"]
    )
    assert result.exit_code == 0, result.output
    session = out / "C_M1_T1_01.mcap"
    assert session.exists()
    again = runner.invoke(
        app, ["simulate", "--out", str(out), "--clip-seconds", "2", "--size", "160x90"]
    )
    assert again.exit_code != 0
    assert "not overwriting" in again.output

    plot = tmp_path / "plot.png"
    result = runner.invoke(
        app, ["inspect", str(session), "--plot", str(plot)], env={"COLUMNS": "200"}
    )
    assert result.exit_code == 0, result.output
    assert "/force_sensor/wrench" in result.output
    assert "C_M1_T1_01" in result.output
    assert "simulation: seed 0" in result.output
    assert plot.stat().st_size > 10_000


def test_inspect_reports_a_truncated_file(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "sessions"
    runner.invoke(app, ["simulate", "--out", str(out), "--clip-seconds", "3", "--size", "160x90"])
    full = (out / "C_M1_T1_01.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full[: len(full) // 2])
    result = runner.invoke(app, ["inspect", str(cut)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "damaged file" in result.output
    strict = runner.invoke(app, ["inspect", str(cut), "--strict"])
    assert strict.exit_code != 0
    assert str(cut) in strict.output


def test_inspect_refuses_a_foreign_file(tmp_path: Path) -> None:
    foreign = tmp_path / "notes.mcap"
    foreign.write_text("these are not the bytes you are looking for")
    result = CliRunner().invoke(app, ["inspect", str(foreign)])
    assert result.exit_code != 0
    assert str(foreign) in result.output


def test_simulate_refuses_a_bad_size(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path), "--size", "big"])
    assert result.exit_code == 2
    assert "WIDTHxHEIGHT" in result.output
