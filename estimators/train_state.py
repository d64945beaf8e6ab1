"""What a training run carries from epoch to epoch, and what ``--resume`` reads back.

After every epoch rank 0 appends the epoch's row to ``RUN/metrics.jsonl`` (fields in
:mod:`estimators.train`) and saves ``checkpoints/last.pt``, and ``checkpoints/best.pt`` when
the epoch has the best validation loss so far. A checkpoint holds the network, optimiser and
gradient-scaler states and the :class:`TrainProgress` fields (layout in
:mod:`estimators.runs`); :func:`restore` loads ``last.pt`` on every rank.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from estimators.runs import RUN_FORMAT, load_checkpoint, save_checkpoint
from estimators.train_setup import TrainingRun


@dataclass
class TrainProgress:
    """Where a run stands between epochs (what a checkpoint resumes)."""

    start_epoch: int = 0
    step: int = 0
    best_loss: float = math.inf
    best_epoch: int = -1
    first_val: float = math.nan
    last_val: float = math.nan
    epochs_run: int = 0


def restore(run: TrainingRun) -> TrainProgress:
    """Load ``last.pt`` into the network, optimiser and scaler (every rank reads it)."""
    ckpt = load_checkpoint(run.paths.last)
    run.raw.load_state_dict(ckpt["model"])
    run.optim.load_state_dict(ckpt["optimizer"])
    if run.use_scaler and ckpt.get("scaler"):
        run.scaler.load_state_dict(ckpt["scaler"])
    return TrainProgress(
        start_epoch=int(ckpt["epoch"]) + 1,
        step=int(ckpt["step"]),
        best_loss=float(ckpt["best_val_loss"]),
        best_epoch=int(ckpt["best_epoch"]),
        first_val=float(ckpt.get("first_val_loss", math.nan)),
    )


def record_epoch(
    run: TrainingRun, epoch: int, state: TrainProgress, row: dict[str, Any], is_best: bool
) -> None:
    """Append ``row`` to ``metrics.jsonl`` and save the checkpoints (rank 0 only)."""
    with run.paths.metrics.open("a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")
    payload: dict[str, Any] = {
        "format": RUN_FORMAT,
        "epoch": epoch,
        "step": state.step,
        "val_loss": row["val_loss"],
        "best_val_loss": state.best_loss,
        "best_epoch": state.best_epoch,
        "first_val_loss": state.first_val,
        "model": run.raw.state_dict(),
        "optimizer": run.optim.state_dict(),
        "scaler": run.scaler.state_dict() if run.use_scaler else None,
        "model_config": run.config.model.model_dump(mode="json"),
        "normalisation": run.norm.to_dict(),
    }
    save_checkpoint(run.paths.last, payload)
    if is_best:
        save_checkpoint(run.paths.best, payload)
