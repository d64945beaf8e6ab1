"""Progress and logs without a terminal (``cli.logs``): the format chosen, the lines, JSON
lines, the library's loggers without handlers, and the demo's step lines."""

from __future__ import annotations

import io
import json
import logging
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import logs
from cli.app import app
from cli.commands.demo import _Lines
from cli.demo.plan import Step, StepResult

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def clean(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.delenv(logs.ENV_VAR, raising=False)
    logs.reset()
    yield
    logs.reset()


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_format_follows_the_option_the_environment_and_the_terminal(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert logs.resolve(None, io.StringIO()) == "plain"
    assert logs.resolve(None, _Tty()) == "rich"
    assert logs.resolve("json", _Tty()) == "json"
    monkeypatch.setenv(logs.ENV_VAR, "json")
    assert logs.resolve(None, _Tty()) == "json"
    assert logs.resolve("plain", _Tty()) == "plain"  # the option wins
    with pytest.raises(logs.LogFormatError, match="--log-format 'xml'"):
        logs.resolve("xml")


def test_plain_lines_say_how_far_with_parts_throttled(capsys: pytest.CaptureFixture[str]) -> None:
    assert logs.setup("plain") == "plain"
    with logs.Progress("unit", "clips", total=2, every_s=3600.0) as progress:
        progress.info("starting")
        progress.part("a", 5, 10, "frames")  # within every_s of the first: no line
        progress.step("a", detail="12 rows")
        progress.warning("b: no camera")
        progress.step("b")
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4, lines
    assert lines[0].endswith("unit: starting")
    assert "unit: 1/2 clips (50%)" in lines[1] and "left: a: 12 rows" in lines[1]
    assert "unit: warning: b: no camera" in lines[2]
    assert "2/2 clips (100%)" in lines[3] and "left" not in lines[3]


def test_a_long_part_gets_a_line_every_few_seconds(capsys: pytest.CaptureFixture[str]) -> None:
    logs.setup("plain")
    progress = logs.Progress("unit", "clips", total=1, every_s=0.0)
    progress.part("a", 1, 4, "frames")
    progress.part("a", 2, 4, "frames")
    out = capsys.readouterr().out
    assert "a: 2/4 frames (50%)" in out


def test_json_lines_carry_the_figures_and_library_messages(
    capsys: pytest.CaptureFixture[str],
) -> None:
    logs.setup("json")
    progress = logs.Progress("unit", "epochs", total=4)
    progress.step("e1", loss=0.5)  # a figure for the JSON line
    logging.getLogger("estimators.train").info("epoch %d done", 1)
    logging.getLogger("elsewhere").info("not ours")  # another package's logger: not routed
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(records) == 2
    step, library = records
    assert step["event"] == "step" and step["done"] == 1 and step["total"] == 4
    assert step["unit"] == "epochs" and step["loss"] == 0.5 and step["logger"] == "cli.unit"
    assert library["logger"] == "estimators.train" and library["message"] == "epoch 1 done"


def test_on_a_terminal_only_warnings_of_the_library_are_printed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    logs.setup("rich")
    logging.getLogger("dataset.curate").info("quiet")
    logging.getLogger("dataset.curate").warning("loud")
    captured = capsys.readouterr()
    assert captured.out == "" and "dataset.curate: warning: loud" in captured.err


def test_the_library_installs_no_handler() -> None:
    code = (
        "import logging, importlib\n"
        "for m in ('schemas.rig', 'acquisition.recorder', 'dataset.curate', 'estimators.train',"
        " 'cli.app', 'forcekit_pytest.files'):\n"
        "    importlib.import_module(m)\n"
        "names = [n for n in logging.root.manager.loggerDict if n.split('.')[0] in"
        " ('schemas', 'acquisition', 'dataset', 'estimators', 'cli', 'forcekit_pytest')]\n"
        "assert 'estimators.train' in names, names\n"
        "bad = [n for n in names if getattr(logging.getLogger(n), 'handlers', [])]\n"
        "assert not bad and not logging.root.handlers, bad\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=False
    )
    assert proc.returncode == 0, proc.stderr


def test_simulate_without_a_terminal_writes_json_lines_then_its_summary(tmp_path: Path) -> None:
    args = ["--log-format", "json", "simulate", "--out", str(tmp_path), "--clip-seconds", "1"]
    result = CliRunner().invoke(app, [*args, "--size", "64x36", "--clip", "C_M1_T1_05"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    records = [json.loads(line) for line in lines if line.startswith("{")]
    steps = [r for r in records if r["event"] == "step"]
    assert [(s["done"], s["total"], s["note"]) for s in steps] == [(1, 1, "C_M1_T1_05.mcap")]
    assert "wrote 1 session(s)" in result.output  # the summary, as on a terminal


def test_the_demo_says_each_step_start_end_and_reuse(capsys: pytest.CaptureFixture[str]) -> None:
    logs.setup("plain")
    steps = [Step("simulate", "Simulate", ("simulate",)), Step("curate", "Curate", ("curate",))]
    results = [StepResult(step=s) for s in steps]
    lines = _Lines(logs.Progress("demo", "steps", every_s=0.0))
    lines.update(results)
    results[0].status, results[0].wall_s = "reused", 3.0
    lines.update(results)
    results[1].status, results[1].started = "running", 0.0
    lines.update(results)
    results[1].last_line = "7:00:00 curate: 1/2 clips"
    lines.update(results)
    results[1].status, results[1].wall_s = "done", 4.5
    lines.update(results)
    out = capsys.readouterr().out.splitlines()
    assert "2 steps" in out[0]
    assert "1/2 steps (50%)" in out[1] and "simulate: reused (took 3.0 s)" in out[1]
    assert "step 2/2 curate: Curate: $ acq curate" in out[2]
    assert out[3].endswith("curate (0 s): curate: 1/2 clips")  # the child's clock dropped
    assert "2/2 steps (100%)" in out[4] and "curate: done in 4.5 s" in out[4]
    assert len(out) == 5
