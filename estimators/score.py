"""``acq score``: every estimate of a dataset's test splits scored into the study's Table I.

The rows of the table: each network run (:mod:`estimators.runs`) and physics run
(:mod:`estimators.physics_run`) given, the physics baseline fitted here on the train split
when asked, and the dVRK's own estimate. Their predictions are gathered per test split,
aligned to the scored rows (:mod:`estimators.score_labels`, which also says which trims
apply) and scored per clip, then per condition (:mod:`estimators.score_table`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from estimators import physics as phys
from estimators import physics_run
from estimators.errors import EstimatorError
from estimators.info import load_info
from estimators.physics import ForcePredictions
from estimators.score_labels import Labels, curation_trims, load_test_labels
from estimators.score_table import ModelScore, score_model, write_outputs
from schemas.manifest import Split

if TYPE_CHECKING:
    from estimators.runs import LoadedRun

F64 = npt.NDArray[np.float64]

DVRK_LABEL = "dVRK estimate"
PHYSICS_LABEL = "physics"


@dataclass(frozen=True)
class ScoreReport:
    """What ``acq score`` produced."""

    scores: tuple[ModelScore, ...]
    labels: Labels
    estimates: dict[str, F64]
    """Per model label: estimates aligned to ``labels`` (NaN where unscored)."""
    files: dict[str, Path]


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
        if physics_run.is_physics_run(run_dir):
            model = physics_run.load_run(run_dir)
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
            physics_run.save_run(fitted, out_dir / "physics-run")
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
                k: list(v) for k, v in curation_trims(dataset_root, load_info(dataset_root)).items()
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
