"""``acq verify``: check a curated dataset (contract 4) against its ``info.json``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import EXIT_DATASET, domain_errors


def verify(
    dataset_dir: Annotated[Path, typer.Argument(help="A curated dataset folder (info.json).")],
    no_hash: Annotated[
        bool, typer.Option("--no-hash", help="Skip the shards' sha256 (faster).")
    ] = False,
) -> None:
    """Check every shard against info.json (exists, size, sha256, rows, schema, HF metadata),
    the manifest beside it, and that nothing unlisted or half-written lies under data/.

    Exits 4 and prints every problem (file: what is wrong) if any.

    Example: acq verify dataset/
    """
    from dataset.verify import verify_dataset

    with domain_errors():
        report = verify_dataset(dataset_dir, hash_files=not no_hash)
    if not report.ok:
        for problem in report.problems:
            print(f"error: {dataset_dir / problem.path}: {problem.message}", file=sys.stderr)
        print(f"{len(report.problems)} problem(s) in {dataset_dir}", file=sys.stderr)
        raise typer.Exit(EXIT_DATASET)
    Console().print(
        f"{dataset_dir}: ok ({report.shards_checked} shards, {report.rows_checked} rows)"
    )


def register(app: typer.Typer) -> None:
    """Add ``verify`` to ``app``."""
    app.command(
        "verify",
        short_help="Check every shard of a dataset against its info.json and say what is wrong.",
    )(verify)
