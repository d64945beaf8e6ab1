"""``acq demo`` through the CLI: bad options, a failing step, and ``--quick`` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import demo
from cli.app import app
from cli.demo import runner as demo_runner
from tests.cli.demo.fakes import FakeRunner

WIDE = {"COLUMNS": "200"}


def test_demo_command_rejects_full_on_cpu(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--full"])
    assert result.exit_code == 2
    assert "--device cuda" in result.output


def test_demo_command_failure_prints_tail(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(demo_runner, "subprocess_runner", FakeRunner(fail_step="simulate"))
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--quick"])
    assert result.exit_code == 3, result.output
    assert "step simulate failed" in result.output
    assert "simulate line 39" in result.output


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_quick_demo_end_to_end_then_reused(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out)], env=WIDE)
    assert result.exit_code == 0, result.output
    report = out / "report.md"
    assert result.output.rstrip().splitlines()[-1] == f"report: {report}"
    text = report.read_text(encoding="utf-8")
    assert "SIMULATED" in text
    for label in ("| S |", "| V |", "| V+S |", "| RNN |", "| physics |", "| dVRK estimate |"):
        assert label in text, label
    assert "](score/" in text and ".png)" in text
    assert "V+S / RNN:" in text
    # Each of the study's seven findings is a checked line; the dataset's page is linked.
    findings = [ln for ln in text.splitlines() if ln.startswith(("- [x] **(", "- [ ] **("))]
    assert [ln[9] for ln in findings] == [str(n) for n in range(1, 8)]
    assert "[dataset-report.html](dataset-report.html)" in text
    assert (out / demo.DATASET_REPORT_FILE).stat().st_size > 0
    assert "| S (no force) |" in text and "| S (seed 1) |" in text
    scores = json.loads((out / "score" / "scores.json").read_text(encoding="utf-8"))
    # S V V+S RNN, S without kinematics, without force, S's second seed, physics, dVRK.
    assert len(scores["models"]) == 9
    assert len(list((out / "sessions").glob("*.mcap"))) == 42
    assert (out / "sessions-live" / f"{demo.LIVE_CLIP}.mcap").stat().st_size > 0
    for name in ("record", "simulate", "curate", "train-rnn", "score", "looprate"):
        marker = json.loads((out / ".done" / name).read_text(encoding="utf-8"))
        log = (out / "logs" / f"{name}.log").read_text(encoding="utf-8")
        assert log.splitlines()[0] == f"$ {marker['command']}"
        assert f"acq {name.split('-')[0]}" in marker["command"] or name == "looprate"

    again = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out)], env=WIDE)
    assert again.exit_code == 0, again.output
    assert "15 step(s) reused" in again.output
    assert "| score | reused |" in report.read_text(encoding="utf-8")
