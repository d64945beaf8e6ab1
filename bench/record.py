"""Benchmark of the live recorder (``acq record --simulated``) on the simulated rig.

1. The whole rig at nominal rates (Net F/T 1 kHz, dVRK 200 Hz × 8 commands, camera 30 Hz at
   960×540, PNG level 1) for ``--seconds`` (60): per stream expected vs recorded messages, the
   losses the drivers and the recorder counted, and the recorder's CPU use (its threads only:
   readers, encoders, writer; the camera fake renders inside the camera reader, so its
   rendering is included and measured separately as part of the floor). The Net F/T and dVRK
   fakes run in a child process, as ``acq record --simulated`` runs them.
2. The Net F/T alone at 7 kHz for ``--netft-seconds`` (30): expected vs recorded and the
   recorder's CPU time per message.

Floors measured in the same run: the CPU cost of writing one force message straight through the
session writer (serialise + compress + write, no threads, no sockets), and of rendering plus
PNG-encoding one frame. Ratios against them say what the live machinery adds. The recorder's
CPU beyond image encoding is its threads' CPU less the encoders' and less the rendering the
camera fake does inside the camera reader (the render floor × frames recorded); the goal for
the nominal rig is at most 0.2 core and 40 us per non-image message.

Also the PNG encoder the recorder uses (ISA-L's deflate, ``Up`` filter) against OpenCV's with
zlib's Huffman-only and RLE strategies on the same simulated frames: CPU per frame and bytes,
all lossless.
Run: ``nice .venv/bin/python bench/record.py [--seconds 60] [--netft-seconds 30]``.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psutil

from acquisition.clock import HostClock
from acquisition.drivers.netft import NetFTDriver
from acquisition.encoding import encode_image
from acquisition.fakes.netft import FakeNetFT
from acquisition.fakes.rig import SimulatedRig, simulated_rig_config
from acquisition.fakes.wrench_sources import sine_source
from acquisition.recorder import record_session
from acquisition.sim import SimulatedClip, simulate_clip
from schemas import topics
from schemas.conditions import ClipName
from schemas.messages import WrenchSample
from sessions.writer import SessionWriter

CLIP = ClipName.parse("C_M1_T1_01")


class ThreadCpu:
    """Samples per-thread CPU time of this process, to sum the recorder's threads."""

    def __init__(self) -> None:
        self._proc = psutil.Process()
        self._cpu: dict[int, float] = {}
        self._names: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-cpu")

    def _sample(self) -> None:
        for t in threading.enumerate():
            if t.native_id is not None:
                self._names[t.native_id] = t.name
        for th in self._proc.threads():
            self._cpu[th.id] = th.user_time + th.system_time

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            self._sample()

    def __enter__(self) -> ThreadCpu:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def cpu_s(self, prefix: str) -> float:
        """CPU seconds of the threads whose name starts with ``prefix``."""
        return sum(c for tid, c in self._cpu.items() if self._names.get(tid, "").startswith(prefix))


def writer_floor_s(n: int = 20000) -> float:
    """CPU seconds per force message written straight through ``SessionWriter``."""
    from schemas.session import CropBox, Pose, RigGeometry, SessionInfo

    geometry = RigGeometry(
        camera_pose=Pose(position_m=[0, 0, 0.2], orientation_xyzw=[1, 0, 0, 0]),
        image_width=160,
        image_height=90,
        robot_base_offset_m=[0, 0, 0],
        stage_drop_m=0.0,
        tissue_crop_box=CropBox(x=0, y=0, width=10, height=10),
    )
    info = SessionInfo(clip=CLIP, start_time_ns=0, rig=geometry, software_version="bench")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.thread_time()
        with SessionWriter(Path(tmp) / "floor.mcap", info) as w:
            for i in range(n):
                msg = WrenchSample(
                    frame_id="sensor",
                    device_time_s=i * 1e-3,
                    force_n=[0.1 * i, 0.2, 0.3],
                    torque_nm=[0.01, 0.02, 0.03],
                    rdt_sequence=i,
                    ft_sequence=i,
                    status=0,
                )
                w.write(topics.FORCE, msg, 1_000_000_000 + i * 1_000_000, i)
            w.finish()
        return (time.thread_time() - t0) / n


def frame_floor_s(clip: SimulatedClip, encoding: str, n: int = 30) -> tuple[float, float]:
    """(render s, encode s) per frame (PNG level 1 or JPEG q95), CPU time, this thread."""
    t0 = time.thread_time()
    images = [clip.render(i) for i in range(n)]
    t1 = time.thread_time()
    for image in images:
        encode_image(image, "jpeg" if encoding == "jpeg" else "png", 1)
    t2 = time.thread_time()
    return (t1 - t0) / n, (t2 - t1) / n


