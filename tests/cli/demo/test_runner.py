"""The demo's runner on fake steps: reuse of finished steps, reruns, the error path."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli import demo
from cli.demo import MODES, Step, StepFailedError
from tests.cli.demo.fakes import FakeRunner

ALL_STEPS = [s.name for s in demo.plan_steps(MODES["quick"], "cpu", 2)]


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
        "simulate", "manifest", "curate", "verify", "dataset-report",
        "train-s", "train-v", "train-vs", "train-rnn", "train-s-nokin", "train-s-noforce",
        "train-s-seed1", "score",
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
