"""The demo's orchestration on fake steps: reuse of finished steps, the error path, the report."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import demo
from cli.app import app
from cli.demo import MODES, DemoError, Step, StepFailedError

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
            elif rel.endswith(".json"):
                target.write_text("{}", encoding="utf-8")
            else:
                target.mkdir(parents=True)
                (target / "part").write_text(step.name, encoding="utf-8")
        return 0


ALL_STEPS = [s.name for s in demo.plan(MODES["quick"], "cpu", 2)]


def test_plan_is_the_documented_chain() -> None:
    steps = demo.plan(MODES["default"], "cpu", 2)
    assert [s.name for s in steps] == [
        "record", "simulate", "manifest", "curate", "verify",
        "train-s", "train-v", "train-vs", "train-rnn", "score", "looprate",
    ]  # fmt: skip
    by_name = {s.name: s for s in steps}
    assert by_name["simulate"].command.startswith("acq simulate --preset paper --clip-seconds 20 ")
    assert "--workers 2" in by_name["curate"].command
    assert by_name["score"].command == (
        "OMP_NUM_THREADS=1 acq score --dataset dataset runs/s runs/v runs/vs runs/rnn --physics"
        " --device cpu --out score"
    )
    assert by_name["score"].env == (("OMP_NUM_THREADS", "1"),)
    assert by_name["simulate"].env == ()
    assert "--backbone resnet18" in by_name["train-vs"].command
    assert "--backbone" not in by_name["train-s"].command
    assert "--seq-len 3" in by_name["train-rnn"].command
    # Every step that reads another's outputs names it, and only steps before it.
    seen: set[str] = set()
    for s in steps:
        assert set(s.needs) <= seen, s.name
        seen.add(s.name)


def test_full_mode_uses_the_study_sizes() -> None:
    steps = {s.name: s for s in demo.plan(demo.params_for(False, True, "cuda"), "cuda", 16)}
    assert "--clip-seconds 120 --size 960x540" in steps["simulate"].command
    assert "--backbone resnet50 --image-size 224" in steps["train-v"].command
    assert "--epochs 100" in steps["train-rnn"].command
    assert "--max-steps" not in steps["train-rnn"].command
    assert "--device cuda" in steps["score"].command
    assert "OMP_NUM_THREADS" not in steps["score"].command


@pytest.mark.parametrize(
    ("quick", "full", "device", "message"),
    [
        (True, True, "cuda", "exclude"),
        (False, True, "cpu", "--device cuda"),
        (False, False, "tpu", "cpu or cuda"),
    ],
)
def test_bad_mode_combinations(quick: bool, full: bool, device: str, message: str) -> None:
    with pytest.raises(DemoError, match=message):
        demo.params_for(quick, full, device)


def test_second_demo_reuses_every_finished_step(tmp_path: Path) -> None:
    first = FakeRunner()
    result = demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=first, workers=2)
    assert first.ran == ALL_STEPS
    assert all(r.status == "done" for r in result.results)
    marker = json.loads((tmp_path / ".done" / "curate").read_text(encoding="utf-8"))
    assert marker["command"].startswith("acq curate --manifest manifest.json")
    second = FakeRunner()
    again = demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=second, workers=2)
    assert second.ran == []
    assert all(r.status == "reused" for r in again.results)
    assert all(r.wall_s is not None for r in again.results)  # the original run's time


def test_changed_command_reruns_that_step_and_what_reads_it(tmp_path: Path) -> None:
    demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=FakeRunner(), workers=2)
    rerun = FakeRunner()
    demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=rerun, workers=1)  # simulate, curate
    assert rerun.ran == [
        "simulate", "manifest", "curate", "verify",
        "train-s", "train-v", "train-vs", "train-rnn", "score",
    ]  # fmt: skip
    assert "record" not in rerun.ran and "looprate" not in rerun.ran


def test_missing_output_or_marker_reruns_the_step(tmp_path: Path) -> None:
    demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=FakeRunner(), workers=2)
    (tmp_path / demo.LOOPRATE_FILE).unlink()
    (tmp_path / ".done" / "train-v").unlink()
    (tmp_path / demo.RUNS_DIR / "v" / "stale").write_text("old", encoding="utf-8")
    rerun = FakeRunner()
    demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=rerun, workers=2)
    assert rerun.ran == ["train-v", "score", "looprate"]
    # The step started clean: what an interrupted run left is gone.
    assert not (tmp_path / demo.RUNS_DIR / "v" / "stale").exists()


def test_failed_step_stops_with_its_log_tail(tmp_path: Path) -> None:
    runner = FakeRunner(fail_step="curate")
    with pytest.raises(StepFailedError) as info:
        demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=runner, workers=2)
    assert runner.ran == ["record", "simulate", "manifest", "curate"]
    err = info.value
    assert err.returncode == 3 and err.step.name == "curate"
    assert "curate line 39" in err.tail and "curate line 5" not in err.tail
    assert not (tmp_path / ".done" / "curate").exists()
    assert (tmp_path / ".done" / "manifest").exists()
    # The next demo resumes at the failed step.
    resumed = FakeRunner()
    demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=resumed, workers=2)
    assert resumed.ran[0] == "curate" and "simulate" not in resumed.ran


def test_report_states_simulated_and_holds_table_plots_rates_commands(tmp_path: Path) -> None:
    result = demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=FakeRunner(), workers=2)
    text = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert result.report == tmp_path / "report.md"
    assert "SIMULATED" in text
    assert "| Model | C | Mean | unseen material |" in text
    assert "| V+S | 0.123 | 0.200 |  |" in text
    assert "![rmse_bars](score/rmse_bars.png)" in text
    assert "V+S / RNN: **4.00×**" in text
    for step in result.results:
        assert f"`{step.step.command}`" in text
    assert "Total wall time" in text


def test_report_without_scores_says_so(tmp_path: Path) -> None:
    result = demo.DemoResult(
        out_dir=tmp_path,
        params=MODES["default"],
        device="cpu",
        results=[],
        wall_s=1.0,
        report=tmp_path / "report.md",
    )
    text = demo.render_report(result)
    assert "(no `score/scores.json`)" in text and "(no `looprate.json`)" in text


def test_subprocess_runner_failure_exits_non_zero_with_tail(tmp_path: Path) -> None:
    """A real failing ``acq`` command: the demo command exits with its code and its log tail."""
    step = Step("verify", "verify", ("verify", "no-such-dataset"))
    log = tmp_path / "verify.log"
    lines: list[str] = []
    rc = demo.subprocess_runner(step, tmp_path, log, lines.append)
    assert rc != 0
    text = log.read_text(encoding="utf-8")
    assert text.startswith("$ acq verify no-such-dataset\n")
    assert "no-such-dataset" in text and lines


def test_demo_command_rejects_full_on_cpu(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--full"])
    assert result.exit_code == 2
    assert "--device cuda" in result.output


def test_demo_command_failure_prints_tail(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(demo, "subprocess_runner", FakeRunner(fail_step="simulate"))
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--quick"])
    assert result.exit_code == 3, result.output
    assert "step simulate failed" in result.output
    assert "simulate line 39" in result.output
