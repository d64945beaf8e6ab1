"""``acq fake``: one device fake (or every fake of a simulated clip) on the network, standalone,
so a rig configuration can be tried with no hardware."""

from __future__ import annotations

import signal
import threading
import time
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cli.errors import domain_errors, fail
from cli.rig_options import fault_plan, parse_size

if TYPE_CHECKING:
    from acquisition.fakes.base import DeviceFake
    from acquisition.fakes.faults import FaultPlan
    from acquisition.sim import SimulatedClip
    from schemas.rig import RigConfig


class FakeDevice(StrEnum):
    """A device ``acq fake`` can emulate."""

    netft = "netft"
    netcan = "netcan"
    dvrk = "dvrk"
    camera = "camera"
    rig = "rig"


class DvrkVersion(StrEnum):
    """The dVRK whose streamer the fake is (2.4 added ``measured_cs``, the wrench estimate)."""

    v23 = "2.3"
    v24 = "2.4"


def fake(
    device: Annotated[FakeDevice, typer.Argument(help="netft, netcan, dvrk, camera or rig.")],
    clip: Annotated[str, typer.Option("--clip", help="Clip whose simulation feeds it.")] = (
        "C_M1_T1_01"
    ),
    seed: Annotated[int, typer.Option("--seed")] = 0,
    rig: Annotated[
        Path | None, typer.Option("--rig", help="Take host and ports from this rig TOML.")
    ] = None,
    host: Annotated[str, typer.Option("--host", help="Loopback address.")] = "127.0.0.1",
    port: Annotated[
        int | None, typer.Option("--port", help="RDT port (netft) or destination port (dvrk).")
    ] = None,
    http_port: Annotated[int, typer.Option("--http-port", help="netft HTTP port.")] = 49180,
    tcp_port: Annotated[int, typer.Option("--tcp-port", help="netft TCP port.")] = 49151,
    rate: Annotated[
        int, typer.Option("--rate", min=1, max=7000, help="netft RDT rate, Hz (1 to 7000).")
    ] = 1000,
    channel: Annotated[str, typer.Option("--channel", help="netcan CAN channel.")] = "vcan0",
    interface: Annotated[
        str,
        typer.Option(
            "--interface",
            help="netcan python-can interface (not 'virtual': it reaches only its own process).",
        ),
    ] = "socketcan",
    silence: Annotated[
        list[str] | None, typer.Option("--silence", help="START:DURATION s of silence.")
    ] = None,
    garbage_hz: Annotated[float, typer.Option("--garbage-hz", min=0.0)] = 0.0,
    wrong_header_hz: Annotated[float, typer.Option("--wrong-header-hz", min=0.0)] = 0.0,
    truncate_p: Annotated[float, typer.Option("--truncate-p", min=0.0, max=1.0)] = 0.0,
    duplicate_p: Annotated[float, typer.Option("--duplicate-p", min=0.0, max=1.0)] = 0.0,
    clip_seconds: Annotated[float, typer.Option("--clip-seconds", min=1.0)] = 120.0,
    dvrk_version: Annotated[
        DvrkVersion,
        typer.Option("--dvrk-version", help="dvrk: the streamer of dVRK 2.3 or 2.4 (measured_cs)."),
    ] = DvrkVersion.v24,
    packed: Annotated[
        bool, typer.Option("--packed", help="dvrk: all commands in one datagram (before 2022).")
    ] = False,
    duration: Annotated[
        float | None, typer.Option("--duration", help="Stop after S seconds (else Ctrl-C).")
    ] = None,
    size: Annotated[
        str, typer.Option("--size", help="camera, rig: camera WIDTHxHEIGHT.")
    ] = "960x540",
    write_rig: Annotated[
        Path | None, typer.Option("--write-rig", help="rig: write the rig TOML here.")
    ] = None,
    force_sensor: Annotated[
        str, typer.Option("--force-sensor", help="rig: netft, or netcan (on --channel vcan).")
    ] = "netft",
) -> None:
    """Run one device fake standalone (or, with ``rig``, all of a clip), fed by a simulated
    clip, until Ctrl-C.

    Examples: acq fake dvrk --port 48051 --silence 10:2  (then point the rig psm port at it);
    acq fake camera --port 8080 (an MJPEG network camera);
    acq fake rig --clip C_M1_T1_01 --write-rig rig.toml (then acq record --rig rig.toml)
    """
    if device in (FakeDevice.camera, FakeDevice.rig):
        with domain_errors():
            if device is FakeDevice.camera:
                _run_camera(clip, seed, clip_seconds, parse_size(size), host, port or 0, duration)
            else:
                _run_rig(
                    clip,
                    seed,
                    clip_seconds,
                    parse_size(size),
                    write_rig,
                    force_sensor,
                    channel,
                    dvrk_version.value,
                    packed,
                    duration,
                )
        return
    from acquisition.sim import simulate_clip
    from schemas.conditions import ClipName
    from schemas.rig import load_rig_config

    with domain_errors():
        plan = fault_plan(silence or [], garbage_hz, wrong_header_hz, truncate_p, duplicate_p)
        clip_name = ClipName.parse(clip)
        config = load_rig_config(rig) if rig is not None else None
        print(f"simulating {clip_name.name} ({clip_seconds:g} s, seed {seed}) ...")
        sim = simulate_clip(clip_name, seed=seed, clip_seconds=clip_seconds, image_size=(64, 36))
        if device is FakeDevice.dvrk:
            running, what = _dvrk_fake(sim, config, host, port, plan, dvrk_version, packed)
        elif device is FakeDevice.netft:
            running, what = _netft_fake(sim, config, host, (port, http_port, tcp_port), rate, plan)
        else:
            running, what = _netcan_fake(sim, config, interface, channel, plan)
        _serve(running, what, host, duration)


