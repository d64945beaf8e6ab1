"""``acq record``: one session from the rig (or the simulated rig) into one MCAP file."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console, Group, RenderableType
from rich.live import Live

from cli import logs
from cli.errors import domain_errors, fail
from cli.rig_options import fault_plan, parse_size

if TYPE_CHECKING:
    from acquisition.clock import HostClock
    from acquisition.drivers.base import AnyDriver
    from acquisition.fakes.faults import FaultPlan
    from acquisition.recorder import Recorder, RecordingResult
    from schemas.rig import RigConfig
    from schemas.session import RigGeometry, SimulationTruth

err_console = Console(stderr=True)


class Encoding(StrEnum):
    """Image encoding of the camera stream."""

    png = "png"
    jpeg = "jpeg"


def record(
    clip: Annotated[str, typer.Option("--clip", help="Clip name, e.g. C_M1_T1_03.")],
    out: Annotated[Path, typer.Option("--out", help="Folder the session file goes into.")],
    rig: Annotated[
        Path | None,
        typer.Option("--rig", help="Rig configuration TOML (default with --simulated: shipped)."),
    ] = None,
    duration: Annotated[
        float | None, typer.Option("--duration", min=0.1, help="Stop after S seconds.")
    ] = None,
    operator: Annotated[str, typer.Option("--operator", help="Who recorded it.")] = "",
    notes: Annotated[str, typer.Option("--notes", help="Free text for the session.")] = "",
    simulated: Annotated[
        bool, typer.Option("--simulated", help="Start the fakes of a simulated rig for the clip.")
    ] = False,
    encoding: Annotated[
        Encoding | None, typer.Option("--encoding", help="Camera images: png or jpeg.")
    ] = None,
    size: Annotated[str, typer.Option("--size", help="Simulated camera WIDTHxHEIGHT.")] = "960x540",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated clip.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="No live display.")] = False,
    silence: Annotated[
        list[str] | None,
        typer.Option("--silence", help="--simulated: START:DURATION s of silence."),
    ] = None,
    garbage_hz: Annotated[float, typer.Option("--garbage-hz", min=0.0)] = 0.0,
    wrong_header_hz: Annotated[float, typer.Option("--wrong-header-hz", min=0.0)] = 0.0,
    truncate_p: Annotated[float, typer.Option("--truncate-p", min=0.0, max=1.0)] = 0.0,
    duplicate_p: Annotated[float, typer.Option("--duplicate-p", min=0.0, max=1.0)] = 0.0,
    fault_device: Annotated[
        list[str] | None,
        typer.Option(
            "--fault-device",
            help="--simulated: which fakes the faults hit (force_sensor, psm, camera; "
            "default force_sensor and psm).",
        ),
    ] = None,
    foxglove: Annotated[
        int | None,
        typer.Option(
            "--foxglove",
            min=0,
            help="Serve every live stream to Foxglove on ws://127.0.0.1:PORT (e.g. 8765).",
        ),
    ] = None,
) -> None:
    """Record one session (force sensor, PSM, camera) into OUT/CLIP.mcap until Ctrl-C,
    SIGTERM or --duration.

    Example: acq record --simulated --clip C_M1_T1_01 --duration 60 --out sessions/
    """
    run_recording(
        RecordOptions(
            clip=clip,
            out=out,
            rig=rig,
            duration=duration,
            operator=operator,
            notes=notes,
            simulated=simulated,
            encoding=encoding,
            size=size,
            seed=seed,
            quiet=quiet,
            foxglove=foxglove,
            silence=tuple(silence or ()),
            garbage_hz=garbage_hz,
            wrong_header_hz=wrong_header_hz,
            truncate_p=truncate_p,
            duplicate_p=duplicate_p,
            fault_device=tuple(fault_device or ()),
        )
    )


@dataclass(frozen=True)
class RecordOptions:
    """``acq record``'s options (``acq live`` records with the same)."""

    clip: str
    out: Path
    rig: Path | None = None
    duration: float | None = None
    operator: str = ""
    notes: str = ""
    simulated: bool = False
    encoding: Encoding | None = None
    size: str = "960x540"
    seed: int = 0
    quiet: bool = False
    foxglove: int | None = None
    silence: tuple[str, ...] = ()
    garbage_hz: float = 0.0
    wrong_header_hz: float = 0.0
    truncate_p: float = 0.0
    duplicate_p: float = 0.0
    fault_device: tuple[str, ...] = ()
    """The simulated rig's fault options (``acq fake``'s), ``--simulated`` only."""


