"""Training a force estimator on a dataset's ``train`` split, keeping its best ``val`` epoch.

Set-up, as in the study: Adam; learning rate 1e-3 for S and V+S, 1e-4 for V and for
the RNN (its ResNet is fine-tuned like V's); loss = MSE + ``l1_weight`` (1e-3) · mean absolute
error, both of the prediction error on the z-scored force. The L1 term is on the error, not on
the weights: a weight penalty's size grows with the parameter count (1e-3·Σ|w| of ResNet-50
is in the hundreds and would swamp the MSE), while on the error it is a mild robust term whose
scale does not depend on the network.

The study does not print its batch size or epochs; the defaults (:data:`DEFAULTS`) are usual
values for these networks: S 256 × 50 epochs (small and fast), V and V+S 32 × 30, the RNN 8
sequences × 20 (each sequence is 60 images).

Each epoch appends a row to ``metrics.jsonl``: ``epoch``, ``step``, ``train_loss``,
``val_loss``, ``val_rmse_n`` (per axis, N), ``val_rmse_mean_n``, ``lr``, ``epoch_time_s``,
``train_samples_per_s``, ``best``, ``time_utc``. ``--max-steps`` stops inside an epoch; that
partial epoch is still validated and recorded. On CUDA with ``amp`` the forward pass runs under
``torch.autocast`` (bfloat16 where supported, else float16 with a gradient scaler).

Under ``torchrun`` (:mod:`estimators.distributed`) every process trains a
``DistributedDataParallel`` replica on its shard of each epoch's shuffle; ``batch_size`` is
per process, so the global batch (recorded as ``global_batch`` in each metrics row) is
``batch_size × world_size`` and gradients are averaged over it. BatchNorm layers become
``SyncBatchNorm`` on CUDA and :class:`estimators.syncbn.GroupBatchNorm` on CPU (torch's is
CUDA-only), so each step is the one a single process takes with the global batch, up to
float rounding. Validation is split the same way: each rank scores a disjoint
shard and the sums are added up, so every rank gets the whole split's loss in 1/N of the
time. Only rank 0 writes the run directory.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from torch import Tensor, nn

from estimators import distributed
from estimators.data import Normalisation
from estimators.errors import ModelConfigError
from estimators.imageinput import prepare_images
from estimators.models import ModelKind
from estimators.runs import TrainConfig
from estimators.train_setup import TrainingRun, autocast_dtype, set_up_run
from estimators.train_state import TrainProgress, record_epoch, restore

#: Study learning rates per model.
DEFAULT_LR: dict[ModelKind, float] = {
    ModelKind.S: 1e-3,
    ModelKind.VS: 1e-3,
    ModelKind.V: 1e-4,
    ModelKind.RNN: 1e-4,
}

#: (batch size, epochs) per model; see the module docstring.
DEFAULTS: dict[ModelKind, tuple[int, int]] = {
    ModelKind.S: (256, 50),
    ModelKind.V: (32, 30),
    ModelKind.VS: (32, 30),
    ModelKind.RNN: (8, 20),
}

_log = logging.getLogger(__name__)
#: Within an epoch, at most one progress log line per this many seconds.
LOG_EVERY_S = 10.0


@dataclass(frozen=True)
class TrainResult:
    """What a finished ``train`` call reports."""

    run_dir: Path
    epochs_run: int
    steps: int
    best_epoch: int
    best_val_loss: float
    last_val_loss: float
    first_val_loss: float
    world_size: int = 1
    """Training processes."""
    global_batch: int = 0
    """Samples per optimiser step over all processes (``batch_size × world_size``)."""


def loss_fn(pred: Tensor, target: Tensor, l1_weight: float) -> Tensor:
    """MSE + ``l1_weight`` · mean |error| on z-scored force."""
    err = pred.float() - target.float()
    return (err**2).mean() + l1_weight * err.abs().mean()


def _forward(
    model: nn.Module, batch: dict[str, Any], dev: torch.device, amp: bool
) -> tuple[Tensor, Tensor]:
    """``model``'s z-scored force for ``batch`` (under autocast with ``amp``) and the target."""
    image = prepare_images(batch["image"], dev)
    state = batch["state"].to(dev, non_blocking=True)
    target = batch["force"].to(dev, non_blocking=True)
    with torch.autocast(dev.type, dtype=autocast_dtype(dev), enabled=amp):
        pred = model(image, state)
    return pred, target


