"""``acq bench loop-rate`` through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from cli.app import app

runner = CliRunner()


def test_bench_loop_rate(tmp_path: Path) -> None:
    out = tmp_path / "rate.json"
    result = runner.invoke(
        app,
        [
            "bench",
            "loop-rate",
            "--iterations",
            "2",
            "--warmup",
            "0",
            "--backbone",
            "resnet18",
            "--backbone-width",
            "8",
            "--image-size",
            "32",
            "--frame-width",
            "64",
            "--frame-height",
            "48",
            "--runtime",
            "onnx",
            "--json",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "ratio" in result.output
    doc = json.loads(out.read_text())
    assert doc["vs"]["median_hz"] > 0
    assert doc["rnn"]["median_hz"] > 0


def test_bench_rejects_unknown_runtime() -> None:
    result = runner.invoke(app, ["bench", "loop-rate", "--runtime", "tensorrt"])
    assert result.exit_code == 2
    assert "--runtime" in result.output