def png_strategies(clip: SimulatedClip, n: int = 20) -> None:
    """CPU per frame and bytes of the PNG encoders on the clip's frames (all lossless): the
    project's (ISA-L's deflate) beside OpenCV's with zlib's Huffman-only and RLE strategies."""
    import cv2
    import numpy as np

    from acquisition.encoding import png_params

    images = [clip.render(i) for i in range(n)]
    rle = list(png_params(1))
    rle[rle.index(cv2.IMWRITE_PNG_STRATEGY) + 1] = cv2.IMWRITE_PNG_STRATEGY_RLE

    def opencv(params: list[int]) -> Callable[[Any], bytes]:
        return lambda im: bytes(cv2.imencode(".png", im, params)[1])

    encoders: dict[str, Callable[[Any], bytes]] = {
        "isa-l level 1 (used)": lambda im: encode_image(im, "png", 1),
        "opencv huffman-only": opencv(png_params(1)),
        "opencv rle": opencv(rle),
    }
    figures: dict[str, tuple[float, float]] = {}
    for name, encode in encoders.items():
        t0 = time.thread_time()
        sizes = [len(encode(im)) for im in images]
        dt = (time.thread_time() - t0) / n
        back = cv2.imdecode(np.frombuffer(encode(images[0]), np.uint8), cv2.IMREAD_COLOR)
        assert np.array_equal(back, images[0]), name
        figures[name] = (dt, sum(sizes) / n)
    base_t, base_b = figures["isa-l level 1 (used)"]
    print(f"   PNG encoders on {n} simulated 960x540 frames (Up filter, lossless):")
    for name, (dt, size) in figures.items():
        print(
            f"     {name:22s} {1e3 * dt:6.2f} ms/frame ({dt / base_t:.2f} x), "
            f"{size / 1e3:7.1f} KB ({size / base_b:.3f} x)"
        )


def whole_rig(seconds: float, floor_msg_s: float, encoding: str = "png") -> None:
    print(f"simulating a {min(seconds, 120):.0f} s clip at 960x540 ...", flush=True)
    clip = simulate_clip(CLIP, seed=0, clip_seconds=min(max(seconds, 1.0), 120.0))
    render_s, encode_s = frame_floor_s(clip, encoding)
    if encoding == "png":
        png_strategies(clip)
    rig = simulated_rig_config()
    camera = rig.camera.model_copy(update={"encoding": encoding})
    rig = rig.model_copy(update={"camera": camera})
    proc = psutil.Process()
    with tempfile.TemporaryDirectory() as tmp:
        with SimulatedRig(
            CLIP, 0, rig, (960, 540), clip=clip, free_ports=True, fakes_process=True
        ) as sim:
            cpu0 = proc.cpu_times()
            wall0 = time.monotonic()
            with ThreadCpu() as threads:
                result = record_session(
                    sim.rig_config,
                    clip=CLIP,
                    out_dir=Path(tmp),
                    duration_s=seconds,
                    geometry=clip.geometry,
                    simulated=True,
                    simulation_truth=sim.truth,
                    handle_signals=False,
                )
            wall = time.monotonic() - wall0
            cpu1 = proc.cpu_times()
        size_mb = result.path.stat().st_size / 1e6
    elapsed = result.elapsed_s
    print(f"\n1. whole simulated rig ({encoding}), {elapsed:.1f} s recorded, file {size_mb:.0f} MB")
    print(f"   {'topic':28s} {'expected':>9s} {'recorded':>9s} {'ratio':>7s}")
    nominal = {spec.topic: spec.rate_hz for spec in topics.TOPICS if spec.required}
    for topic, rate in nominal.items():
        expected = rate * elapsed
        got = result.written.get(topic, 0)
        print(f"   {topic:28s} {expected:9.0f} {got:9d} {got / expected:7.3f}")
    for s in result.streams:
        print(f"   {s.stream}: received {s.received}, rejected {s.rejected}, dropped {s.dropped}")
    for event in result.events[:8]:
        print(f"   event: {event}")
    if len(result.events) > 8:
        print(f"   ... {len(result.events) - 8} more events (silences and resumptions)")
    rec_cpu = threads.cpu_s("recorder-")
    cam_cpu = threads.cpu_s("recorder-reader-camera")
    enc_cpu = threads.cpu_s("recorder-encoder")
    wr_cpu = threads.cpu_s("recorder-writer")
    total = (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)
    msgs = sum(result.written.values())
    frames = result.written.get(topics.CAMERA_IMAGE, 1)
    print(
        f"   recorder threads CPU {rec_cpu:.1f} s over {wall:.1f} s wall = "
        f"{rec_cpu / wall:.2f} cores (whole process incl. fakes {total / wall:.2f} cores)"
    )
    print(
        f"     camera reader (renders in the fake) {cam_cpu:.1f} s, encoders {enc_cpu:.1f} s, "
        f"writer {wr_cpu:.1f} s, other readers {rec_cpu - cam_cpu - enc_cpu - wr_cpu:.1f} s"
    )
    received = {s.stream: s.received for s in result.streams}
    for role in ("force_sensor", "psm"):
        cpu = threads.cpu_s(f"recorder-reader-{role}")
        n = max(received.get(role, 0), 1)
        print(f"       reader {role}: {cpu:.2f} s = {1e6 * cpu / n:.1f} us per message")
    print(
        f"   floor per frame: render {1e3 * render_s:.1f} ms + {encoding} {1e3 * encode_s:.1f} ms; "
        f"recorder per frame (camera reader + encoders) "
        f"{1e3 * (cam_cpu + enc_cpu) / frames:.1f} ms = "
        f"{(cam_cpu + enc_cpu) / frames / (render_s + encode_s):.2f} x floor"
    )
    non_image = msgs - 2 * frames
    per_msg = (rec_cpu - cam_cpu - enc_cpu) / max(non_image, 1)
    print(
        f"   writer + non-camera readers per non-image message {1e6 * per_msg:.1f} us = "
        f"{per_msg / floor_msg_s:.2f} x writer-only floor ({1e6 * floor_msg_s:.1f} us)"
    )
    beyond = rec_cpu - enc_cpu - min(cam_cpu, frames * render_s)
    print(
        f"   recorder CPU beyond image encoding (and the fake's rendering) {beyond:.1f} s = "
        f"{beyond / wall:.2f} cores (goal <= 0.2)"
    )