def _progress(enabled: bool) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=not enabled,
        transient=False,
    )


def _eval_sums(
    model: nn.Module,
    batches: Iterable[dict[str, Any]],
    norm: Normalisation,
    dev: torch.device,
    l1_weight: float,
    amp: bool,
) -> NDArray[np.float64]:
    """``[Σ loss·k, Σ squared error in N² per axis (3), samples]`` over ``batches``."""
    model.eval()
    sums = np.zeros(5, np.float64)
    std = torch.as_tensor(norm.force_std, device=dev)
    with torch.inference_mode():
        for batch in batches:
            pred, target = _forward(model, batch, dev, amp)
            k = len(target)
            sums[0] += float(loss_fn(pred, target, l1_weight)) * k
            sums[1:4] += (((pred.float() - target) * std) ** 2).sum(dim=0).double().cpu().numpy()
            sums[4] += k
    return sums


def _mean_of_sums(sums: NDArray[np.float64]) -> tuple[float, list[float]]:
    n = sums[4]
    if n == 0:
        raise ModelConfigError("validation split yielded no samples")
    return float(sums[0] / n), np.sqrt(sums[1:4] / n).tolist()


def _train_epoch(
    run: TrainingRun, epoch: int, state: TrainProgress, progress: Progress
) -> tuple[float, int, float, TaskID]:
    """One epoch's steps; returns the mean training loss over all ranks, the samples all
    ranks trained on, the seconds it took and the progress task."""
    cfg = run.config
    run.train_sampler.set_epoch(epoch)
    total = len(run.train_loader)
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps - state.step)
    task = progress.add_task(f"epoch {epoch + 1}/{cfg.epochs}", total=total, loss="-")
    run.model.train()
    t0 = last_log = time.perf_counter()
    run_loss, seen = 0.0, 0
    for done, batch in enumerate(run.train_loader, start=1):
        pred, target = _forward(run.model, batch, run.dev, run.amp)
        loss = loss_fn(pred, target, cfg.l1_weight)
        run.optim.zero_grad(set_to_none=True)
        run.scaler.scale(loss).backward()  # type: ignore[no-untyped-call]
        run.scaler.step(run.optim)
        run.scaler.update()
        state.step += 1
        k = len(target)
        run_loss += float(loss.detach()) * k
        seen += k
        progress.update(task, advance=1, loss=f"{run_loss / seen:.4f}")
        if run.ctx.is_main and time.perf_counter() - last_log >= LOG_EVERY_S:
            last_log = time.perf_counter()
            _log.info(
                "epoch %d/%d: batch %d/%d, loss %.4f, %.1f samples/s",
                epoch + 1,
                cfg.epochs,
                done,
                total,
                run_loss / seen,
                seen / (last_log - t0),
                extra={"fields": {"event": "batch", "epoch": epoch + 1, "step": state.step}},
            )
        if cfg.max_steps is not None and state.step >= cfg.max_steps:
            break
    train_time = time.perf_counter() - t0
    loss_sum, seen_all = distributed.all_sum([run_loss, seen], run.ctx)
    return float(loss_sum / max(seen_all, 1)), int(seen_all), train_time, task


def _validate(run: TrainingRun) -> tuple[float, list[float]]:
    """Validation loss and RMSE per axis (N) over the whole split: each rank scores its shard
    with the bare network (no collective inside, so shards of unequal length are fine)."""
    cfg = run.config
    sums = _eval_sums(run.raw, run.val_loader, run.norm, run.dev, cfg.l1_weight, run.amp)
    return _mean_of_sums(distributed.all_sum(sums, run.ctx))


