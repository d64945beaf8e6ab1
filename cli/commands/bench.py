"""``acq bench``: benchmarks of the estimators (figures, not pass/fail), such as ``loop-rate``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import domain_errors, fail

_RUNTIMES = ("auto", "torch", "onnx", "bf16")
_BACKBONES = ("resnet18", "resnet50")

bench_app = typer.Typer(
    name="bench",
    help="Benchmarks of the estimators (figures, not pass/fail).",
    no_args_is_help=True,
)


def loop_rate(
    iterations: Annotated[int, typer.Option(help="Timed iterations per model.")] = 1000,
    warmup: Annotated[int, typer.Option(help="Untimed iterations first.")] = 10,
    runtime: Annotated[
        str,
        typer.Option(
            help="auto (bf16 where the CPU has AMX/AVX-512-BF16, else onnx; torch on a GPU), "
            "torch (eager), onnx (ONNX Runtime, CPU, no spinning) or bf16 (TorchScript frozen "
            "under bfloat16 autocast, CPU)."
        ),
    ] = "auto",
    backbone: Annotated[str, typer.Option(help="resnet50 (study) or resnet18.")] = "resnet50",
    backbone_width: Annotated[int, typer.Option(help="ResNet base width (64 = standard).")] = 64,
    image_size: Annotated[int, typer.Option(help="Network input side, px.")] = 224,
    frame_width: Annotated[int, typer.Option(help="Camera frame width, px.")] = 960,
    frame_height: Annotated[int, typer.Option(help="Camera frame height, px.")] = 540,
    device: Annotated[str, typer.Option(help="cpu or cuda (torch runtime only).")] = "cpu",
    rnn_mode: Annotated[
        str,
        typer.Option(
            help="window: LSTM over the last 60 cached steps each frame (as trained); stream: "
            "one LSTM step from the carried state; reencode: the whole network on the last 60 "
            "space-time images each frame."
        ),
    ] = "window",
    seq_len: Annotated[int, typer.Option(help="RNN window, steps.")] = 60,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the figures as JSON here.")
    ] = None,
) -> None:
    """Time the study's online loop for V+S and the RNN: median and p95 rate, and their ratio,
    beside the bare ResNet forward (the floor) in the same runtime.

    Untrained weights (timing does not depend on them).

    Example: acq bench loop-rate --iterations 1000 --runtime onnx --backbone resnet18
    """
    if runtime not in _RUNTIMES:
        raise fail(f"--runtime {runtime!r}: expected one of {', '.join(_RUNTIMES)}")
    if backbone not in _BACKBONES:
        raise fail(f"--backbone {backbone!r}: expected one of {', '.join(_BACKBONES)}")
    if rnn_mode not in ("window", "stream", "reencode"):
        raise fail(f"--rnn-mode {rnn_mode!r}: expected window, stream or reencode")
    if (
        min(iterations, seq_len, image_size, backbone_width, frame_width, frame_height) <= 0
        or warmup < 0
    ):
        raise fail("--iterations, --image-size, --backbone-width and frame sizes must be positive")
    from rich.progress import Progress
    from rich.table import Table

    from estimators.looprate import LoopSettings, run_loops

    settings = LoopSettings(
        iterations=iterations,
        warmup=warmup,
        runtime=runtime,  # type: ignore[arg-type]
        backbone=backbone,
        backbone_width=backbone_width,
        image_size=image_size,
        frame_width=frame_width,
        frame_height=frame_height,
        device=device,
        rnn_mode=rnn_mode,  # type: ignore[arg-type]
        seq_len=seq_len,
    )
    console = Console()
    total = iterations + warmup
    with domain_errors(), Progress(console=console, transient=True) as progress:
        tasks = {
            "floor": progress.add_task("bare forward", total=total),
            "vs": progress.add_task("V+S loop", total=total),
            "rnn": progress.add_task("RNN loop", total=total),
        }
        report = run_loops(
            settings, progress=lambda m, i: progress.update(tasks[m], completed=i + 1)
        )
    table = Table(
        title=f"Online loop rate ({report.runtime}, {backbone}, {image_size} px, {device})"
    )
    for col in ("model", "median Hz", "p95 Hz", "median ms", "p95 ms"):
        table.add_column(col, justify="right" if col != "model" else "left")
    for r in (report.floor, report.vs, report.rnn):
        table.add_row(
            r.model,
            f"{r.median_hz:.1f}",
            f"{r.p95_hz:.1f}",
            f"{r.median_ms:.2f}",
            f"{r.p95_ms:.2f}",
        )
    console.print(table)
    console.print(f"runtime: {report.runtime} (asked: {runtime})")
    console.print(f"V+S / RNN median rate ratio: {report.ratio:.2f}")
    console.print(
        f"V+S median {report.vs.median_hz:.1f} Hz; bare forward {report.floor.median_hz:.1f} Hz;"
        f" V+S latency / floor: {report.floor_ratio:.2f}"
    )
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(report.to_dict(), indent=2) + "\n", encoding="utf-8")


bench_app.command("loop-rate")(loop_rate)


def register(app: typer.Typer) -> None:
    """Add the ``bench`` group to ``app``."""
    app.add_typer(bench_app, name="bench")
