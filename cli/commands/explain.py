"""``acq explain``: Grad-CAM heatmaps of what a trained V or V+S network looks at."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import domain_errors, fail


def explain(
    run: Annotated[Path, typer.Argument(help="A V or V+S run directory.")],
    dataset: Annotated[Path, typer.Option("--dataset", "-d", help="Dataset dir (acq curate).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the heatmap PNGs.")],
    frames: Annotated[int, typer.Option(help="Frames spread evenly over the split.")] = 4,
    clip: Annotated[str | None, typer.Option(help="Explain this clip's frame instead.")] = None,
    frame_index: Annotated[
        int | None, typer.Option("--frame-index", help="Frame of --clip to explain.")
    ] = None,
    split: Annotated[str, typer.Option(help="Split to take frames from.")] = "test_seen",
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Grad-CAM heatmaps of the last residual stage (layer4) for fx, fy and fz.

    Example: acq explain runs/vs --dataset dataset/ --frames 6 --out cam/
    """
    if frames <= 0:
        raise fail(f"--frames must be positive, got {frames}")
    from estimators.explain import explain_run

    with domain_errors():
        results = explain_run(
            run,
            dataset,
            out,
            split=split,
            frames=frames,
            clip=clip,
            frame_index=frame_index,
            device=device,
        )
    console = Console()
    for r in results:
        console.print(f"{r.clip} frame {r.frame_index}: {', '.join(str(p) for p in r.files)}")


def register(app: typer.Typer) -> None:
    """Add ``explain`` to ``app``."""
    app.command("explain")(explain)
