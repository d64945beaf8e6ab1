"""Scoring force estimates in the layout of the study's Table I.

RMSE (N) per force axis, and its mean over the three axes, is computed **per clip** on the
clip's trimmed rows, then averaged over the clips of each condition, as the study does. The
Table I cell of a model and condition is that per-condition mean over axes; its ``Mean``
column averages the ten configurations (L3 … Z3) that have clips, never the two unseen
conditions; a condition without clips is blank.

Trims (frames dropped at the head and tail of every clip of a split): ``acq curate`` applies
the manifest's trims when it writes the shards and records them in ``info.json``'s ``trims``
(the ``manifest.json`` beside it says the same). A split listed there is therefore scored as
it is; a test split listed in neither (a dataset curated without trims, or by another tool)
gets the study's trim here, by position in each clip's frame order: the first 80 and the last
10 frames.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from estimators import physics as phys
from estimators.errors import EstimatorError
from estimators.physics import ForcePredictions, read_split
from schemas.conditions import Condition, Configuration
from schemas.dataset import INFO_FILE, MANIFEST_FILE, DatasetInfo, load_dataset_info
from schemas.errors import SchemaError
from schemas.features import FORCE_LABELS
from schemas.manifest import Split, load_manifest

if TYPE_CHECKING:
    from rich.table import Table

    from estimators.runs import LoadedRun

F64 = npt.NDArray[np.float64]

#: The study's trim of test clips: first 80 and last 10 frames.
DEFAULT_TEST_TRIM: tuple[int, int] = (80, 10)
TEST_SPLITS: tuple[str, ...] = (Split.TEST_SEEN.value, Split.TEST_UNSEEN.value)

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
DVRK_LABEL = "dVRK estimate"
PHYSICS_LABEL = "physics"


@dataclass(frozen=True)
class Labels:
    """Sensor force (N) of the scored rows, sorted by clip then frame, with the trim applied."""

    clip: npt.NDArray[np.str_]
    condition: npt.NDArray[np.str_]
    frame_index: npt.NDArray[np.int64]
    timestamp_s: F64
    force_n: F64
    kept: npt.NDArray[np.bool_]
    """Rows inside the trim (the ones scored)."""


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
# Trims and labels


def curation_trims(dataset_root: Path, info: DatasetInfo | None) -> dict[str, tuple[int, int]]:
    """(head, tail) frames already dropped per split at curation: info.json, else manifest.json."""
    if info is not None and info.trims:
        return {str(k): (int(v[0]), int(v[1])) for k, v in info.trims.items()}
    manifest_path = dataset_root / MANIFEST_FILE
    if manifest_path.is_file():
        try:
            manifest = load_manifest(manifest_path)
        except SchemaError as exc:
            raise EstimatorError(str(exc)) from exc
        return {str(k): (t.head_frames, t.tail_frames) for k, t in manifest.trims.items()}
    return {}


def split_trims(dataset_root: Path, info: DatasetInfo | None) -> dict[str, tuple[int, int]]:
    """(head, tail) frames that scoring still drops per test split.

    None for a split curation already trimmed; the study's 80/10 for a test split it did not.
    """
    applied = curation_trims(dataset_root, info)
    return {s: (0, 0) if s in applied else DEFAULT_TEST_TRIM for s in TEST_SPLITS}


def trim_mask(clip: npt.NDArray[np.str_], head: int, tail: int) -> npt.NDArray[np.bool_]:
    """Rows kept after dropping ``head`` and ``tail`` rows of each clip (rows sorted by clip)."""
    kept = np.zeros(len(clip), dtype=bool)
    if len(clip) == 0:
        return kept
    starts = np.flatnonzero(np.r_[True, clip[1:] != clip[:-1]])
    ends = np.r_[starts[1:], len(clip)]
    for s, e in zip(starts, ends, strict=True):
        lo, hi = s + head, e - tail
        if hi > lo:
            kept[lo:hi] = True
    return kept


def load_labels(dataset_root: Path, split: str, trim: tuple[int, int]) -> Labels:
    """A split's sensor force per row, sorted by clip and frame, with ``trim`` marked."""
    table = read_split(
        dataset_root, split, ("clip", "condition", "frame_index", "timestamp", "force")
    )
    clip = np.asarray(table.column("clip").to_pylist(), dtype=np.str_)
    frame = np.asarray(table.column("frame_index").to_numpy(), dtype=np.int64)
    order = np.lexsort((frame, clip))
    force = np.asarray(
        table.column("force").combine_chunks().flatten().to_numpy(zero_copy_only=False),
        dtype=np.float64,
    ).reshape(-1, 3)
    clip = clip[order]
    return Labels(
        clip=clip,
        condition=np.asarray(table.column("condition").to_pylist(), dtype=np.str_)[order],
        frame_index=frame[order],
        timestamp_s=np.asarray(table.column("timestamp").to_numpy(), dtype=np.float64)[order],
        force_n=force[order],
        kept=trim_mask(clip, *trim),
    )