def _foxglove_consumer(port: int) -> Callable[[Recorder], AbstractContextManager[object]]:
    """Serving every live stream to Foxglove on ``port`` beside the recording."""
    from acquisition.foxglove_server import FoxgloveBridge

    bridge = FoxgloveBridge(port=port)

    @contextmanager
    def serve(recorder: Recorder) -> Iterator[object]:
        with bridge.attach(recorder):
            err_console.print(
                f"Foxglove: ws://{bridge.host}:{bridge.bound_port} "
                "(layout: acquisition/rigs/foxglove-layout.json)"
            )
            yield bridge

    return serve


def _faults(opts: RecordOptions) -> dict[str, FaultPlan]:
    """The fault plan per role that ``--silence``, ``--garbage-hz``, ... ask of the fakes."""
    wanted = [
        opts.silence,
        opts.garbage_hz,
        opts.wrong_header_hz,
        opts.truncate_p,
        opts.duplicate_p,
        opts.fault_device,
    ]
    if any(wanted) and not opts.simulated:
        raise fail("fault options (--silence, --garbage-hz, ...) need --simulated")
    if not (opts.simulated and any(wanted[:5])):
        return {}
    plan = fault_plan(
        list(opts.silence), opts.garbage_hz, opts.wrong_header_hz, opts.truncate_p, opts.duplicate_p
    )
    faults: dict[str, FaultPlan] = {}
    for role in opts.fault_device or ["force_sensor", "psm"]:
        if role not in ("force_sensor", "psm", "camera"):
            raise fail(f"--fault-device {role!r}: expected force_sensor, psm or camera")
        faults[role] = plan
    return faults


def _rig(opts: RecordOptions) -> tuple[RigConfig, bytes]:
    """The rig configuration to record from, and its TOML as attached to the session."""
    from schemas.rig import load_rig_config

    if opts.rig is not None:
        return load_rig_config(opts.rig), opts.rig.read_bytes()
    if opts.simulated:
        from acquisition.fakes.rig import simulated_rig_config, simulated_rig_text

        return simulated_rig_config(), simulated_rig_text().encode()
    raise fail("--rig is required (or --simulated for the shipped simulated rig)")


