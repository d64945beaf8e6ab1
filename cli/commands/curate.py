"""``acq curate``: a manifest and its sessions → a dataset of Parquet/PNG shards (contract 4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from cli import logs
from cli.errors import domain_errors, fail
from cli.executors import ExecutorOption, RayAddressOption, job_backend


def curate(
    manifest: Annotated[Path, typer.Option("--manifest", "-m", help="The split manifest.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder the dataset is written to.")],
    workers: Annotated[int, typer.Option(help="Worker processes (1: in this process).")] = 1,
    executor: ExecutorOption = "process",
    ray_address: RayAddressOption = None,
    method: Annotated[
        str, typer.Option(help="'interp': filter and interpolate; 'hold': latest sample.")
    ] = "interp",
    crop: Annotated[
        str | None, typer.Option(help="Crop box X,Y,W,H in recorded pixels (default: the tissue).")
    ] = None,
    no_crop: Annotated[bool, typer.Option("--no-crop", help="Keep whole frames.")] = False,
    size: Annotated[
        int | None,
        typer.Option(
            help="Output side in pixels (square); 0 keeps the size. Default 224 when "
            "cropping, the recorded size with --no-crop."
        ),
    ] = None,
    cutoff_hz: Annotated[
        float | None, typer.Option(help="Low-pass cut-off (default 0.8 × half the frame rate).")
    ] = None,
    refine_offset: Annotated[
        bool,
        typer.Option(
            "--refine-offset",
            help="Refine the force sensor's clock by cross-correlation with the dVRK's wrench.",
        ),
    ] = False,
    camera_latency_ms: Annotated[
        float | None,
        typer.Option(
            help="Override the sessions' camera latency (mid-exposure to transfer: exposure "
            "and read-out, ms, from the rig's calibration); subtracted from frame times."
        ),
    ] = None,
    sessions: Annotated[
        Path | None, typer.Option(help="Sessions root (default: the manifest's sessions_root).")
    ] = None,
    max_shard_rows: Annotated[int, typer.Option(help="Rows per shard at most.")] = 2048,
    max_shard_mb: Annotated[int, typer.Option(help="Shard size at most, MiB.")] = 256,
    salvage: Annotated[
        bool,
        typer.Option(
            "--salvage",
            help="Curate a damaged source's intact chunks (refused otherwise); what it lost "
            "is printed and recorded in info.json's source entry.",
        ),
    ] = False,
) -> None:
    """Curate the manifest's clips into aligned, cropped Parquet/PNG shards.

    Example: acq curate --manifest manifest.json --out dataset/ --workers 2
    (on a Ray cluster: add --executor ray --ray-address HEAD:6379)
    """
    from dataset.curate import CurationEvent, curate_dataset
    from schemas.dataset import CurationParameters
    from schemas.session import CropBox

    if method not in {"interp", "hold"}:
        raise fail(f"--method {method!r}: expected interp or hold")
    if crop is not None and no_crop:
        raise fail("--crop and --no-crop exclude each other")
    if workers < 1:
        raise fail("--workers must be at least 1")
    if size is not None and size < 0:
        raise fail("--size must be positive (or 0 to keep the size)")
    if cutoff_hz is not None and cutoff_hz <= 0:
        raise fail("--cutoff-hz must be positive")
    if max_shard_rows < 1 or max_shard_mb < 1:
        raise fail("--max-shard-rows and --max-shard-mb must be at least 1")
    if camera_latency_ms is not None and camera_latency_ms < 0:
        raise fail("--camera-latency-ms must not be negative")
    out_size: int | None
    out_size = (None if no_crop else 224) if size is None else size or None
    console = Console(stderr=True)
    with domain_errors():
        params = CurationParameters(
            method="hold" if method == "hold" else "interp",
            crop=None if crop is None else CropBox.parse(crop),
            no_crop=no_crop,
            size=out_size,
            cutoff_hz=cutoff_hz,
            refine_force_offset=refine_offset,
            max_shard_rows=max_shard_rows,
            max_shard_bytes=max_shard_mb * 1024 * 1024,
        )
        complete: list[str] = []
        with logs.Progress("curate", "clips") as progress:

            def on_event(e: CurationEvent) -> None:
                if e.kind == "start":
                    progress.set_total(e.total)
                    progress.info(f"curating {e.total} clip(s) of {manifest} into {out}")
                elif e.kind == "frames":
                    progress.part(e.clip, e.done, e.total, "frames")
                elif e.kind == "clip":
                    progress.step(e.clip, detail=e.detail)
                elif e.kind == "shards":
                    progress.info(f"writing {e.detail} shards")
                elif e.kind == "complete":
                    complete.append(e.detail)

            with job_backend(executor, workers, ray_address) as backend:
                info = curate_dataset(
                    manifest,
                    out,
                    params,
                    sessions_root=sessions,
                    workers=workers,
                    executor=backend,
                    on_event=on_event,
                    camera_latency_s=None if camera_latency_ms is None else camera_latency_ms / 1e3,
                    salvage=salvage,
                )
    if complete:
        console.print(f"{out}: {complete[0]}")
        return
    rows = ", ".join(f"{split}: {s.rows}" for split, s in info.splits.items())
    console.print(f"wrote {out}: {len(info.shards)} shards; rows {rows}")


def register(app: typer.Typer) -> None:
    """Add ``acq curate`` to ``app``."""
    app.command("curate")(curate)