def concat_labels(parts: Sequence[Labels]) -> Labels:
    """Labels of several splits together (their clips are disjoint)."""
    return Labels(
        clip=np.concatenate([p.clip for p in parts]),
        condition=np.concatenate([p.condition for p in parts]),
        frame_index=np.concatenate([p.frame_index for p in parts]),
        timestamp_s=np.concatenate([p.timestamp_s for p in parts]),
        force_n=np.concatenate([p.force_n for p in parts]),
        kept=np.concatenate([p.kept for p in parts]),
    )


def align(pred: ForcePredictions, labels: Labels, source: str) -> F64:
    """The predictions reordered to the labels' rows (n, 3); every label row needs one."""
    index = {
        (str(c), int(f)): i
        for i, (c, f) in enumerate(zip(pred.clip, pred.frame_index, strict=True))
    }
    force = np.asarray(pred.force_n, dtype=np.float64)
    if force.ndim != 2 or force.shape[1] != 3:
        raise EstimatorError(f"{source}: predictions must be (n, 3), got {force.shape}")
    out = np.full((len(labels.clip), 3), np.nan)
    missing = 0
    for i, (c, f) in enumerate(zip(labels.clip, labels.frame_index, strict=True)):
        j = index.get((str(c), int(f)))
        if j is None:
            missing += 1
        else:
            out[i] = force[j]
    kept_missing = int(np.isnan(out[labels.kept, 0]).sum())
    if kept_missing:
        raise EstimatorError(
            f"{source}: {kept_missing} scored rows have no prediction (of {missing} missing)"
        )
    return out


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


# --------------------------------------------------------------------------------------------
# Whole datasets


@dataclass(frozen=True)
class ScoreReport:
    """What ``acq score`` produced."""

    scores: tuple[ModelScore, ...]
    labels: Labels
    estimates: dict[str, F64]
    """Per model label: estimates aligned to ``labels`` (NaN where unscored)."""
    files: dict[str, Path]


def _info(dataset_root: Path) -> DatasetInfo:
    try:
        return load_dataset_info(dataset_root / INFO_FILE)
    except SchemaError as exc:
        raise EstimatorError(str(exc)) from exc


def load_test_labels(
    dataset_root: Path, splits: Sequence[str] = TEST_SPLITS
) -> tuple[Labels, dict[str, tuple[int, int]]]:
    """Labels of the scored splits present in the dataset, and the trims used."""
    info = _info(dataset_root)
    trims = split_trims(dataset_root, info)
    present = [
        s for s in splits if s in {k.value for k in info.splits} and info.shards_of(Split(s))
    ]
    if not present:
        raise EstimatorError(f"{dataset_root}: none of the splits {list(splits)} has rows")
    parts = [load_labels(dataset_root, s, trims.get(s, (0, 0))) for s in present]
    return concat_labels(parts), {s: trims.get(s, (0, 0)) for s in present}


def unique_labels(labels: Sequence[str]) -> list[str]:
    """Disambiguate repeated row labels with a suffix (#2, #3 …)."""
    seen: dict[str, int] = {}
    out: list[str] = []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f"{label} #{seen[label]}")
    return out


def predictions_for_splits(
    predict_split: Callable[[str], ForcePredictions], splits: Sequence[str]
) -> ForcePredictions:
    """Concatenate ``predict_split(split)`` over ``splits``."""
    parts = [predict_split(s) for s in splits]
    return ForcePredictions(
        force_n=np.concatenate([np.asarray(p.force_n, dtype=np.float64) for p in parts]),
        clip=np.concatenate([np.asarray(p.clip, dtype=np.str_) for p in parts]),
        frame_index=np.concatenate([np.asarray(p.frame_index, dtype=np.int64) for p in parts]),
        condition=np.concatenate([np.asarray(p.condition, dtype=np.str_) for p in parts]),
    )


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