class _StatusView:
    """What the operator sees while recording: the live table on a terminal (with ``panel``
    under it, and each event once), else a status line every few seconds."""

    def __init__(
        self, clip: str, quiet: bool, panel: Callable[[], RenderableType | None] | None
    ) -> None:
        self.clip = clip
        self.quiet = quiet
        self.panel = panel
        self.live: Live | None = None
        self.shown = 0
        self._lines = logs.Progress("record", "s")
        self._last_line_s = -logs.EVERY_S

    def __enter__(self) -> _StatusView:
        if not self.quiet and logs.live():
            self.live = Live(console=err_console, refresh_per_second=4)
            self.live.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.live is not None:
            self.live.stop()

    def tick(self, recorder: Recorder) -> None:
        if self.live is not None:
            self._draw(self.live, recorder)
        elif not self.quiet and time.monotonic() - self._last_line_s >= logs.EVERY_S:
            self._last_line_s = time.monotonic()
            self._line(recorder)

    def _draw(self, live: Live, recorder: Recorder) -> None:
        from acquisition.display import render_status

        view = render_status(recorder.status(), recorder.path)
        extra = self.panel() if self.panel is not None else None
        live.update(view if extra is None else Group(view, extra))
        events = recorder.events
        for event in events[self.shown :]:  # silences, resumptions, notices: once each
            live.console.print(f"  {event}")
        self.shown = len(events)

    def _line(self, recorder: Recorder) -> None:
        status = recorder.status()
        streams = ", ".join(
            f"{s.stream} {s.rate_hz:.0f} Hz ({s.received} received, {s.dropped} dropped, "
            f"{s.rejected} rejected)"
            for s in status.streams
        )
        name = recorder.path.name if recorder.path is not None else self.clip
        self._lines.info(
            f"{name}: {status.elapsed_s:.1f} s, {status.file_size_bytes / 2**20:.1f} MiB;"
            f" {streams}",
            elapsed_s=round(status.elapsed_s, 2),
            file_size_bytes=status.file_size_bytes,
            streams=[st.model_dump() for st in status.streams],
        )
        for warning in status.warnings:
            self._lines.warning(warning)

    def summary(self, result: RecordingResult) -> None:
        for event in result.events[self.shown :]:
            err_console.print(f"  {event}")
        total = sum(result.written.values())
        print(f"wrote {result.path} ({result.elapsed_s:.1f} s, {total} messages)")
        for s in result.streams:
            print(
                f"  {s.stream}: received {s.received}, rejected {s.rejected}, dropped {s.dropped}"
            )


def run_recording(
    opts: RecordOptions,
    attach: Sequence[Callable[[Recorder], AbstractContextManager[object]]] = (),
    panel: Callable[[], RenderableType | None] | None = None,
) -> RecordingResult:
    """Record one session as ``acq record`` does: the rig (or the simulated rig's fakes), the
    live display and the summary. ``attach``: consumers beside the file
    (``record_session``'s); ``panel``: more of the live display under the recorder's table."""
    from acquisition.clock import HostClock
    from acquisition.recorder import record_session
    from acquisition.recording.session_setup import ensure_no_session, session_path
    from schemas.conditions import ClipName

    consumers = list(attach)
    if opts.foxglove is not None:
        consumers.append(_foxglove_consumer(opts.foxglove))
    with domain_errors():
        faults = _faults(opts)
        clip_name = ClipName.parse(opts.clip)
        rig_config, rig_toml = _rig(opts)
        view = _StatusView(clip_name.name, opts.quiet, panel)

        def run(
            config: RigConfig,
            geometry: RigGeometry | None = None,
            truth: SimulationTruth | None = None,
            clock: HostClock | None = None,
            extra: dict[str, AnyDriver] | None = None,
        ) -> RecordingResult:
            with view:
                result = record_session(
                    config,
                    clip=clip_name,
                    out_dir=opts.out,
                    duration_s=opts.duration,
                    operator=opts.operator,
                    notes=opts.notes,
                    rig_toml=rig_toml,
                    encoding=opts.encoding.value if opts.encoding is not None else None,
                    on_tick=view.tick,
                    geometry=geometry,
                    simulated=truth is not None,
                    simulation_truth=truth,
                    clock=clock,
                    extra_streams=extra,
                    attach=consumers,
                )
            view.summary(result)
            return result

        ensure_no_session(session_path(opts.out, clip_name))  # before starting any fake
        if opts.simulated:
            from acquisition.fakes.rig import SimulatedRig

            simulated_rig = SimulatedRig.for_recording(
                clip_name,
                opts.seed,
                rig_config,
                parse_size(opts.size),
                duration_s=opts.duration,
                free_ports=opts.rig is None,
                faults=faults,
            )
            with simulated_rig as sim:
                clock = HostClock()
                extra = sim.recording_streams(clock)
                return run(sim.rig_config, sim.clip.geometry, sim.truth, clock, extra)
        return run(rig_config)


def register(app: typer.Typer) -> None:
    """Add ``record`` to ``app``."""
    app.command(
        "record",
        short_help="Record one session from the rig (or the simulated rig) into one MCAP file.",
    )(record)
