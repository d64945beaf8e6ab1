"""``acq inspect`` through the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.app import app

FIXTURES = Path(__file__).parents[2] / "fixtures" / "sessions"
WIDE = {"COLUMNS": "200"}


def test_inspect_a_recorded_session(tmp_path: Path) -> None:
    plot = tmp_path / "plot.png"
    session = FIXTURES / "C_M1_T1_01.mcap"
    result = CliRunner().invoke(app, ["inspect", str(session), "--plot", str(plot)], env=WIDE)
    assert result.exit_code == 0, result.output
    assert "C_M1_T1_01" in result.output
    assert "simulation: seed 0" in result.output
    for topic in ("/force_sensor/wrench", "/PSM/body/jacobian", "/camera/left/image"):
        assert topic in result.output
    assert "1000.0" in result.output  # the force sensor's measured rate
    assert "simulation.json" in result.output
    assert plot.stat().st_size > 10_000


@pytest.mark.filterwarnings("ignore:.*salvaged")
def test_inspect_reports_a_truncated_file(tmp_path: Path) -> None:
    full = (FIXTURES / "C_M1_T1_02.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full[: len(full) * 2 // 3])
    runner = CliRunner()
    result = runner.invoke(app, ["inspect", str(cut)], env=WIDE)
    assert result.exit_code == 0, result.output
    assert "damaged file: kept" in result.output
    strict = runner.invoke(app, ["inspect", str(cut), "--strict"])
    assert strict.exit_code == 4
    assert "cut.mcap" in strict.output


def test_inspect_refuses_a_foreign_file(tmp_path: Path) -> None:
    foreign = tmp_path / "notes.mcap"
    foreign.write_text("these are not the bytes you are looking for")
    result = CliRunner().invoke(app, ["inspect", str(foreign)])
    assert result.exit_code == 4
    assert "notes.mcap" in result.output
