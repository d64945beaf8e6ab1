"""The study's findings as functions of a score table: each holds, fails, or sits within spread."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from cli.demo import findings as fd
from cli.demo.findings import Outcome, ScoreTable

Cells = dict[str, float | None]


def _row(mean: float, material: float, tool: float) -> Cells:
    return {"C": mean, fd.MEAN: mean, fd.UNSEEN_MATERIAL: material, fd.UNSEEN_TOOL: tool}


def study_like() -> dict[str, Cells]:
    """A table where every finding holds clearly (margins of 0.05 N or more)."""
    return {
        fd.S: _row(0.25, 0.20, 0.35),
        fd.V: _row(0.50, 0.95, 0.55),
        fd.VS: _row(0.20, 0.28, 0.25),
        fd.RNN: _row(0.45, 0.60, 0.50),
        fd.PHYSICS: _row(0.60, 0.40, 0.70),
        "dVRK estimate": _row(0.90, 0.90, 0.90),  # never one of the five compared
        fd.S_NO_KINEMATICS: _row(0.27, 0.22, 0.37),
        fd.S_NO_FORCE: _row(0.40, 0.35, 0.50),
    }


def _seeds(*deltas: float) -> tuple[Cells, ...]:
    """S's row shifted by each delta in every column (delta 0 is the table's own S)."""
    base = study_like()[fd.S]
    return tuple({k: None if v is None else v + d for k, v in base.items()} for d in deltas)


def _with(rows: dict[str, Cells], name: str, **cells: float) -> dict[str, Cells]:
    rows[name] = {**rows[name], **cells}
    return rows


FINDINGS: list[Callable[[ScoreTable], fd.Finding]] = [
    fd.vs_best_mean,
    fd.s_best_unseen_material,
    fd.v_fails_unseen_material,
    fd.vs_best_unseen_tool,
    fd.physics_worst_except_unseen_material,
    fd.force_ablation_hurts_more,
]


@pytest.mark.parametrize("finding", FINDINGS)
def test_each_finding_holds_on_a_table_like_the_studys(
    finding: Callable[[ScoreTable], fd.Finding],
) -> None:
    result = finding(ScoreTable(study_like(), _seeds(0.0, 0.01, -0.01)))
    assert result.outcome is Outcome.HOLDS, result
    for c in result.comparisons:
        assert c.margin is not None and c.spread is not None and c.margin > c.spread
    assert result.seeds == 3


# Each case breaks one finding by moving one cell (N); the same finding then fails.
BROKEN = [
    (fd.vs_best_mean, fd.VS, {fd.MEAN: 0.30}, -0.05),  # S (0.25) is now best
    (fd.s_best_unseen_material, fd.S, {fd.UNSEEN_MATERIAL: 0.30}, -0.02),  # V+S 0.28
    (fd.v_fails_unseen_material, fd.V, {fd.UNSEEN_MATERIAL: 0.55}, -0.10),  # RNN rises 0.15
    (fd.vs_best_unseen_tool, fd.VS, {fd.UNSEEN_TOOL: 0.40}, -0.05),  # S 0.35
    (fd.force_ablation_hurts_more, fd.S_NO_FORCE, {fd.MEAN: 0.26}, -0.01),  # no kin 0.27
]


@pytest.mark.parametrize(("finding", "name", "cells", "margin"), BROKEN)
def test_a_finding_that_does_not_reproduce_says_so_with_its_margin(
    finding: Callable[[ScoreTable], fd.Finding], name: str, cells: Cells, margin: float
) -> None:
    rows = _with(study_like(), name, **{k: v for k, v in cells.items() if v is not None})
    assert finding(ScoreTable(study_like(), _seeds(0.0, 0.002))).outcome is Outcome.HOLDS
    result = finding(ScoreTable(rows, _seeds(0.0, 0.002)))
    assert result.outcome is Outcome.FAILS
    assert result.comparisons[0].margin == pytest.approx(margin)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_difference_within_the_seed_spread_is_neither_held_nor_refuted(sign: float) -> None:
    # V+S ahead of (sign +) or behind (sign -) S by 0.01 N; S's seeds range over 0.03 N.
    rows = _with(study_like(), fd.VS, **{fd.MEAN: 0.25 - sign * 0.01})
    result = fd.vs_best_mean(ScoreTable(rows, _seeds(0.0, 0.03, 0.01)))
    assert result.outcome is Outcome.WITHIN
    (c,) = result.comparisons
    assert c.margin == pytest.approx(sign * 0.01) and c.spread == pytest.approx(0.03)
    # The same difference with one seed only (no spread measured) is judged by its sign.
    alone = fd.vs_best_mean(ScoreTable(rows, _seeds(0.0)))
    assert alone.outcome is (Outcome.HOLDS if sign > 0 else Outcome.FAILS)
    assert alone.comparisons[0].spread is None and alone.seeds == 1


def test_spread_is_the_range_of_the_same_statistic_over_seeds() -> None:
    seeds = ({fd.MEAN: 0.20, fd.UNSEEN_MATERIAL: 0.30}, {fd.MEAN: 0.24, fd.UNSEEN_MATERIAL: 0.31})
    table = ScoreTable({}, seeds)
    assert fd.spread(table, fd.column(fd.MEAN)) == pytest.approx(0.04)
    # The rise from mean to unseen material: 0.10 and 0.07.
    assert fd.spread(table, fd.rise(fd.UNSEEN_MATERIAL)) == pytest.approx(0.03)
    assert fd.spread(ScoreTable({}, seeds[:1]), fd.column(fd.MEAN)) is None


def test_v_fails_compares_its_rise_not_its_level() -> None:
    """V worst on the unseen material but no worse than on the configurations: not its failure."""
    rows = _with(study_like(), fd.V, **{fd.MEAN: 0.90, fd.UNSEEN_MATERIAL: 0.95})
    result = fd.v_fails_unseen_material(ScoreTable(rows))
    assert result.outcome is Outcome.FAILS
    assert "V +0.050 N" in result.comparisons[0].text
    assert "×1.06" in result.notes[0]


def test_physics_worst_needs_every_part() -> None:
    ok = fd.physics_worst_except_unseen_material(ScoreTable(study_like()))
    assert [c.outcome for c in ok.comparisons] == [Outcome.HOLDS] * 3
    # Worst on the unseen material as well: the exception fails, so the finding does.
    rows = _with(study_like(), fd.PHYSICS, **{fd.UNSEEN_MATERIAL: 1.0})
    result = fd.physics_worst_except_unseen_material(ScoreTable(rows))
    assert [c.outcome for c in result.comparisons] == [
        Outcome.HOLDS,
        Outcome.HOLDS,
        Outcome.FAILS,
    ]
    assert result.outcome is Outcome.FAILS
    # Not worst on the mean (as in the demo, where V and the RNN trail it).
    rows = _with(study_like(), fd.PHYSICS, **{fd.MEAN: 0.30})
    assert fd.physics_worst_except_unseen_material(ScoreTable(rows)).outcome is Outcome.FAILS


def test_the_dvrk_estimate_and_ablations_are_not_contenders() -> None:
    rows = _with(study_like(), "dVRK estimate", **{fd.MEAN: 0.01})
    rows = _with(rows, fd.S_NO_FORCE, **{fd.MEAN: 0.02})
    assert fd.vs_best_mean(ScoreTable(rows)).outcome is Outcome.HOLDS


def test_a_missing_row_or_cell_is_not_checked() -> None:
    rows = study_like()
    del rows[fd.S_NO_FORCE]
    result = fd.force_ablation_hurts_more(ScoreTable(rows))
    assert result.outcome is Outcome.MISSING
    assert "S (no force)" in result.comparisons[0].text
    rows = study_like()
    rows[fd.RNN][fd.MEAN] = None
    assert fd.vs_best_mean(ScoreTable(rows)).outcome is Outcome.MISSING


def test_loop_rate_finding() -> None:
    held = fd.vs_loop_faster((227.0, 199.0))
    assert held.outcome is Outcome.HOLDS and "×1.14" in held.comparisons[0].text
    assert held.comparisons[0].margin == pytest.approx(28.0)
    assert fd.vs_loop_faster((190.0, 199.0)).outcome is Outcome.FAILS
    assert fd.vs_loop_faster(None).outcome is Outcome.MISSING


def test_study_findings_are_the_seven_in_order() -> None:
    found = fd.study_findings(ScoreTable(study_like(), _seeds(0.0, 0.01)), (2.0, 1.0))
    assert [f.number for f in found] == [1, 2, 3, 4, 5, 6, 7]
    assert all(f.outcome is Outcome.HOLDS for f in found)


def test_row_names_are_the_labels_acq_score_writes() -> None:
    from estimators import score, score_table

    assert fd.PHYSICS == score.PHYSICS_LABEL
    assert [score._KIND_LABELS[k] for k in ("s", "v", "vs", "rnn")] == [fd.S, fd.V, fd.VS, fd.RNN]
    assert {fd.S_NO_KINEMATICS, fd.S_NO_FORCE} == {
        f"S ({v})" for v in score._ABLATION_LABELS.values()
    }
    assert {fd.MEAN, fd.UNSEEN_MATERIAL, fd.UNSEEN_TOOL} <= set(score_table.TABLE_COLUMNS)