def netft_alone(seconds: float, floor_msg_s: float, rate_hz: int = 7000) -> None:
    clock = HostClock()
    with (
        tempfile.TemporaryDirectory() as tmp,
        FakeNetFT(sine_source(), rate_hz=rate_hz) as fake,
    ):
        settings = fake.settings(rate_hz=rate_hz)
        driver = NetFTDriver(settings, clock)
        rig = simulated_rig_config().model_copy(update={"force_sensor": settings})
        with ThreadCpu() as threads:
            result = record_session(
                rig,
                clip=CLIP,
                out_dir=Path(tmp),
                duration_s=seconds,
                drivers={"force_sensor": driver},
                clock=clock,
                handle_signals=False,
            )
        sent = fake.records_sent
    got = result.written.get(topics.FORCE, 0)
    s = result.streams[0]
    expected = rate_hz * result.elapsed_s
    cpu = threads.cpu_s("recorder-")
    print(f"\n2. Net F/T alone at {rate_hz} Hz, {result.elapsed_s:.1f} s recorded")
    print(
        f"   expected {expected:.0f} (rate x time), recorded {got} (ratio {got / expected:.4f}); "
        f"fake sent {sent} (it runs on briefly after the recorder stops); "
        f"rejected {s.rejected}, dropped {s.dropped} (RDT sequence gaps)"
    )
    print(
        f"   recorder CPU {cpu:.2f} s = {cpu / result.elapsed_s:.2f} cores; "
        f"{1e6 * cpu / max(got, 1):.1f} us per message = "
        f"{cpu / max(got, 1) / floor_msg_s:.2f} x writer-only floor ({1e6 * floor_msg_s:.1f} us)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--netft-seconds", type=float, default=30.0)
    parser.add_argument("--encoding", choices=["png", "jpeg"], default="png")
    args = parser.parse_args()
    floor = writer_floor_s()
    print(f"floor: SessionWriter alone, {1e6 * floor:.1f} us CPU per force message")
    print(f"load average at start: {' '.join(f'{v:.1f}' for v in psutil.getloadavg())}")
    if args.seconds > 0:
        whole_rig(args.seconds, floor, args.encoding)
    if args.netft_seconds > 0:
        netft_alone(args.netft_seconds, floor)
    print(f"load average at end: {' '.join(f'{v:.1f}' for v in psutil.getloadavg())}")


if __name__ == "__main__":
    main()