def _epoch(run: TrainingRun, epoch: int, state: TrainProgress, progress: Progress) -> None:
    """Train, validate and record one epoch."""
    train_loss, seen, train_time, task = _train_epoch(run, epoch, state, progress)
    val_loss, rmse = _validate(run)
    if math.isnan(state.first_val):
        state.first_val = val_loss
    state.last_val = val_loss
    is_best = val_loss < state.best_loss
    if is_best:
        state.best_loss, state.best_epoch = val_loss, epoch
    progress.update(task, loss=f"{train_loss:.4f} val {val_loss:.4f}")
    row = {
        "epoch": epoch,
        "step": state.step,
        "train_loss": train_loss,
        "val_loss": val_loss,
        "val_rmse_n": rmse,
        "val_rmse_mean_n": float(np.mean(rmse)),
        "lr": run.optim.param_groups[0]["lr"],
        "epoch_time_s": train_time,
        "train_samples_per_s": seen / train_time if train_time > 0 else 0.0,
        "global_batch": run.config.batch_size * run.ctx.world_size,
        "best": is_best,
        "time_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if run.ctx.is_main:
        record_epoch(run, epoch, state, row, is_best)
        _log.info(
            "epoch %d/%d: train loss %.4f, val loss %.4f%s, val RMSE %.3f N, %.1f samples/s, "
            "%.1f s",
            epoch + 1,
            run.config.epochs,
            train_loss,
            val_loss,
            " (best)" if is_best else "",
            row["val_rmse_mean_n"],
            row["train_samples_per_s"],
            train_time,
            extra={"fields": {"event": "epoch", **row}},
        )


def train(
    config: TrainConfig, *, resume: bool = False, force: bool = False, show_progress: bool = True
) -> TrainResult:
    """Train ``config`` into ``config.out``; see the module docstring.

    Under ``torchrun`` (``WORLD_SIZE`` > 1 in the environment) this joins the process group,
    or uses the one already started, and every rank returns the same result."""
    ctx = distributed.from_env(torch.device(config.device).type)
    try:
        return _train(config, ctx, resume=resume, force=force, show_progress=show_progress)
    finally:
        distributed.close(ctx)


def _train(
    config: TrainConfig,
    ctx: distributed.DistContext,
    *,
    resume: bool,
    force: bool,
    show_progress: bool,
) -> TrainResult:
    config = config.model_copy(update={"world_size": ctx.world_size})
    run = set_up_run(config, ctx, resume, force)
    state = restore(run) if resume else TrainProgress()
    global_batch = config.batch_size * ctx.world_size
    show = show_progress and ctx.is_main
    if show and ctx.distributed:
        Console(stderr=True).print(
            f"{ctx.world_size} processes × batch {config.batch_size} = global batch {global_batch}"
        )
    if ctx.is_main:
        _log.info(
            "training %s on %s: %d train / %d val samples, epochs %d to %d, batch %d "
            "(global %d), %s",
            config.model.kind.value,
            config.dataset,
            len(run.train_loader.dataset),  # type: ignore[arg-type]
            len(run.val_loader.dataset),  # type: ignore[arg-type]
            state.start_epoch + 1,
            config.epochs,
            config.batch_size,
            global_batch,
            run.dev,
        )
    with _progress(show) as progress:
        for epoch in range(state.start_epoch, config.epochs):
            if config.max_steps is not None and state.step >= config.max_steps:
                break
            state.epochs_run += 1
            _epoch(run, epoch, state, progress)
    return TrainResult(
        run_dir=Path(config.out),
        epochs_run=state.epochs_run,
        steps=state.step,
        best_epoch=state.best_epoch,
        best_val_loss=state.best_loss,
        last_val_loss=state.last_val,
        first_val_loss=state.first_val,
        world_size=ctx.world_size,
        global_batch=global_batch,
    )
