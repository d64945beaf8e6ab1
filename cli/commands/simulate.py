"""``acq simulate``: write simulated sessions offline, faster than real time."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli import logs
from cli.errors import domain_errors, fail
from cli.executors import ExecutorOption, RayAddressOption, futures_executor


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` → (width, height), both positive and even."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise fail(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 960x540") from None
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise fail(f"--size {text!r}: width and height must be positive and even")
    return w, h


def simulate(
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the session files.")],
    preset: Annotated[
        str, typer.Option(help="'one': a single clip; 'paper': the 42 clips of the study.")
    ] = "one",
    clip: Annotated[
        list[str] | None,
        typer.Option("--clip", help="Simulate these clips instead of a preset (repeatable)."),
    ] = None,
    clip_seconds: Annotated[float, typer.Option(help="Length of each clip, s.")] = 120.0,
    size: Annotated[str, typer.Option(help="Image size WxH.")] = "960x540",
    seed: Annotated[int, typer.Option(help="Seed of the whole run (clips differ by name).")] = 0,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 1,
    executor: ExecutorOption = "process",
    ray_address: RayAddressOption = None,
    encoding: Annotated[str, typer.Option(help="Image encoding: png or jpeg.")] = "png",
) -> None:
    """Write simulated sessions laid out exactly as live recordings.

    Example: acq simulate --preset paper --clip-seconds 10 --size 320x180 --out sessions/
    """
    from acquisition.simulate import plan_jobs, preset_clips, simulate_sessions
    from schemas.conditions import ClipName

    width, height = parse_size(size)
    if clip_seconds <= 0:
        raise fail("--clip-seconds must be positive")
    if encoding not in {"png", "jpeg"}:
        raise fail(f"--encoding {encoding!r}: expected png or jpeg")
    console = Console(stderr=True)
    with domain_errors():
        clips = [ClipName.parse(c) for c in clip] if clip else preset_clips(preset)
        jobs = plan_jobs(
            clips,
            out,
            seed=seed,
            clip_seconds=clip_seconds,
            size=(width, height),
            encoding=encoding,
        )
        with logs.Progress("simulate", "clips", total=len(jobs)) as progress:
            progress.info(
                f"simulating {len(jobs)} clip(s) of {clip_seconds:g} s at {width}x{height} "
                f"into {out} ({max(1, workers)} worker(s), executor {executor})"
            )
            with futures_executor(executor, max(1, workers), ray_address) as pool:
                results = simulate_sessions(
                    jobs,
                    workers=max(1, workers),
                    on_done=lambda s: progress.step(
                        s.path.name,
                        detail=f"{s.total_s:.1f} s of work",
                        work_s=round(s.total_s, 3),
                    ),
                    executor=pool,
                )
    total = sum(r.total_s for r in results)
    simulated = clip_seconds * len(results)
    console.print(
        f"wrote {len(results)} session(s) to {out} "
        f"({simulated:.0f} simulated s in {total:.1f} s of work)"
    )


def register(app: typer.Typer) -> None:
    """Add ``simulate`` to ``app``."""
    app.command(short_help="Write simulated sessions (the simulated rig), faster than real time.")(
        simulate
    )
