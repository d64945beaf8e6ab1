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


# --------------------------------------------------------------------------------------------
# The findings and the dataset page

#: mean, unseen material, unseen tool (N) per row, in the order acq score writes them.
_CELLS = {
    "runs/s": ("S", 0.250, 0.200, 0.350),
    "runs/v": ("V", 0.500, 0.950, 0.550),
    "runs/vs": ("V+S", 0.240, 0.280, 0.250),
    "runs/rnn": ("RNN", 0.450, 0.600, 0.500),
    "runs/s-nokin": ("S (no kinematics)", 0.270, 0.220, 0.370),
    "runs/s-noforce": ("S (no force)", 0.400, 0.350, 0.500),
    "runs/s-seed1": ("S #2", 0.280, 0.210, 0.360),
    "runs/s-seed2": ("S #3", 0.260, 0.190, 0.340),
    None: ("physics", 0.600, 0.400, 0.700),
    "": ("dVRK estimate", 0.900, 0.900, 0.900),
}


def _scores(runs: list[str]) -> dict[str, object]:
    models = [
        {
            "label": label,
            "table": {"C": mean, "mean": mean, "unseen_material": um, "unseen_tool": ut},
        }
        for label, mean, um, ut in _CELLS.values()
    ]
    return {
        "units": "N",
        "columns": ["C", "mean", "unseen_material", "unseen_tool"],
        "runs": runs,
        "models": models,
    }


def _full_result(tmp_path: Path, runs: list[str] | None = None) -> demo.DemoResult:
    listed = [r for r in _CELLS if r] if runs is None else runs
    page = tmp_path / demo.DATASET_REPORT_FILE
    page.write_text("<!doctype html>\n", encoding="utf-8")
    return demo.DemoResult(
        out_dir=tmp_path,
        params=MODES["default"],
        device="cpu",
        results=[],
        wall_s=1.0,
        report=tmp_path / "report.md",
        scores=_scores(listed),
        looprate={"vs": {"median_hz": 227.0}, "rnn": {"median_hz": 199.0}},
        dataset_report=page,
    )


def test_report_states_each_finding_as_a_checked_line_with_its_numbers(tmp_path: Path) -> None:
    text = demo.render_report(_full_result(tmp_path))
    lines = text.splitlines()
    findings = [ln for ln in lines if ln.startswith("- [")]
    assert [ln[:9] for ln in findings] == [
        "- [ ] **(", "- [x] **(", "- [x] **(", "- [x] **(", "- [x] **(", "- [x] **(", "- [x] **(",
    ]  # fmt: skip
    # (1): V+S 0.240 against S 0.250: 0.010 N, within S's 0.030 N range over three seeds.
    assert findings[0] == (
        "- [ ] **(1) V+S has the best mean over configurations**: within spread. "
        "mean over configurations: V+S 0.240 N; next best S 0.250 N; margin +0.010 N, "
        "run-to-run spread 0.030 N (range of S over 3 seeds): the difference is within it."
    )
    assert "S (no force) 0.400" not in findings[5]  # ablations are stated as their own line
    assert (
        "without force 0.400 N (+0.150 N); without kinematics 0.270 N (+0.020 N)" in (findings[5])
    )
    assert "V+S 227.0 Hz; RNN 199.0 Hz (×1.14)" in findings[6]
    assert "6 of 7 hold." in text
    # Finding (5) lists its three comparisons below it.
    at = lines.index(findings[4])
    assert [ln.split(":")[0] for ln in lines[at + 1 : at + 4]] == ["  - holds"] * 3


def test_report_shows_seeds_apart_from_table_i_by_their_run(tmp_path: Path) -> None:
    text = demo.render_report(_full_result(tmp_path))
    table_i = text.split("## Table I")[1].split("S with 3 seeds")[0]
    assert "| S (no force) | 0.400 |" in table_i
    assert "seed" not in table_i and "#2" not in text
    seeds = text.split("S with 3 seeds")[1].split("## ")[0]
    assert "| S (seed 0) | 0.250 | 0.250 | 0.200 | 0.350 |" in seeds
    assert "| S (seed 1) | 0.280 |" in seeds and "| S (seed 2) | 0.260 |" in seeds
    assert "| range (max − min) | 0.030 | 0.030 | 0.020 | 0.020 |" in seeds


def test_report_keeps_labels_when_the_runs_list_does_not_match(tmp_path: Path) -> None:
    """A row is a demo run only where scores.json's runs list and the row's label agree."""
    listed = [r for r in _CELLS if r]
    swapped = [*listed[:4], listed[6], listed[5], listed[4], listed[7]]  # nokin <-> seed1
    text = demo.render_report(_full_result(tmp_path, swapped))
    assert "| S #2 | 0.280 |" in text.split("## Table I")[1]  # acq score's own label
    assert "| S (no kinematics) | 0.270 |" in text
    table = demo.score_table(_scores(swapped), demo.train_runs(MODES["default"]))
    assert len(table.s_seeds) == 2  # S and seed 2, still named by their runs


def test_report_links_the_dataset_page_relatively(tmp_path: Path) -> None:
    result = demo.run_demo(tmp_path, MODES["quick"], "cpu", runner=FakeRunner(), workers=2)
    assert result.dataset_report == tmp_path / demo.DATASET_REPORT_FILE
    text = result.report.read_text(encoding="utf-8")
    assert "[dataset-report.html](dataset-report.html)" in text
    # The fake's scores.json lacks most rows: those findings say so rather than vanish.
    assert text.count("**: not checked.") == 6
    assert "- [x] **(7) the V+S loop is faster than the RNN's**: holds." in text
    (tmp_path / demo.DATASET_REPORT_FILE).unlink()
    (tmp_path / ".done" / "dataset-report").unlink()
    no_page = _result(tmp_path)
    assert "(no `dataset-report.html`)" in demo.render_report(no_page)
