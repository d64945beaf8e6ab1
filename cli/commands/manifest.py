"""``acq manifest``: a folder of sessions → the split manifest (contract 3), by preset or rules."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from cli.errors import domain_errors, fail
from schemas.manifest import SplitManifest


@contextmanager
def _warnings_to_stderr() -> Iterator[None]:
    """Print library warnings (a salvaged session) as one ``warning:`` line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            for w in caught:
                print(f"warning: {w.message}", file=sys.stderr)


def manifest(
    sessions: Annotated[
        Path, typer.Option("--sessions", help="Folder of session files (*.mcap, recursively).")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to write manifest.json.")],
    preset: Annotated[
        str | None, typer.Option(help="A built-in split preset: 'paper' (the study's split).")
    ] = None,
    rules: Annotated[
        Path | None,
        typer.Option(help="A curator's rules file (TOML or JSON): per split, which clips."),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Pick among eligible clips with this seed (reproducible).")
    ] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing manifest file.")] = False,
    strict: Annotated[bool, typer.Option(help="Treat a damaged session file as an error.")] = False,
) -> None:
    """Assign the sessions' clips to train/val/test_seen/test_unseen and write the manifest.

    Each source is recorded with its path relative to --sessions, its sha256 and its metadata.

    Example: acq manifest --sessions sessions/ --preset paper -o manifest.json
    """
    from dataset.manifest import build_manifest, load_rules, preset_rules, write_manifest

    if (preset is None) == (rules is None):
        raise fail("give exactly one of --preset NAME or --rules FILE")
    console = Console(stderr=True)
    with domain_errors(), _warnings_to_stderr():
        if rules is not None:
            split_rules, label = load_rules(rules), f"rules:{rules.name}"
        else:
            split_rules, label = preset_rules(str(preset)), str(preset)
        with console.status("reading sessions…") as status:

            def progress(path: Path, done: int, total: int) -> None:
                status.update(f"reading sessions… {done + 1}/{total} {path.name}")

            built = build_manifest(
                sessions, split_rules, preset=label, seed=seed, strict=strict, progress=progress
            )
        write_manifest(built.manifest, out, overwrite=force)
    _print_counts(built.manifest, built.unused_clips, out)


def _print_counts(manifest_: SplitManifest, unused: list[str], out: Path) -> None:
    from dataset.manifest import split_counts

    counts = split_counts(manifest_)
    conditions = sorted({k for c in counts.values() for k in c if k != "total"})
    table = Table("split", "clips", *conditions, title=f"{out}")
    for split, c in counts.items():
        table.add_row(
            str(split),
            str(c["total"]),
            *(str(c.get(k, 0)) if c.get(k) else "-" for k in conditions),
        )
    console = Console()
    console.print(table)
    total = sum(c["total"] for c in counts.values())
    console.print(
        f"{total} clips in splits; {len(unused)} unused"
        + (f": {', '.join(unused)}" if unused else "")
    )


def register(app: typer.Typer) -> None:
    """Add ``manifest`` to ``app``."""
    app.command("manifest")(manifest)
