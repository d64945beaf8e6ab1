"""``acq fake camera`` and ``acq fake rig``: the simulated clip's camera as a network camera,
and every fake of one clip as its own endpoint, with the rig TOML that records from them."""

from __future__ import annotations

import time
from pathlib import Path

from cli.errors import fail


def _wait(duration_s: float | None) -> None:
    t0 = time.monotonic()
    try:
        while duration_s is None or time.monotonic() - t0 < duration_s:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


def run_camera(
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


def run_rig(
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