def score_dataset(
    dataset_root: Path,
    run_dirs: Sequence[Path],
    out_dir: Path | None,
    physics: bool = False,
    batch_size: int = 64,
    plots: bool = True,
    device: str | None = None,
) -> ScoreReport:
    """Score runs (networks or physics runs) and the dVRK's estimate on the test splits.

    ``physics=True`` fits the physics baseline on the train split (and saves it as a run in
    ``out_dir/physics-run`` when ``out_dir`` is given). Writes the table files and the plots
    into ``out_dir``.
    """
    labels, trims = load_test_labels(dataset_root)
    splits = list(trims)
    named: list[tuple[str, F64]] = []
    for run_dir in run_dirs:
        if phys.is_physics_run(run_dir):
            model = phys.load_run(run_dir)
            pred = predictions_for_splits(partial(phys.predict, model, dataset_root), splits)
            named.append((PHYSICS_LABEL, align(pred, labels, str(run_dir))))
            continue
        from estimators import runs

        run = runs.load_run(run_dir, device=device)
        pred = predictions_for_splits(partial(_run_predict, run, dataset_root, batch_size), splits)
        named.append((run_label(run), align(pred, labels, str(run_dir))))
    settings = phys.PhysicsSettings()
    train = _train_rows(dataset_root, settings)
    fitted: phys.PhysicsModel | None = None
    if train is not None:
        try:
            fitted = phys.fit(train, settings)
        except EstimatorError:
            if physics:
                raise
    if physics:
        if fitted is None:
            raise EstimatorError(f"{dataset_root}: --physics needs a train split to fit on")
        fitted.fit_info["dataset"] = str(dataset_root)
        if out_dir is not None:
            phys.save_run(fitted, out_dir / "physics-run")
        pred = predictions_for_splits(partial(phys.predict, fitted, dataset_root), splits)
        named.append((PHYSICS_LABEL, align(pred, labels, "physics baseline")))
    frame, frame_source = _dvrk_frame(fitted, train)
    dvrk = predictions_for_splits(partial(_dvrk_split, dataset_root, frame, settings), splits)
    named.append((DVRK_LABEL, align(dvrk, labels, "dVRK estimate")))
    names = unique_labels([n for n, _ in named])
    scores = [score_model(n, est, labels) for n, (_, est) in zip(names, named, strict=True)]
    estimates = {n: est for n, (_, est) in zip(names, named, strict=True)}
    files: dict[str, Path] = {}
    if out_dir is not None:
        meta = {
            "dataset": str(dataset_root),
            "runs": [str(r) for r in run_dirs],
            "trims_applied_by_score": {k: list(v) for k, v in trims.items()},
            "trims_applied_at_curation": {
                k: list(v) for k, v in curation_trims(dataset_root, _info(dataset_root)).items()
            },
            "dvrk_frame_matrix": frame.tolist(),
            "dvrk_frame_source": frame_source,
        }
        files = write_outputs(out_dir, scores, meta)
        if plots:
            from estimators import plots as plotting

            files["bars"] = plotting.rmse_bars(scores, out_dir / "rmse_bars.png")
            files["trajectory"] = plotting.trajectory(labels, estimates, out_dir / "trajectory.png")
    return ScoreReport(scores=tuple(scores), labels=labels, estimates=estimates, files=files)


def _train_rows(dataset_root: Path, settings: phys.PhysicsSettings) -> phys.ArmRows | None:
    table = phys.read_split(dataset_root, Split.TRAIN.value, phys.PHYSICS_COLUMNS)
    if len(table) == 0:
        return None
    return phys.arm_rows(table, settings)


def _dvrk_frame(fitted: phys.PhysicsModel | None, train: phys.ArmRows | None) -> tuple[F64, str]:
    """The base→sensor map for the dVRK's estimate, and where it came from.

    The map is a property of the rig, so it is taken from the physics baseline fitted on the
    train split (its estimate carries no pose-dependent gravity bias to absorb); fitting it
    to the dVRK's own estimate (when the dynamics cannot be identified) would rotate away part
    of that estimate's bias. Without a train split the estimate stays in the PSM base frame.
    """
    if fitted is not None:
        return fitted.frame, "physics baseline fit on train"
    if train is not None:
        return phys.fit_dvrk_frame_map(train), "dVRK estimate fit on train"
    return np.eye(3), "none (PSM base frame)"


def _run_predict(
    run: LoadedRun, dataset_root: Path, batch_size: int, split: str
) -> ForcePredictions:
    from estimators import runs

    p = runs.predict(run, dataset_root, split, batch_size)
    return ForcePredictions(
        force_n=np.asarray(p.force_n, dtype=np.float64),
        clip=p.clip,
        frame_index=p.frame_index,
        condition=p.condition,
    )


def _dvrk_split(
    dataset_root: Path, frame: F64, settings: phys.PhysicsSettings, split: str
) -> ForcePredictions:
    rows = phys.load_rows(dataset_root, split, settings)
    return phys.predictions(rows, phys.dvrk_estimate(rows, frame))


_KIND_LABELS = {"s": "S", "v": "V", "vs": "V+S", "rnn": "RNN"}
_ABLATION_LABELS = {"kinematic": "no kinematics", "force": "no force"}


def run_label(run: LoadedRun) -> str:
    """A network run's Table I row name: its model (``V+S``), and its ablation if any."""
    kind = run.kind.value
    label = _KIND_LABELS.get(kind, kind)
    ablate = run.config.train.ablate
    if ablate is not None:
        label += f" ({_ABLATION_LABELS.get(ablate.value, ablate.value)})"
    return label