def _dvrk_fake(
    sim: SimulatedClip,
    config: RigConfig | None,
    host: str,
    port: int | None,
    plan: FaultPlan,
    version: DvrkVersion,
    packed: bool,
) -> tuple[DeviceFake, str]:
    from acquisition.fakes.dvrk import DvrkFake

    dest = port or (config.psm.port if config else 48051)
    target = host if config is None else config.psm.bind_host
    target = "127.0.0.1" if target in ("0.0.0.0", "") else target
    fake = DvrkFake(sim, host=target, port=dest, faults=plan, version=version.value, packed=packed)
    form = "packed" if packed else "one datagram per command"
    return fake, (
        f"dVRK {version.value} streamer fake sending to udp://{target}:{dest} at 200 Hz ({form})"
    )


def _netft_fake(
    sim: SimulatedClip,
    config: RigConfig | None,
    host: str,
    ports: tuple[int | None, int, int],
    rate: int,
    plan: FaultPlan,
) -> tuple[DeviceFake, str]:
    from acquisition.fakes.netft import FakeNetFT
    from acquisition.fakes.wrench_sources import wrench_source_from_clip

    fs = config.force_sensor if config else None
    rdt, http, tcp = (
        (fs.rdt_port, fs.http_port, fs.calibration_port)
        if fs is not None and fs.driver == "netft"
        else (49152 if ports[0] is None else ports[0], ports[1], ports[2])
    )
    fake = FakeNetFT(
        wrench_source_from_clip(sim),
        host=host,
        rdt_port=rdt,
        http_port=http,
        tcp_port=tcp,
        rate_hz=rate,
        faults=plan,
    )
    return fake, ""  # described once started (its ports and rate are known then)


def _netcan_fake(
    sim: SimulatedClip, config: RigConfig | None, interface: str, channel: str, plan: FaultPlan
) -> tuple[DeviceFake, str]:
    from acquisition.fakes.netcan import FakeNetCAN
    from acquisition.fakes.wrench_sources import wrench_source_from_clip

    fs = config.force_sensor if config else None
    if fs is not None and fs.driver == "netcan":
        interface, channel = fs.interface, fs.channel
    fake = FakeNetCAN(
        wrench_source_from_clip(sim), interface=interface, channel=channel, faults=plan
    )
    return fake, f"Net CANbus fake on {interface}/{channel}"


