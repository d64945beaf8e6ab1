"""The recorder's live display (rich): one row per stream, elapsed time, file size, warnings."""

from __future__ import annotations

from pathlib import Path

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from schemas.messages import RecorderStatus


def _size(n_bytes: int) -> str:
    value = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{n_bytes} B"


def render_status(status: RecorderStatus, path: Path | None = None) -> RenderableType:
    """A table of the streams (rate, received, rejected, dropped, queue, silent) and warnings."""
    title = f"recording {path.name}" if path is not None else "recording"
    table = Table(title=title, title_justify="left", expand=False)
    table.add_column("stream")
    for name in ("rate Hz", "received", "rejected", "dropped", "queue", "silent s"):
        table.add_column(name, justify="right")
    for s in status.streams:
        style = "red" if s.silent_s > 0.5 else ("yellow" if s.dropped or s.rejected else "")
        table.add_row(
            s.stream,
            f"{s.rate_hz:.1f}",
            str(s.received),
            str(s.rejected),
            str(s.dropped),
            str(s.queue_depth),
            f"{s.silent_s:.1f}",
            style=style,
        )
    minutes, seconds = divmod(status.elapsed_s, 60.0)
    summary = Text(
        f"elapsed {int(minutes):02d}:{seconds:04.1f}   file {_size(status.file_size_bytes)}"
        "   (Ctrl-C to stop)"
    )
    parts: list[RenderableType] = [table, summary]
    parts.extend(Text(f"warning: {w}", style="bold yellow") for w in status.warnings)
    return Group(*parts)
