"""The demo's report: what it states, from the steps' files and the split preset."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli import demo
from cli.demo import MODES
from schemas import split_rules
from schemas.manifest import Split, Trim
from schemas.split_rules import split_preset
from tests.cli.demo.fakes import FakeRunner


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


def _result(tmp_path: Path, mode: str = "quick") -> demo.DemoResult:
    return demo.DemoResult(
        out_dir=tmp_path,
        params=MODES["quick" if mode == "quick" else "default"],
        device="cpu",
        results=[],
        wall_s=1.0,
        report=tmp_path / "report.md",
    )


def test_report_states_the_presets_clip_count_and_trims(tmp_path: Path) -> None:
    text = demo.render_report(_result(tmp_path))
    assert "Clips: 42 (paper preset) of 6 s" in text
    assert "(the first 80 and last 10, 3 s at 30 fps), so on about 3 s of each." in text


def test_report_follows_an_edited_preset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The numbers are read from the preset the manifest step uses, not restated."""
    rules = split_preset("paper")
    rules.splits[Split.TRAIN] = rules.splits[Split.TRAIN][1:]  # 12 fewer clips
    rules.trims[Split.TEST_SEEN] = Trim(head_frames=30, tail_frames=0)
    rules.trims[Split.TEST_UNSEEN] = Trim(head_frames=60, tail_frames=30)
    monkeypatch.setitem(split_rules.SPLIT_PRESETS, "paper", rules)
    text = demo.render_report(_result(tmp_path))
    assert "Clips: 30 (paper preset)" in text
    assert (
        "(test_seen: the first 30 and last 0; test_unseen: the first 60 and last 30, up to 3 s"
        " at 30 fps), so on about 3 s of each." in text
    )
    rules.trims.clear()
    assert "Test clips are scored whole (6 s each)." in demo.render_report(_result(tmp_path))
