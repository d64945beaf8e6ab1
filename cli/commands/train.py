"""``acq train``: train one force estimator (S, V, V+S or RNN) on a curated dataset."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from cli import logs
from cli.errors import domain_errors, fail

_MODELS = ("s", "v", "vs", "rnn")
_BACKBONES = ("resnet18", "resnet50")
_ABLATIONS = ("kinematic", "force")


def train(
    ctx: typer.Context,
    dataset: Annotated[Path, typer.Option("--dataset", "-d", help="Dataset dir (acq curate).")],
    model: Annotated[str, typer.Option("--model", "-m", help="s, v, vs or rnn.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory to create.")],
    epochs: Annotated[
        int | None, typer.Option(help="Epochs (default per model: S 50, V/V+S 30, RNN 20).")
    ] = None,
    max_steps: Annotated[
        int | None, typer.Option(help="Stop after this many optimiser steps in all.")
    ] = None,
    batch_size: Annotated[
        int | None, typer.Option(help="Batch size (default: S 256, V/V+S 32, RNN 8 sequences).")
    ] = None,
    backbone: Annotated[str, typer.Option(help="resnet50 (study) or resnet18.")] = "resnet50",
    backbone_width: Annotated[
        int, typer.Option(help="ResNet base width (64 = standard; smaller for quick tests).")
    ] = 64,
    pretrained: Annotated[
        Path | None,
        typer.Option(help="Local torchvision ResNet state dict (.pth); freezes the stem."),
    ] = None,
    device: Annotated[
        str | None, typer.Option(help="cpu or cuda (default: cuda when available).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of weights and shuffling.")] = 0,
    ablate: Annotated[
        str | None, typer.Option(help="Zero a feature group: kinematic or force.")
    ] = None,
    lr: Annotated[
        float | None, typer.Option(help="Learning rate (default: 1e-3 S, V+S; 1e-4 V, RNN).")
    ] = None,
    workers: Annotated[int, typer.Option(help="DataLoader worker processes.")] = 2,
    image_size: Annotated[int, typer.Option(help="Network input side, px.")] = 224,
    seq_len: Annotated[int, typer.Option(help="RNN sequence length, steps.")] = 60,
    no_amp: Annotated[bool, typer.Option("--no-amp", help="No mixed precision on CUDA.")] = False,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue the run in --out from its last epoch.")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Replace the run already in --out.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    nproc: Annotated[
        int | None,
        typer.Option(
            help="Train on this many processes of this machine (torchrun; one per GPU on "
            "CUDA). --batch-size is per process."
        ),
    ] = None,
) -> None:
    """Train a force estimator; the best validation epoch is kept in RUN/checkpoints/best.pt.

    Example: acq train --dataset dataset/ --model vs --out runs/vs --epochs 30 --device cuda

    Several GPUs: acq train ... --nproc 4, or torchrun --nproc-per-node 4 $(which acq) train ...
    """
    if model not in _MODELS:
        raise fail(f"--model {model!r}: expected one of {', '.join(_MODELS)}")
    if backbone not in _BACKBONES:
        raise fail(f"--backbone {backbone!r}: expected one of {', '.join(_BACKBONES)}")
    if ablate is not None and ablate not in _ABLATIONS:
        raise fail(f"--ablate {ablate!r}: expected one of {', '.join(_ABLATIONS)}")
    for name, value in (("epochs", epochs), ("max-steps", max_steps), ("batch-size", batch_size)):
        if value is not None and value <= 0:
            raise fail(f"--{name} must be positive, got {value}")
    if image_size <= 0 or seq_len <= 0 or backbone_width <= 0 or workers < 0:
        raise fail("--image-size, --seq-len and --backbone-width must be positive, --workers >= 0")
    if lr is not None and lr <= 0:
        raise fail(f"--lr must be positive, got {lr}")
    if nproc is not None and nproc <= 0:
        raise fail(f"--nproc must be positive, got {nproc}")
    if nproc is not None and nproc > 1:
        if "WORLD_SIZE" in os.environ:
            raise fail("--nproc: already running under torchrun (WORLD_SIZE is set); drop it")
        from cli.commands.train_launch import command_args, launch

        raise typer.Exit(launch(nproc, command_args(ctx.command.params, ctx.params)))

    from estimators.models import ModelConfig, ModelKind
    from estimators.runs import TrainConfig, default_device
    from estimators.train import DEFAULT_LR, DEFAULTS
    from estimators.train import train as run_training
    from schemas.features import Ablation

    kind = ModelKind(model)
    dev = device or default_device().type
    default_batch, default_epochs = DEFAULTS[kind]
    with domain_errors():
        config = TrainConfig(
            dataset=str(dataset),
            out=str(out),
            model=ModelConfig(
                kind=kind,
                backbone=backbone,
                backbone_width=backbone_width,
                image_size=image_size,
                seq_len=seq_len,
                freeze_stem=pretrained is not None,
            ),
            epochs=epochs or default_epochs,
            max_steps=max_steps,
            batch_size=batch_size or default_batch,
            lr=lr or DEFAULT_LR[kind],
            device=dev,
            amp=not no_amp and dev.startswith("cuda"),
            seed=seed,
            ablate=Ablation(ablate) if ablate else None,
            workers=workers,
            pretrained=str(pretrained) if pretrained else None,
        )
        result = run_training(
            config, resume=resume, force=force, show_progress=not quiet and logs.live()
        )
    if os.environ.get("RANK", "0") != "0":
        return  # under torchrun only rank 0 reports
    typer.echo(
        f"{result.run_dir}: {result.epochs_run} epoch(s), {result.steps} steps "
        f"of global batch {result.global_batch} ({result.world_size} process(es)); "
        f"best epoch {result.best_epoch} val loss {result.best_val_loss:.4f} "
        f"(first {result.first_val_loss:.4f})"
    )


def register(app: typer.Typer) -> None:
    """Add ``train`` to ``app``."""
    app.command("train")(train)
