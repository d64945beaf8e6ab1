"""``acq recover``: a finished session file from a recording a crash or a kill left behind."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.errors import domain_errors


def recover(
    file: Annotated[Path, typer.Argument(help="A truncated recording (NAME.mcap.partial).")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Output (default: NAME.mcap next to it).")
    ] = None,
) -> None:
    """Turn a truncated recording into a finished session file, keeping every whole chunk.

    Example: acq recover sessions/C_M1_T1_03.mcap.partial
    """
    from sessions.recover import recover_session

    with domain_errors():
        report = recover_session(file, out)
        if report.complete:
            state = "complete"
        elif report.skipped and report.skipped[-1].end < report.bytes_total:
            state = f"damaged ({len(report.skipped)} ranges skipped)"
        else:
            state = f"truncated ({report.stopped_at})"
        print(
            f"recovered {report.output}: kept {report.kept_s:.2f} s, {report.messages} messages "
            f"on {len(report.per_topic)} topics; source was {state}"
        )
        for topic, n in sorted(report.per_topic.items()):
            print(f"  {topic}: {n}")
        for skipped in report.skipped:
            print(f"  skipped {skipped.describe()}")
        for problem in report.problems:
            print(f"  checksum: {problem}")


def register(app: typer.Typer) -> None:
    """Add ``recover`` to ``app``."""
    app.command("recover")(recover)
