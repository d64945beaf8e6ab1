"""Table I of the study: RMSE per clip, averaged per condition, and the table's renderings.

RMSE (N) per force axis, and its mean over the three axes, is computed **per clip** on the
clip's trimmed rows, then averaged over the clips of each condition, as the study does. The
Table I cell of a model and condition is that per-condition mean over axes; its ``Mean``
column averages the ten configurations (L3 … Z3) that have clips, never the two unseen
conditions; a condition without clips is blank.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from estimators.score_labels import Labels
from schemas.conditions import Condition, Configuration
from schemas.features import FORCE_LABELS

if TYPE_CHECKING:
    from rich.table import Table

F64 = npt.NDArray[np.float64]

#: Table I's configuration columns, then Mean, then the two unseen conditions.
CONFIGURATION_COLUMNS: tuple[str, ...] = tuple(c.value for c in Configuration)
UNSEEN_COLUMNS: tuple[str, ...] = (
    Condition.UNSEEN_MATERIAL.value,
    Condition.UNSEEN_TOOL.value,
)
MEAN_COLUMN = "mean"
TABLE_COLUMNS: tuple[str, ...] = (*CONFIGURATION_COLUMNS, MEAN_COLUMN, *UNSEEN_COLUMNS)
COLUMN_TITLES: dict[str, str] = {
    **{c: c for c in CONFIGURATION_COLUMNS},
    MEAN_COLUMN: "Mean",
    Condition.UNSEEN_MATERIAL.value: "unseen material",
    Condition.UNSEEN_TOOL.value: "unseen tool",
}


@dataclass(frozen=True)
class ClipScore:
    """RMSE of one clip over its kept rows."""

    clip: str
    condition: str
    rows: int
    rmse_n: tuple[float, float, float]

    @property
    def mean_n(self) -> float:
        """Mean of the three axes' RMSE."""
        return float(np.mean(self.rmse_n))


@dataclass(frozen=True)
class ConditionScore:
    """Per-condition averages of the clips' RMSE."""

    condition: str
    clips: int
    rmse_n: tuple[float, float, float]
    mean_n: float


@dataclass(frozen=True)
class ModelScore:
    """One Table I row: a model's clip scores and their per-condition averages."""

    label: str
    clips: tuple[ClipScore, ...]
    conditions: dict[str, ConditionScore] = field(default_factory=dict)

    def cell(self, column: str) -> float | None:
        """Table I value of ``column`` (N), or None where it is blank."""
        if column == MEAN_COLUMN:
            values = [
                self.conditions[c].mean_n for c in CONFIGURATION_COLUMNS if c in self.conditions
            ]
            return float(np.mean(values)) if values else None
        score = self.conditions.get(column)
        return None if score is None else score.mean_n


# --------------------------------------------------------------------------------------------
# RMSE


def clip_scores(estimate_n: F64, labels: Labels) -> list[ClipScore]:
    """RMSE per axis of each clip over its kept rows (``estimate_n`` aligned to ``labels``)."""
    out: list[ClipScore] = []
    for name in sorted(set(labels.clip[labels.kept].tolist())):
        rows = (labels.clip == name) & labels.kept
        err = estimate_n[rows] - labels.force_n[rows]
        rmse = np.sqrt(np.mean(err**2, axis=0))
        out.append(
            ClipScore(
                clip=name,
                condition=str(labels.condition[rows][0]),
                rows=int(rows.sum()),
                rmse_n=(float(rmse[0]), float(rmse[1]), float(rmse[2])),
            )
        )
    return out


def condition_scores(clips: Iterable[ClipScore]) -> dict[str, ConditionScore]:
    """Average the clips' RMSE per condition (each clip counts once, whatever its length)."""
    groups: dict[str, list[ClipScore]] = {}
    for c in clips:
        groups.setdefault(c.condition, []).append(c)
    out: dict[str, ConditionScore] = {}
    for cond, members in groups.items():
        axes = np.mean([m.rmse_n for m in members], axis=0)
        out[cond] = ConditionScore(
            condition=cond,
            clips=len(members),
            rmse_n=(float(axes[0]), float(axes[1]), float(axes[2])),
            mean_n=float(np.mean([m.mean_n for m in members])),
        )
    return out


def score_model(label: str, estimate_n: F64, labels: Labels) -> ModelScore:
    """A Table I row from estimates aligned to ``labels``."""
    clips = clip_scores(estimate_n, labels)
    return ModelScore(label=label, clips=tuple(clips), conditions=condition_scores(clips))


# --------------------------------------------------------------------------------------------
# The table


def _fmt(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.3f}"


def table_rows(scores: Sequence[ModelScore]) -> list[list[str]]:
    """Table I as strings: one row per model, ``TABLE_COLUMNS`` order, blanks as ''."""
    return [[s.label, *(_fmt(s.cell(c)) for c in TABLE_COLUMNS)] for s in scores]


def to_markdown(scores: Sequence[ModelScore]) -> str:
    """Table I as a Markdown table (RMSE, N, mean over axes)."""
    header = ["Model", *(COLUMN_TITLES[c] for c in TABLE_COLUMNS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(scores)]
    return "\n".join(lines) + "\n"


def to_csv(scores: Sequence[ModelScore]) -> str:
    """Table I as CSV (header ``model`` then the column keys)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["model", *TABLE_COLUMNS])
    writer.writerows(table_rows(scores))
    return buf.getvalue()


def to_json(scores: Sequence[ModelScore], meta: Mapping[str, Any]) -> dict[str, Any]:
    """Everything behind the table: cells, per-condition per-axis RMSE, every clip's RMSE."""
    return {
        "units": "N",
        "axes": list(FORCE_LABELS),
        "columns": list(TABLE_COLUMNS),
        **dict(meta),
        "models": [
            {
                "label": s.label,
                "table": {c: s.cell(c) for c in TABLE_COLUMNS},
                "conditions": {
                    k: {"clips": v.clips, "rmse_n": list(v.rmse_n), "mean_n": v.mean_n}
                    for k, v in sorted(s.conditions.items())
                },
                "clips": [
                    {
                        "clip": c.clip,
                        "condition": c.condition,
                        "rows": c.rows,
                        "rmse_n": list(c.rmse_n),
                        "mean_n": c.mean_n,
                    }
                    for c in s.clips
                ],
            }
            for s in scores
        ],
    }


def rich_table(scores: Sequence[ModelScore]) -> Table:
    """Table I as a ``rich.table.Table``."""
    from rich.table import Table

    table = Table(title="RMSE (N), mean over fx fy fz, per condition (Table I layout)")
    table.add_column("Model", style="bold")
    for c in TABLE_COLUMNS:
        table.add_column(COLUMN_TITLES[c], justify="right")
    for row in table_rows(scores):
        table.add_row(*row)
    return table


def write_outputs(
    out_dir: Path, scores: Sequence[ModelScore], meta: Mapping[str, Any]
) -> dict[str, Path]:
    """Write table.md, table.csv and scores.json in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {
        "markdown": out_dir / "table.md",
        "csv": out_dir / "table.csv",
        "json": out_dir / "scores.json",
    }
    files["markdown"].write_text(to_markdown(scores), encoding="utf-8")
    files["csv"].write_text(to_csv(scores), encoding="utf-8")
    files["json"].write_text(json.dumps(to_json(scores, meta), indent=2) + "\n", encoding="utf-8")
    return files
