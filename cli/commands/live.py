"""``acq live``: record a session as ``acq record`` does and estimate the force on every
camera frame with a trained run, live."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cli.commands.record import RecordOptions, run_recording
from cli.errors import domain_errors, fail

if TYPE_CHECKING:
    from acquisition.recorder import Recorder
    from cli.live.engine import LiveEstimator

RUNTIMES = ("onnx", "torch", "bf16", "auto")


def live(
    run: Annotated[Path, typer.Option("--run", help="Trained run directory (acq train).")],
    clip: Annotated[str, typer.Option("--clip", help="Clip name, e.g. C_M1_T1_01.")],
    rig: Annotated[Path | None, typer.Option("--rig", help="Rig configuration TOML.")] = None,
    simulated: Annotated[
        bool, typer.Option("--simulated", help="Start the fakes of a simulated rig for the clip.")
    ] = False,
    out: Annotated[Path, typer.Option("--out", help="Folder the session goes into.")] = Path(
        "sessions"
    ),
    duration: Annotated[
        float | None, typer.Option("--duration", min=0.1, help="Stop after S seconds.")
    ] = None,
    runtime: Annotated[
        str, typer.Option("--runtime", help="onnx (default), torch, bf16 or auto.")
    ] = "onnx",
    state_delay_ms: Annotated[
        float,
        typer.Option(
            "--state-delay-ms",
            min=0.0,
            help="Longest wait for a robot sample after a frame's instant before the state is "
            "held at the latest samples, ms.",
        ),
    ] = 10.0,
    threads: Annotated[
        int,
        typer.Option(
            "--model-threads",
            min=0,
            help="CPU threads of the model (1: on the estimator's own low-priority thread; "
            "0: all cores).",
        ),
    ] = 1,
    foxglove: Annotated[
        int | None,
        typer.Option("--foxglove", min=0, help="Serve the live streams to Foxglove on PORT."),
    ] = None,
    operator: Annotated[str, typer.Option("--operator", help="Who recorded it.")] = "",
    notes: Annotated[str, typer.Option("--notes", help="Free text for the session.")] = "",
    size: Annotated[str, typer.Option("--size", help="Simulated camera WIDTHxHEIGHT.")] = "960x540",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated clip.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="No live display.")] = False,
) -> None:
    """Record one session into OUT/CLIP.mcap exactly as acq record does, and estimate the force
    on every camera frame with RUN's network (S, V, V+S or the RNN), written to the session
    as /estimate/wrench; latency p50/p99 printed at the end and kept in /diagnostics.

    Example: acq live --simulated --clip C_M1_T1_01 --run runs/vs --duration 30
    """
    if runtime not in RUNTIMES:
        raise fail(f"--runtime {runtime!r}: expected one of {', '.join(RUNTIMES)}")
    if not (run / "config.json").is_file():
        raise fail(f"--run {run}: no config.json there (a run directory of acq train)")
    holder: dict[str, LiveEstimator] = {}

    @contextmanager
    def estimator(recorder: Recorder) -> Iterator[object]:
        from cli.live.engine import LiveEstimator
        from cli.live.predictor import load_live_predictor

        loaded = load_live_predictor(run, recorder.info, runtime, threads or None)
        est = LiveEstimator(
            loaded.predict,
            model=loaded.label,
            runtime=loaded.runtime,
            state_delay_s=state_delay_ms / 1e3,
            prepare_state=loaded.prepare_state,
        )
        holder["est"] = est
        with est.attach(recorder):
            yield est

    def panel() -> object:
        from cli.live.display import render_estimate

        est = holder.get("est")
        return render_estimate(est) if est is not None else None

    with domain_errors():
        run_recording(
            RecordOptions(
                clip=clip,
                out=out,
                rig=rig,
                duration=duration,
                operator=operator,
                notes=notes,
                simulated=simulated,
                size=size,
                seed=seed,
                quiet=quiet,
                foxglove=foxglove,
            ),
            attach=[estimator],
            panel=panel,  # type: ignore[arg-type]
        )
    est = holder.get("est")
    if est is None:
        return
    p50, p99 = est.latency_percentiles_s()
    share = est.estimated / est.frames if est.frames else 0.0
    lat = (
        "no estimates"
        if p50 is None or p99 is None
        else (f"latency p50 {p50 * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms")
    )
    print(
        f"  /estimate/wrench: {est.estimated} of {est.frames} frames ({share:.1%}), "
        f"{est.skipped} skipped, {est.held} with held state; {lat} ({est.model}, {est.runtime})"
    )
    rmse = est.errors.rmse_n
    if rmse is not None:
        print("  error against the sensor: RMSE " + " ".join(f"{v:.3f}" for v in rmse) + " N")
    if est.failure is not None:
        raise fail(est.failure)


def register(app: typer.Typer) -> None:
    """Add ``live`` to ``app``."""
    app.command("live", short_help="Record a session and estimate the force on every frame, live.")(
        live
    )
