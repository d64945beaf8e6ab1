"""``acq export rosbag2``: session files as ROS 2 MCAP bags with CRTK names."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli.errors import domain_errors

export_app = typer.Typer(
    name="export", help="Write session files in other tools' formats.", no_args_is_help=True
)


@export_app.command("rosbag2")
def rosbag2(
    sessions: Annotated[list[Path], typer.Argument(help="Session files (.mcap).")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for the bags (one folder each).")
    ],
    arm: Annotated[str, typer.Option(help="Arm namespace of the CRTK topics.")] = "PSM1",
) -> None:
    """Write each session as a ROS 2 bag (MCAP storage, CRTK names, standard messages).

    Example: acq export rosbag2 sessions/C_M1_T1_03.mcap --out bags/
    """
    from acquisition.importers.export import export_sessions

    console = Console(stderr=True)
    with domain_errors():
        outs = export_sessions(list(sessions), out, arm=arm)
    for o in outs:
        console.print(f"wrote {o}")


def register(app: typer.Typer) -> None:
    """Add ``export`` (with ``rosbag2``) to ``app``."""
    app.add_typer(export_app, name="export", short_help="Export sessions as ROS 2 bags.")