def _serve(running: DeviceFake, what: str, host: str, duration: float | None) -> None:
    """Run ``running`` until Ctrl-C, SIGTERM (the same: sockets closed, "stopped", exit 0) or
    ``duration``; a Net F/T fake's rate is shown again when a client changes it."""
    from acquisition.fakes.netft import FakeNetFT

    stop = threading.Event()
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set()) if main else None
    try:
        with running:
            shown_rate = running.rate_hz if isinstance(running, FakeNetFT) else None
            if isinstance(running, FakeNetFT):
                what = (
                    f"Net F/T fake on {host}: RDT udp {running.rdt_port}, HTTP "
                    f"{running.http_port}, TCP calibration {running.tcp_port}, {shown_rate} Hz"
                )
            print(f"{what}; Ctrl-C to stop", flush=True)
            t0 = time.monotonic()
            try:
                while not stop.wait(0.2):
                    if isinstance(running, FakeNetFT) and running.rate_hz != shown_rate:
                        shown_rate = running.rate_hz  # a client wrote comrdtrate
                        print(f"Net F/T fake now at {shown_rate} Hz", flush=True)
                    if duration is not None and time.monotonic() - t0 >= duration:
                        break
            except KeyboardInterrupt:
                pass
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
    print("stopped", flush=True)


def _wait(duration_s: float | None) -> None:
    t0 = time.monotonic()
    try:
        while duration_s is None or time.monotonic() - t0 < duration_s:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


def _run_camera(
    clip: str,
    seed: int,
    clip_seconds: float,
    size: tuple[int, int],
    host: str,
    port: int,
    duration_s: float | None,
) -> None:
    """Serve the clip's camera as MJPEG over HTTP until Ctrl-C or ``duration_s``."""
    from acquisition.fakes.camera import SimCameraFeed
    from acquisition.fakes.mjpeg import MjpegCameraFake
    from acquisition.sim import simulate_clip
    from schemas.conditions import ClipName

    print(f"simulating {clip} ({clip_seconds:g} s, seed {seed}) ...", flush=True)
    sim = simulate_clip(ClipName.parse(clip), seed=seed, clip_seconds=clip_seconds, image_size=size)
    with MjpegCameraFake(SimCameraFeed(sim), host=host, port=port) as camera:
        print(f"MJPEG camera at {camera.url} (30 Hz); Ctrl-C to stop", flush=True)
        _wait(duration_s)
    print("stopped")


def _run_rig(
    clip: str,
    seed: int,
    clip_seconds: float,
    size: tuple[int, int],
    write_rig: Path | None,
    force_sensor: str,
    channel: str,
    dvrk_version: str,
    packed: bool,
    duration_s: float | None,
) -> None:
    """Start every fake of the clip; print the rig TOML (or write it to ``write_rig``)."""
    from acquisition.fakes.network_rig import NetworkRig, rig_toml
    from acquisition.sim import simulate_clip
    from schemas.conditions import ClipName

    if force_sensor not in ("netft", "netcan"):
        raise fail(f"--force-sensor {force_sensor!r}: expected netft or netcan")
    print(f"simulating {clip} ({clip_seconds:g} s, seed {seed}) ...", flush=True)
    sim = simulate_clip(ClipName.parse(clip), seed=seed, clip_seconds=clip_seconds, image_size=size)
    with NetworkRig(
        sim,
        force_sensor=force_sensor,
        can_channel=channel,
        size=size,
        dvrk_version=dvrk_version,
        dvrk_packed=packed,
    ) as rig:
        text = rig_toml(
            rig.rig_config,
            f"Fakes of simulated clip {clip} (seed {seed}), each on its own endpoint.\n"
            f"Record: acq record --rig FILE --clip {clip} --out sessions/",
        )
        if write_rig is not None:
            partial = write_rig.with_name(write_rig.name + ".tmp")
            partial.write_text(text, encoding="utf-8")
            partial.replace(write_rig)  # a reader never sees half a file
            print(f"wrote {write_rig}", flush=True)
        else:
            print(text, flush=True)
        print("fake rig running; Ctrl-C to stop", flush=True)
        _wait(duration_s)
    print("stopped")


def register(app: typer.Typer) -> None:
    """Add ``fake`` to ``app``."""
    app.command("fake")(fake)
