"""Scoring: RMSE per clip then per condition, trims, and the Table I layout."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from estimators import physics, score, score_labels, score_table
from estimators.errors import EstimatorError
from tests.estimators import fixtures_physics as fx


def _labels(clips: list[str], conditions: list[str], force: np.ndarray) -> score_labels.Labels:
    n = len(clips)
    return score_labels.Labels(
        clip=np.asarray(clips, dtype=np.str_),
        condition=np.asarray(conditions, dtype=np.str_),
        frame_index=np.arange(n, dtype=np.int64),
        timestamp_s=np.arange(n) / 30.0,
        force_n=force,
        kept=np.ones(n, dtype=bool),
    )


def test_rmse_per_clip_then_per_condition_by_hand() -> None:
    # Two clips of condition C (2 rows and 4 rows) and one of L2.
    clips = ["C_a"] * 2 + ["C_b"] * 4 + ["L2_a"] * 2
    conds = ["C"] * 6 + ["L2"] * 2
    truth = np.zeros((8, 3))
    est = np.zeros((8, 3))
    est[0:2, 0] = [3.0, 4.0]  # C_a fx errors 3, 4 → sqrt(12.5)
    est[2:6, 1] = 1.0  # C_b fy errors all 1 → 1
    est[6:8, 2] = [2.0, -2.0]  # L2_a fz → 2
    s = score_table.score_model("m", est, _labels(clips, conds, truth))
    by_clip = {c.clip: c for c in s.clips}
    assert by_clip["C_a"].rmse_n == pytest.approx((np.sqrt(12.5), 0.0, 0.0))
    assert by_clip["C_b"].rmse_n == pytest.approx((0.0, 1.0, 0.0))
    c = s.conditions["C"]
    # Per clip then averaged: clips weigh equally, not by their row counts.
    assert c.rmse_n == pytest.approx((np.sqrt(12.5) / 2, 0.5, 0.0))
    assert c.mean_n == pytest.approx((np.sqrt(12.5) / 3 + 1 / 3) / 2)
    assert c.clips == 2
    assert s.conditions["L2"].mean_n == pytest.approx(2 / 3)
    # Mean column: over configurations only.
    assert s.cell("mean") == pytest.approx((c.mean_n + 2 / 3) / 2)


def test_mean_column_ignores_unseen_conditions_and_blanks() -> None:
    clips = ["C_a", "unseen", "tool"]
    conds = ["C", "unseen_material", "unseen_tool"]
    est = np.array([[1.0, 1.0, 1.0], [9.0, 9.0, 9.0], [5.0, 5.0, 5.0]])
    s = score_table.score_model("m", est, _labels(clips, conds, np.zeros((3, 3))))
    assert s.cell("mean") == pytest.approx(1.0)
    assert s.cell("unseen_material") == pytest.approx(9.0)
    assert s.cell("L3") is None
    row = score_table.table_rows([s])[0]
    assert row[0] == "m"
    assert row[1 + score_table.TABLE_COLUMNS.index("L3")] == ""
    assert row[1 + score_table.TABLE_COLUMNS.index("C")] == "1.000"
    assert row[1 + score_table.TABLE_COLUMNS.index("mean")] == "1.000"


def test_table_columns_follow_table_one() -> None:
    assert score_table.TABLE_COLUMNS == (
        "L3",
        "L2",
        "L1",
        "C",
        "R1",
        "R2",
        "R3",
        "Z1",
        "Z2",
        "Z3",
        "mean",
        "unseen_material",
        "unseen_tool",
    )
    md = score_table.to_markdown([])
    assert md.splitlines()[0] == (
        "| Model | L3 | L2 | L1 | C | R1 | R2 | R3 | Z1 | Z2 | Z3 | Mean | unseen material |"
        " unseen tool |"
    )


def test_trim_mask_drops_head_and_tail_of_each_clip() -> None:
    clip = np.asarray(["a"] * 10 + ["b"] * 5 + ["c"] * 2, dtype=np.str_)
    kept = score_labels.trim_mask(clip, 3, 2)
    assert kept[:10].tolist() == [False] * 3 + [True] * 5 + [False] * 2
    assert kept[10:15].tolist() == [False] * 3 + [False] * 2
    assert not kept[15:].any()


def test_align_requires_a_prediction_for_every_scored_row() -> None:
    labels = _labels(["a", "a"], ["C", "C"], np.zeros((2, 3)))
    pred = physics.ForcePredictions(
        force_n=np.ones((1, 3)),
        clip=np.asarray(["a"]),
        frame_index=np.asarray([1]),
        condition=np.asarray(["C"]),
    )
    with pytest.raises(EstimatorError, match="no prediction"):
        score.align(pred, labels, "run-x")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    params = fx.true_parameters(seed=11)
    root = tmp_path_factory.mktemp("score") / "ds"
    return fx.write_dataset(
        root,
        {
            "train": fx.clips_for(["C_M1_T1_00", "L2_M1_T1_00", "R2_M1_T1_00"], 200, params, 1),
            "test_seen": fx.clips_for(["C_M1_T1_05", "L2_M1_T1_05"], 200, params, 2),
            "test_unseen": fx.clips_for(["L1_M1_T1_00", "C_M2_T1_00"], 200, params, 3),
        },
        # test_seen was trimmed at curation; test_unseen was not, so scoring trims it.
        trims={"train": (0, 0), "test_seen": (20, 5)},
    )


def test_trims_not_applied_twice_and_default(dataset: Path, tmp_path: Path) -> None:
    labels, trims = score_labels.load_test_labels(dataset)
    assert trims == {"test_seen": (0, 0), "test_unseen": score_labels.DEFAULT_TEST_TRIM}
    seen = np.char.startswith(labels.clip, "C_M1_T1_05") | np.char.startswith(
        labels.clip, "L2_M1_T1_05"
    )
    assert int(labels.kept[seen].sum()) == 2 * 200
    assert int(labels.kept[~seen].sum()) == 2 * (200 - 90)
    # The first 80 rows of each untrimmed clip are dropped, by position in frame order.
    first = labels.clip == "L1_M1_T1_00"
    assert labels.frame_index[first & labels.kept].min() == 80
    assert labels.frame_index[first & labels.kept].max() == 189
    # Without info.json trims or a manifest: the study's trim on both test splits.
    assert score_labels.split_trims(tmp_path, None) == {
        "test_seen": score_labels.DEFAULT_TEST_TRIM,
        "test_unseen": score_labels.DEFAULT_TEST_TRIM,
    }


def test_manifest_trims_count_as_curated(tmp_path: Path) -> None:
    (tmp_path / "manifest.json").write_text(
        json.dumps(
            {
                "sessions_root": "s",
                "splits": {"test_seen": []},
                "trims": {"test_seen": {"head_frames": 80, "tail_frames": 10}},
            }
        )
    )
    assert score_labels.split_trims(tmp_path, None)["test_seen"] == (0, 0)


def test_score_dataset_writes_table_and_plots(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    report = score.score_dataset(dataset, [], out, physics=True)
    labels = [s.label for s in report.scores]
    assert labels == ["physics", "dVRK estimate"]
    phys, dvrk = report.scores
    # The fixture's efforts follow the model exactly, so physics nearly recovers the force.
    assert phys.cell("mean") is not None
    assert phys.cell("mean") < 0.05 < dvrk.cell("mean")  # type: ignore[operator]
    assert phys.cell("L3") is None
    assert phys.cell("unseen_material") is not None
    assert phys.cell("unseen_tool") is None
    for key in ("markdown", "csv", "json", "bars", "trajectory"):
        assert report.files[key].is_file()
        assert report.files[key].stat().st_size > 0
    assert report.files["bars"].read_bytes()[:4] == b"\x89PNG"
    rows = list(csv.reader(io.StringIO(report.files["csv"].read_text())))
    assert rows[0][0] == "model"
    assert rows[0][1:] == list(score_table.TABLE_COLUMNS)
    assert rows[2][0] == "dVRK estimate"
    doc = json.loads(report.files["json"].read_text())
    assert doc["trims_applied_at_curation"]["test_seen"] == [20, 5]
    assert doc["dvrk_frame_source"] == "physics baseline fit on train"
    assert doc["trims_applied_by_score"]["test_unseen"] == [80, 10]
    assert {c["clip"] for c in doc["models"][0]["clips"]} == {
        "C_M1_T1_05",
        "L2_M1_T1_05",
        "L1_M1_T1_00",
        "C_M2_T1_00",
    }
    # The fitted baseline was saved as a run, which scoring takes back as a RUN.
    again = score.score_dataset(dataset, [out / "physics-run"], None)
    assert [s.label for s in again.scores] == ["physics", "dVRK estimate"]
    assert again.scores[0].cell("C") == pytest.approx(phys.cell("C"))
