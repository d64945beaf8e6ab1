"""A tiny trained V+S run for the live tests: two optimiser steps on the estimators' tiny
synthetic dataset (ResNet-18 at width 8, 32 px input), a few seconds on one core."""

from __future__ import annotations

from pathlib import Path

import torch

from estimators.models import ModelConfig, ModelKind
from estimators.runs import TrainConfig
from estimators.train import train
from tests.estimators.fixtures_frames import TinySpec, make_tiny_dataset

#: The tiny run's network input side (px); live and curated images are resized to it.
IMAGE_PX = 32


def train_tiny_vs(root: Path) -> Path:
    """``root/run``: a V+S run trained for 2 steps (its weights are what matter, not its fit)."""
    torch.set_num_threads(1)
    dataset = make_tiny_dataset(root / "dataset", TinySpec())
    config = TrainConfig(
        dataset=str(dataset),
        out=str(root / "run"),
        model=ModelConfig(
            kind=ModelKind.VS, backbone="resnet18", backbone_width=8, image_size=IMAGE_PX
        ),
        epochs=1,
        max_steps=2,
        batch_size=16,
        lr=1e-3,
        device="cpu",
        workers=0,
    )
    return train(config, show_progress=False).run_dir


def train_tiny(root: Path, kind: ModelKind, ablate: str | None = None) -> Path:
    """``root/KIND``: a run of ``kind`` trained for one step (RNN over 4-step windows)."""
    torch.set_num_threads(1)
    dataset = root / "dataset"
    if not dataset.exists():
        make_tiny_dataset(dataset, TinySpec())
    config = TrainConfig(
        dataset=str(dataset),
        out=str(root / kind.value),
        model=ModelConfig(
            kind=kind, backbone="resnet18", backbone_width=8, image_size=IMAGE_PX, seq_len=4
        ),
        epochs=1,
        max_steps=1,
        batch_size=4,
        lr=1e-3,
        device="cpu",
        workers=0,
        ablate=ablate,  # type: ignore[arg-type]
    )
    return train(config, show_progress=False).run_dir
