"""Training a force estimator on a dataset's ``train`` split, keeping its best ``val`` epoch.

Set-up (DESIGN.md, "Estimators"): Adam; learning rate 1e-3 for S and V+S, 1e-4 for V and for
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
"""

from __future__ import annotations

import json
import math
import random
import time
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from torch import Tensor, nn
from torch.utils.data import DataLoader, Sampler

from estimators.backbone import load_pretrained
from estimators.data import (
    SHUFFLE_ROW_GROUPS,
    ClipSampler,
    FrameDataset,
    Normalisation,
    RowGroupSampler,
    SequenceDataset,
    collate_samples,
    load_info,
    loader_worker_init,
)
from estimators.errors import ModelConfigError, RunDirError
from estimators.imageinput import prepare_images
from estimators.models import ModelKind, backbone_of, build_model
from estimators.runs import (
    RUN_FORMAT,
    RunPaths,
    TrainConfig,
    load_checkpoint,
    make_dataset,
    new_run_config,
    prepare_run_dir,
    read_run_config,
    save_checkpoint,
    write_run_config,
)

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

#: Fields that must not change when a run is resumed.
_RESUME_FIXED = ("model", "batch_size", "lr", "l1_weight", "weight_decay", "seed", "ablate")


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


def loss_fn(pred: Tensor, target: Tensor, l1_weight: float) -> Tensor:
    """MSE + ``l1_weight`` · mean |error| on z-scored force."""
    err = pred.float() - target.float()
    return (err**2).mean() + l1_weight * err.abs().mean()


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch (CPU and CUDA)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _device(config: TrainConfig) -> torch.device:
    dev = torch.device(config.device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ModelConfigError("--device cuda: no CUDA device is available (torch sees none)")
    if dev.type not in {"cpu", "cuda"}:
        raise ModelConfigError(f"--device {config.device}: expected cpu or cuda")
    return dev


def _autocast_dtype(dev: torch.device) -> torch.dtype:
    if dev.type == "cuda" and torch.cuda.is_bf16_supported():
        return torch.bfloat16
    return torch.float16


def _sampler(ds: FrameDataset | SequenceDataset, shuffle: bool, seed: int) -> Sampler[int]:
    if isinstance(ds, SequenceDataset):
        return ClipSampler(ds.by_clip, shuffle=shuffle, seed=seed)
    # S reads no images, so nothing keeps its shuffle local.
    window = None if not ds.load_images else SHUFFLE_ROW_GROUPS
    return RowGroupSampler(ds.rows, shuffle=shuffle, seed=seed, window=window)


def _loader(
    ds: FrameDataset | SequenceDataset, config: TrainConfig, train: bool, dev: torch.device
) -> tuple[DataLoader[Any], Sampler[int]]:
    sampler = _sampler(ds, train, config.seed)
    loader = DataLoader(
        ds,
        batch_size=config.batch_size,
        sampler=sampler,
        num_workers=config.workers,
        worker_init_fn=loader_worker_init,
        collate_fn=collate_samples,
        pin_memory=dev.type == "cuda",
        drop_last=train and len(ds) > config.batch_size,
        persistent_workers=config.workers > 0,  # keeps each worker's files and clip cache
    )
    return loader, sampler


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


def evaluate(
    model: nn.Module,
    batches: Iterable[dict[str, Any]],
    norm: Normalisation,
    dev: torch.device,
    l1_weight: float,
    amp: bool,
) -> tuple[float, list[float]]:
    """Mean loss (z-scored) and RMSE per axis in N over ``batches``."""
    model.eval()
    total, n = 0.0, 0
    sq = np.zeros(3, np.float64)
    std = torch.as_tensor(norm.force_std, device=dev)
    with torch.inference_mode():
        for batch in batches:
            image = prepare_images(batch["image"], dev)
            state = batch["state"].to(dev, non_blocking=True)
            target = batch["force"].to(dev, non_blocking=True)
            with torch.autocast(dev.type, dtype=_autocast_dtype(dev), enabled=amp):
                pred = model(image, state)
            k = len(target)
            total += float(loss_fn(pred, target, l1_weight)) * k
            sq += (((pred.float() - target) * std) ** 2).sum(dim=0).double().cpu().numpy()
            n += k
    if n == 0:
        raise ModelConfigError("validation split yielded no samples")
    return total / n, np.sqrt(sq / n).tolist()


def _check_resume(old: TrainConfig, new: TrainConfig, run_dir: Path) -> None:
    diff = [f for f in _RESUME_FIXED if getattr(old, f) != getattr(new, f)]
    if old.dataset != new.dataset and Path(old.dataset).resolve() != Path(new.dataset).resolve():
        diff.append("dataset")
    if diff:
        raise RunDirError(f"{run_dir}: --resume with changed option(s) {diff}; use a new --out")


def train(
    config: TrainConfig, *, resume: bool = False, force: bool = False, show_progress: bool = True
) -> TrainResult:
    """Train ``config`` into ``config.out``; see the module docstring."""
    dev = _device(config)
    amp = config.amp and dev.type == "cuda"
    run_dir = Path(config.out)
    root = Path(config.dataset)
    load_info(root)  # fail on a bad dataset before touching the run directory
    if config.pretrained and not config.model.kind.uses_images:
        raise ModelConfigError("--pretrained: model s has no image backbone")
    paths: RunPaths = prepare_run_dir(run_dir, resume=resume, force=force)
    seed_everything(config.seed)

    train_ds = make_dataset(
        config.model, root, config.train_split, ablate=config.ablate, normalisation=None
    )
    norm = train_ds.frames.norm if isinstance(train_ds, SequenceDataset) else train_ds.norm
    val_ds = make_dataset(
        config.model, root, config.val_split, ablate=config.ablate, normalisation=norm
    )

    model = build_model(config.model)
    if config.pretrained:
        bb = backbone_of(model)
        if bb is not None:
            load_pretrained(bb, Path(config.pretrained))
    model.to(dev)
    params = [p for p in model.parameters() if p.requires_grad]
    optim = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
    use_scaler = amp and _autocast_dtype(dev) == torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=use_scaler)

    start_epoch, step = 0, 0
    best_loss, best_epoch, first_val = math.inf, -1, math.nan
    if resume:
        _check_resume(read_run_config(run_dir).train, config, run_dir)
        ckpt = load_checkpoint(paths.last)
        model.load_state_dict(ckpt["model"])
        optim.load_state_dict(ckpt["optimizer"])
        if use_scaler and ckpt.get("scaler"):
            scaler.load_state_dict(ckpt["scaler"])
        start_epoch, step = int(ckpt["epoch"]) + 1, int(ckpt["step"])
        best_loss, best_epoch = float(ckpt["best_val_loss"]), int(ckpt["best_epoch"])
        first_val = float(ckpt.get("first_val_loss", math.nan))
    write_run_config(paths, new_run_config(config, norm))

    train_loader, train_sampler = _loader(train_ds, config, True, dev)
    val_loader, _ = _loader(val_ds, config, False, dev)
    last_val = math.nan
    epochs_run = 0
    with _progress(show_progress) as progress:
        for epoch in range(start_epoch, config.epochs):
            if config.max_steps is not None and step >= config.max_steps:
                break
            epochs_run += 1
            if isinstance(train_sampler, RowGroupSampler | ClipSampler):
                train_sampler.set_epoch(epoch)
            total = len(train_loader)
            if config.max_steps is not None:
                total = min(total, config.max_steps - step)
            task = progress.add_task(f"epoch {epoch + 1}/{config.epochs}", total=total, loss="-")
            model.train()
            t0 = time.perf_counter()
            run_loss, seen = 0.0, 0
            for batch in train_loader:
                image = prepare_images(batch["image"], dev)
                state = batch["state"].to(dev, non_blocking=True)
                target = batch["force"].to(dev, non_blocking=True)
                with torch.autocast(dev.type, dtype=_autocast_dtype(dev), enabled=amp):
                    pred = model(image, state)
                loss = loss_fn(pred, target, config.l1_weight)
                optim.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()  # type: ignore[no-untyped-call]
                scaler.step(optim)
                scaler.update()
                step += 1
                k = len(target)
                run_loss += float(loss.detach()) * k
                seen += k
                progress.update(task, advance=1, loss=f"{run_loss / seen:.4f}")
                if config.max_steps is not None and step >= config.max_steps:
                    break
            train_time = time.perf_counter() - t0
            val_loss, rmse = evaluate(model, val_loader, norm, dev, config.l1_weight, amp)
            if math.isnan(first_val):
                first_val = val_loss
            last_val = val_loss
            is_best = val_loss < best_loss
            if is_best:
                best_loss, best_epoch = val_loss, epoch
            progress.update(task, loss=f"{run_loss / max(seen, 1):.4f} val {val_loss:.4f}")
            row = {
                "epoch": epoch,
                "step": step,
                "train_loss": run_loss / max(seen, 1),
                "val_loss": val_loss,
                "val_rmse_n": rmse,
                "val_rmse_mean_n": float(np.mean(rmse)),
                "lr": optim.param_groups[0]["lr"],
                "epoch_time_s": train_time,
                "train_samples_per_s": seen / train_time if train_time > 0 else 0.0,
                "best": is_best,
                "time_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            }
            with paths.metrics.open("a", encoding="utf-8") as f:
                f.write(json.dumps(row) + "\n")
            payload: dict[str, Any] = {
                "format": RUN_FORMAT,
                "epoch": epoch,
                "step": step,
                "val_loss": val_loss,
                "best_val_loss": best_loss,
                "best_epoch": best_epoch,
                "first_val_loss": first_val,
                "model": model.state_dict(),
                "optimizer": optim.state_dict(),
                "scaler": scaler.state_dict() if use_scaler else None,
                "model_config": config.model.model_dump(mode="json"),
                "normalisation": norm.to_dict(),
            }
            save_checkpoint(paths.last, payload)
            if is_best:
                save_checkpoint(paths.best, payload)
    return TrainResult(
        run_dir=run_dir,
        epochs_run=epochs_run,
        steps=step,
        best_epoch=best_epoch,
        best_val_loss=best_loss,
        last_val_loss=last_val,
        first_val_loss=first_val,
    )
