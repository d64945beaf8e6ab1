"""A stand-in for the demo's subprocess runner: writes each step's outputs, records what ran."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from cli import demo
from cli.demo import Step

SCORES = {
    "units": "N",
    "columns": ["C", "mean", "unseen_material"],
    "models": [
        {"label": "V+S", "table": {"C": 0.1234, "mean": 0.2, "unseen_material": None}},
        {"label": "dVRK estimate", "table": {"C": 1.5, "mean": 1.25, "unseen_material": 2.0}},
    ],
}
LOOPRATE = {
    "vs": {"median_hz": 40.0},
    "rnn": {"median_hz": 10.0},
    "ratio_vs_over_rnn": 4.0,
}


class FakeRunner:
    """Stands in for the subprocess: writes each step's outputs, records what ran."""

    def __init__(self, fail_step: str | None = None) -> None:
        self.ran: list[str] = []
        self.fail_step = fail_step

    def __call__(self, step: Step, cwd: Path, log: Path, on_line: Callable[[str], None]) -> int:
        self.ran.append(step.name)
        lines = [f"$ {step.command}", *(f"{step.name} line {i}" for i in range(40))]
        log.write_text("\n".join(lines) + "\n", encoding="utf-8")
        on_line(lines[-1])
        if step.name == self.fail_step:
            return 3
        for rel in step.outputs:
            target = cwd / rel
            if rel == demo.SCORE_DIR:
                target.mkdir(parents=True)
                (target / "scores.json").write_text(json.dumps(SCORES), encoding="utf-8")
                (target / "rmse_bars.png").write_bytes(b"\x89PNG")
            elif rel == demo.LOOPRATE_FILE:
                target.write_text(json.dumps(LOOPRATE), encoding="utf-8")
            elif rel == demo.DATASET_REPORT_FILE:
                target.write_text("<!doctype html><title>dataset</title>\n", encoding="utf-8")
            elif rel.endswith(".json"):
                target.write_text("{}", encoding="utf-8")
            else:
                target.mkdir(parents=True)
                (target / "part").write_text(step.name, encoding="utf-8")
        return 0
