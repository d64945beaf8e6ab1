"""``acq import rosbag``: ROS 1 / ROS 2 bags from dVRK rigs into session files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli import logs
from cli.errors import domain_errors
from cli.executors import ExecutorOption, RayAddressOption, futures_executor

import_app = typer.Typer(
    name="import",
    help="Bring recordings made by other tools in as session files.",
    no_args_is_help=True,
)


@import_app.command("rosbag")
def rosbag(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="ROS 1 .bag / .bag.active files, ROS 2 bag folders, or folders of them."
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the session files.")],
    profile: Annotated[
        str, typer.Option(help="Topic names: auto, study (dVRK 1.x) or crtk (dVRK 2.x).")
    ] = "auto",
    map_: Annotated[
        list[str] | None,
        typer.Option(
            "--map", help="ROLE=TOPIC for a rig that named a topic its own way (repeatable)."
        ),
    ] = None,
    arm: Annotated[
        str | None, typer.Option(help="PSM1, PSM2 or PSM3 when a bag holds several.")
    ] = None,
    clip: Annotated[
        str | None, typer.Option(help="Clip name (default: from the bag's name, e.g. C_M1_T1_3).")
    ] = None,
    workers: Annotated[int, typer.Option(help="Bags imported at once (processes).")] = 1,
    executor: ExecutorOption = "process",
    ray_address: RayAddressOption = None,
) -> None:
    """Import dVRK bags, one session per bag, named and described like a recorded one.

    Example: acq import rosbag bags/C_M1_T1_3.bag --out sessions/
    (on a Ray cluster: add --executor ray --ray-address HEAD:6379; bags and --out on a shared
    filesystem)
    """
    from acquisition.importers.bags import find_bags
    from acquisition.importers.profiles import parse_maps
    from acquisition.importers.rosbag_import import ImportOptions, ImportResult, import_bags

    console = Console(stderr=True)
    with domain_errors(), logs.Progress("import", "bags") as progress:
        options = ImportOptions(profile=profile, maps=parse_maps(map_ or []), arm=arm, clip=clip)

        def done(r: ImportResult) -> None:
            for w in r.warnings:
                progress.warning(f"{r.source}: {w}")
            how = "picked from its topics" if r.auto else "as given"
            progress.step(
                r.session.name,
                detail=(
                    f"{r.source} → {r.session} (profile {r.profile}, {how}; arm {r.arm}; "
                    f"{r.messages} messages, {r.bag_seconds:.1f} s)"
                ),
                messages=r.messages,
                bag_s=round(r.bag_seconds, 3),
            )

        progress.set_total(len(find_bags(paths)))
        with futures_executor(executor, max(1, workers), ray_address) as pool:
            results = import_bags(
                paths, out, options, workers=max(1, workers), on_done=done, executor=pool
            )
    console.print(f"imported {len(results)} bag(s) into {out}")


def register(app: typer.Typer) -> None:
    """Add ``import`` (with ``rosbag``) to ``app``."""
    app.add_typer(import_app, name="import", short_help="Import ROS bags as session files.")
