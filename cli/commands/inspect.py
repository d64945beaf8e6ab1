"""``acq inspect``: what a session file holds."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from cli.errors import domain_errors


def inspect(
    file: Annotated[Path, typer.Argument(help="A session file (.mcap or .mcap.partial).")],
    plot: Annotated[
        Path | None, typer.Option(help="Also draw force, state channels and a frame to this PNG.")
    ] = None,
    strict: Annotated[bool, typer.Option(help="Treat a damaged file as an error.")] = False,
) -> None:
    """Per topic: count, mean rate, longest gap, time span; the session metadata; attachments.

    Example: acq inspect sessions/C_M1_T1_01.mcap --plot C_M1_T1_01.png
    """
    from sessions.inspect.plot import plot_session
    from sessions.inspect.summary import summarize_session

    console = Console()
    if not console.is_terminal:
        console = Console(width=160)  # a pipe or a file: never truncate topic names
    with domain_errors():
        summary = summarize_session(file, strict=strict)
        info = summary.info
        console.print(f"[bold]{file}[/bold]  {summary.size_bytes / 1e6:.1f} MB")
        if summary.salvage is not None:
            s = summary.salvage
            console.print(
                f"[yellow]damaged file: kept {s.kept_messages} messages in {s.kept_chunks} whole "
                f"chunks, {s.kept_seconds:.1f} s ({s.kept_bytes} of {s.file_bytes} bytes)"
            )
            for skipped in s.skipped:
                console.print(f"  skipped {skipped.describe()}", style="yellow", markup=False)
        console.print(
            f"clip {info.clip.name}: configuration {info.clip.configuration}, material "
            f"{info.clip.material}, tool {info.clip.tool}, condition {info.condition}; "
            f"operator {info.operator or '-'}; software {info.software_version}"
            + ("; simulated" if info.simulated else "")
        )
        if info.notes:
            console.print(f"notes: {info.notes}")
        rig = info.rig
        box = rig.tissue_crop_box
        console.print(
            f"rig: image {rig.image_width}x{rig.image_height}, tissue box "
            f"{box.x},{box.y},{box.width},{box.height}; base offset {rig.robot_base_offset_m} m; "
            f"stage drop {rig.stage_drop_m} m"
        )
        for role, dev in info.devices.items():
            console.print(
                f"device {role}: {dev.driver} {dev.model} serial {dev.serial or '-'} "
                f"{dev.address}".rstrip()
            )
        if summary.simulation is not None:
            sim = summary.simulation
            clocks = ", ".join(
                f"{k} offset {c.offset_s:+.4f} s drift {c.drift_ppm:+.1f} ppm"
                for k, c in sim.clocks.items()
            )
            console.print(f"simulation: seed {sim.seed}, {sim.clip_seconds} s; {clocks}")
        table = Table("topic", "schema", "count", "rate Hz", "nominal", "longest gap s", "span s")
        for t in summary.topics:
            table.add_row(
                t.topic,
                t.schema_name,
                str(t.count),
                f"{t.mean_rate_hz:.1f}",
                f"{t.nominal_rate_hz:g}" if t.nominal_rate_hz else "-",
                f"{t.longest_gap_s:.4f}",
                f"{t.span_s:.2f}",
            )
        console.print(table)
        if summary.attachments:
            console.print(
                "attachments: "
                + ", ".join(f"{k} ({v} B)" for k, v in sorted(summary.attachments.items()))
            )
        if plot is not None:
            console.print(f"plot: {plot_session(file, plot)}")


def register(app: typer.Typer) -> None:
    """Add ``inspect`` to ``app``."""
    app.command(short_help="Show what a session file holds: topics, rates, gaps, metadata.")(
        inspect
    )
