"""Setting up a training run: device, data, network, optimiser and run directory.

:func:`set_up_run` gathers them in a :class:`TrainingRun`, in an order that fails early: the
dataset's ``info.json`` is read before the run directory is touched, and rank 0 prepares the
run directory (and checks a ``--resume`` against the run's ``config.json``) before the network
is built. Every rank seeds Python, NumPy and torch with the run's seed before the datasets and
the network are built, so every replica starts from the same weights. Under ``torchrun`` the
network's BatchNorm layers become ``SyncBatchNorm`` on CUDA and
:class:`estimators.syncbn.GroupBatchNorm` on CPU, the training replica is wrapped in
``DistributedDataParallel``, and both loaders' samplers are sharded by rank (see
:mod:`estimators.train`).
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from estimators import distributed, syncbn
from estimators.backbone import load_pretrained
from estimators.data import (
    SHUFFLE_ROW_GROUPS,
    FrameDataset,
    Normalisation,
    SequenceDataset,
    collate_samples,
    loader_worker_init,
)
from estimators.errors import ModelConfigError, RunDirError
from estimators.info import load_info
from estimators.models import backbone_of, build_model
from estimators.runs import (
    RunPaths,
    TrainConfig,
    make_dataset,
    new_run_config,
    prepare_run_dir,
    read_run_config,
    write_run_config,
)
from estimators.samplers import ClipSampler, RowGroupSampler

#: Fields that must not change when a run is resumed.
_RESUME_FIXED = ("model", "lr", "l1_weight", "weight_decay", "seed", "ablate")


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch (CPU and CUDA)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def resolve_device(config: TrainConfig, ctx: distributed.DistContext) -> torch.device:
    """``--device`` checked against what torch sees; under torchrun, this rank's GPU."""
    dev = torch.device(config.device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ModelConfigError("--device cuda: no CUDA device is available (torch sees none)")
    if dev.type not in {"cpu", "cuda"}:
        raise ModelConfigError(f"--device {config.device}: expected cpu or cuda")
    if dev.type == "cuda" and ctx.distributed:
        return torch.device("cuda", ctx.local_rank)  # one GPU per process
    return dev


def autocast_dtype(dev: torch.device) -> torch.dtype:
    """Mixed precision's dtype: bfloat16 where the GPU has it (no gradient scaler needed)."""
    if dev.type == "cuda" and torch.cuda.is_bf16_supported():
        return torch.bfloat16
    return torch.float16


def _sampler(
    ds: FrameDataset | SequenceDataset,
    shuffle: bool,
    seed: int,
    ctx: distributed.DistContext | None = None,
) -> RowGroupSampler | ClipSampler:
    sampler: RowGroupSampler | ClipSampler
    if isinstance(ds, SequenceDataset):
        sampler = ClipSampler(ds.by_clip, shuffle=shuffle, seed=seed)
    else:
        # S reads no images, so nothing keeps its shuffle local.
        window = None if not ds.load_images else SHUFFLE_ROW_GROUPS
        sampler = RowGroupSampler(ds.rows, shuffle=shuffle, seed=seed, window=window)
    if ctx is not None and ctx.distributed:
        sampler.shard(ctx.rank, ctx.world_size, even=shuffle)
    return sampler


def make_loader(
    ds: FrameDataset | SequenceDataset,
    config: TrainConfig,
    train: bool,
    dev: torch.device,
    ctx: distributed.DistContext | None = None,
) -> tuple[DataLoader[Any], RowGroupSampler | ClipSampler]:
    """The loader and its sampler: shuffled and ``drop_last`` for training, in order for
    validation; sharded by rank under torchrun."""
    sampler = _sampler(ds, train, config.seed, ctx)
    loader = DataLoader(
        ds,
        batch_size=config.batch_size,
        sampler=sampler,
        num_workers=config.workers,
        worker_init_fn=loader_worker_init,
        collate_fn=collate_samples,
        pin_memory=dev.type == "cuda",
        drop_last=train and len(sampler) > config.batch_size,
        persistent_workers=config.workers > 0,  # keeps each worker's files and clip cache
    )
    return loader, sampler


def _check_resume(old: TrainConfig, new: TrainConfig, run_dir: Path) -> None:
    diff = [f for f in _RESUME_FIXED if getattr(old, f) != getattr(new, f)]
    if old.batch_size * old.world_size != new.batch_size * new.world_size:
        diff.append("batch_size × processes")
    if old.dataset != new.dataset and Path(old.dataset).resolve() != Path(new.dataset).resolve():
        diff.append("dataset")
    if diff:
        raise RunDirError(f"{run_dir}: --resume with changed option(s) {diff}; use a new --out")


@dataclass
class TrainingRun:
    """Everything one training run holds while its epochs go by."""

    config: TrainConfig
    ctx: distributed.DistContext
    dev: torch.device
    amp: bool
    paths: RunPaths
    norm: Normalisation
    raw: nn.Module
    """The network itself (what checkpoints hold and validation runs)."""
    model: nn.Module
    """What the training step calls: ``raw`` or its DistributedDataParallel wrapper."""
    optim: torch.optim.Optimizer
    scaler: torch.amp.GradScaler
    use_scaler: bool
    train_loader: DataLoader[Any]
    train_sampler: RowGroupSampler | ClipSampler
    val_loader: DataLoader[Any]


def _datasets(
    config: TrainConfig,
) -> tuple[FrameDataset | SequenceDataset, FrameDataset | SequenceDataset, Normalisation]:
    """The train and validation datasets; validation is z-scored with train's statistics."""
    root = Path(config.dataset)
    train_ds = make_dataset(
        config.model, root, config.train_split, ablate=config.ablate, normalisation=None
    )
    norm = train_ds.frames.norm if isinstance(train_ds, SequenceDataset) else train_ds.norm
    val_ds = make_dataset(
        config.model, root, config.val_split, ablate=config.ablate, normalisation=norm
    )
    return train_ds, val_ds, norm


def _network(config: TrainConfig, ctx: distributed.DistContext, dev: torch.device) -> nn.Module:
    model = build_model(config.model)
    if config.pretrained:
        bb = backbone_of(model)
        if bb is not None:
            load_pretrained(bb, Path(config.pretrained))
    # BatchNorm statistics over the global batch, with BatchNorm's parameter and buffer names
    # (checkpoints load into the plain network). torch's SyncBatchNorm is CUDA-only.
    if ctx.distributed and dev.type == "cuda":
        model = nn.SyncBatchNorm.convert_sync_batchnorm(model)  # type: ignore[no-untyped-call]
    elif ctx.distributed:
        model = syncbn.convert(model)
    return model.to(dev)


def _prepare_dir(config: TrainConfig, norm: Normalisation, resume: bool, force: bool) -> None:
    """Rank 0's part of the set-up: the run directory, the resume check, ``config.json``."""
    run_dir = Path(config.out)
    paths = prepare_run_dir(run_dir, resume=resume, force=force)
    if resume:
        _check_resume(read_run_config(run_dir).train, config, run_dir)
    write_run_config(paths, new_run_config(config, norm))


def set_up_run(
    config: TrainConfig, ctx: distributed.DistContext, resume: bool, force: bool
) -> TrainingRun:
    """Everything ``config`` trains with, in the order the module docstring gives."""
    dev = resolve_device(config, ctx)
    amp = config.amp and dev.type == "cuda"
    load_info(Path(config.dataset))  # fail on a bad dataset before touching the run directory
    if config.pretrained and not config.model.kind.uses_images:
        raise ModelConfigError("--pretrained: model s has no image backbone")
    seed_everything(config.seed)  # the same initial weights on every rank
    train_ds, val_ds, norm = _datasets(config)
    distributed.main_first(ctx, lambda: _prepare_dir(config, norm, resume, force))
    raw = _network(config, ctx, dev)
    params = [p for p in raw.parameters() if p.requires_grad]
    use_scaler = amp and autocast_dtype(dev) == torch.float16
    model: nn.Module = raw
    if ctx.distributed:
        ids = [dev.index] if dev.type == "cuda" else None
        model = DistributedDataParallel(raw, device_ids=ids)
    train_loader, train_sampler = make_loader(train_ds, config, True, dev, ctx)
    val_loader, _ = make_loader(val_ds, config, False, dev, ctx)
    return TrainingRun(
        config=config,
        ctx=ctx,
        dev=dev,
        amp=amp,
        paths=RunPaths(Path(config.out)),
        norm=norm,
        raw=raw,
        model=model,
        optim=torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay),
        scaler=torch.amp.GradScaler("cuda", enabled=use_scaler),
        use_scaler=use_scaler,
        train_loader=train_loader,
        train_sampler=train_sampler,
        val_loader=val_loader,
    )
