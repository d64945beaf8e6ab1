"""``acq report``: a self-contained HTML page on a curated dataset or a session file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import domain_errors, fail


def report(
    target: Annotated[
        Path, typer.Argument(help="A curated dataset folder (info.json) or a session .mcap file.")
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="The page to write (default: NAME-report.html here)."),
    ] = None,
    sessions: Annotated[
        Path | None,
        typer.Option(
            "--sessions",
            help="Dataset only: the sessions folder, for whole frames with their crop box "
            "(default: the manifest's sessions root, when it is found).",
        ),
    ] = None,
) -> None:
    """Write one HTML page to judge a dataset before training, or a session after recording.

    No network and no script: plots and frames are inline images. A dataset's page: clips per
    split and condition, force distributions, a force-and-state trace per clip (trims shaded),
    frames with the crop box, coverage and gap flags, the clock fit per device, the train-only
    statistics. A session's page: each stream's rate over time, gaps, the force trace, frames.

    Example: acq report dataset/ --out report.html
    """
    from dataset.report.dataset_page import write_dataset_report
    from dataset.report.session_page import write_session_report

    page = out if out is not None else Path(f"{target.stem or target.resolve().name}-report.html")
    with domain_errors():
        if target.is_dir():
            if not (target / "info.json").is_file():
                raise fail(f"{target}: not a dataset folder (no info.json)")
            written = write_dataset_report(target, page, sessions_root=sessions)
        elif target.is_file():
            if sessions is not None:
                raise fail("--sessions applies to a dataset report only")
            written = write_session_report(target, page)
        else:
            raise fail(f"{target}: no such dataset folder or session file")
    Console().print(f"{written} ({written.stat().st_size / 1e6:.1f} MB)")


def register(app: typer.Typer) -> None:
    """Add ``report`` to ``app``."""
    app.command(
        "report", short_help="Write a self-contained HTML page on a dataset or a session file."
    )(report)
