"""``acq score``: trained estimators on the test splits, in the study's Table I layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import domain_errors, fail


def score(
    dataset: Annotated[Path, typer.Option("--dataset", "-d", help="Dataset dir (acq curate).")],
    runs: Annotated[
        list[Path] | None,
        typer.Argument(
            metavar="RUN", help="Run directories (acq train, or a physics run: physics.json)."
        ),
    ] = None,
    physics: Annotated[
        bool,
        typer.Option("--physics", help="Fit the physics baseline on train and add its row."),
    ] = False,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Write table.md/csv, scores.json, PNGs here.")
    ] = None,
    batch_size: Annotated[int, typer.Option(help="Inference batch size.")] = 64,
    device: Annotated[
        str | None, typer.Option(help="cpu or cuda (default: cuda when available).")
    ] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the PNG figures.")] = False,
) -> None:
    """RMSE per condition on the test splits, in the study's Table I layout.

    RMSE per axis per clip, averaged per condition; the table shows the mean over fx fy fz.
    Test clips lose their first 80 and last 10 frames unless curation trimmed them already.
    The dVRK's own estimate is always a row.

    Example: acq score --dataset dataset/ runs/s runs/vs runs/rnn --physics --out scores/
    """
    if batch_size <= 0:
        raise fail(f"--batch-size must be positive, got {batch_size}")
    for run in runs or []:
        if not run.is_dir():
            raise fail(f"run directory {run} does not exist")
    from estimators.score import score_dataset
    from estimators.score_table import rich_table

    status = Console(stderr=True).status("scoring the test splits …")
    with domain_errors(), status:
        report = score_dataset(
            dataset,
            list(runs or []),
            out,
            physics=physics,
            batch_size=batch_size,
            plots=not no_plots,
            device=device,
        )
    console = Console()
    if console.width < 160:
        console = Console(width=160)
    console.print(rich_table(report.scores))
    for name, path in report.files.items():
        console.print(f"{name}: {path}")


def register(app: typer.Typer) -> None:
    """Add ``score`` to ``app``."""
    app.command("score")(score)
