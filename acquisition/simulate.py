"""Writing simulated clips as session files, laid out exactly as live recordings.

``write_simulated_session`` turns one ``SimulatedClip`` into a contract-1 MCAP file through the
same ``SessionWriter`` the live recorder uses: every stream stamped with its simulated host
receive time, written in receive order, plus the ``simulation`` metadata (ground truth) and the
true contact wrench on ``/simulation/contact_wrench``. ``simulate_sessions`` runs a preset of
clips over a process pool.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import (
    Executor,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    as_completed,
)
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acquisition.encoding import encode_image
from acquisition.errors import AcquisitionError
from acquisition.sim.clip import SimulatedClip
from acquisition.sim.messages import (
    contact_messages,
    force_messages,
    frame_info_message,
    psm_messages,
)
from schemas import topics
from schemas.conditions import ClipName, Configuration, Material, Tool
from schemas.session import DeviceInfo, SessionInfo
from schemas.split_rules import PAPER_RULES
from schemas.version import software_version
from sessions.errors import SessionExistsError
from sessions.files import partial_path
from sessions.writer import SessionWriter

#: How many clips of each condition the paper preset writes: exactly what the paper split rules
#: take, so ``acq manifest --preset paper`` uses every simulated clip.
PAPER_PRESET: tuple[tuple[Configuration, Material, Tool, int], ...] = tuple(
    (c, m, t, n) for (c, m, t), n in PAPER_RULES.clip_counts().items()
)

PRESETS = ("one", "paper")

SIM_DEVICES = {
    "force_sensor": DeviceInfo(
        driver="sim", model="simulated ATI Nano17 (Net F/T)", serial="SIM-FT"
    ),
    "psm": DeviceInfo(driver="sim", model="simulated dVRK PSM2", serial="SIM-PSM"),
    "camera": DeviceInfo(driver="sim", model="simulated left camera", serial="SIM-CAM"),
}


def preset_clips(preset: str) -> list[ClipName]:
    """The clips of a preset, in a stable order (index from 1 within each condition)."""
    if preset == "one":
        return [ClipName.parse("C_M1_T1_01")]
    if preset == "paper":
        return [
            ClipName(configuration=c, material=m, tool=t, index=i)
            for c, m, t, n in PAPER_PRESET
            for i in range(1, n + 1)
        ]
    raise AcquisitionError(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})")


@dataclass(frozen=True)
class WriteStats:
    """What writing one session took."""

    path: Path
    messages: int
    frames: int
    render_s: float
    encode_s: float
    total_s: float


class _FrameMaker:
    """The clip's camera frames, rendered and encoded in order on ``workers`` threads, up to
    ``ahead`` frames before the writer asks for them: OpenCV's drawing and the PNG encoder
    release the GIL, so they run beside the message serialisation and writing of the main
    thread, and one frame's encoding beside the next one's rendering. Yields (encoded bytes,
    render s, encode s) per frame; the bytes are those of rendering and encoding in the main
    thread."""

    def __init__(
        self,
        clip: SimulatedClip,
        encoding: str,
        now: Callable[[], float],
        ahead: int = 12,
        workers: int = 2,
    ) -> None:
        self.clip = clip
        self.encoding = encoding
        self.now = now
        self.ahead = max(1, ahead)
        self.count = len(clip.camera.host_receive_ns)
        self._pool = ThreadPoolExecutor(
            max_workers=max(1, workers), thread_name_prefix="sim-frames"
        )
        self._pending: deque[Future[tuple[bytes, float, float]]] = deque()
        self._first = threading.Event()
        self._next = 0

    def _make(self, i: int) -> tuple[bytes, float, float]:
        if i > 0:
            # The first frame builds the view's static scene and the clip's tool plan, which
            # the others share: wait for it rather than build them twice.
            self._first.wait()
        r0 = self.now()
        try:
            image = self.clip.render(i)
        finally:
            if i == 0:
                self._first.set()
        r1 = self.now()
        data = encode_image(image, self.encoding)
        return data, r1 - r0, self.now() - r1

    def _fill(self) -> None:
        while self._next < self.count and len(self._pending) < self.ahead:
            self._pending.append(self._pool.submit(self._make, self._next))
            self._next += 1

    def __enter__(self) -> _FrameMaker:
        self._fill()
        return self

    def __iter__(self) -> _FrameMaker:
        return self

    def __next__(self) -> tuple[bytes, float, float]:
        if not self._pending:
            raise StopIteration
        got = self._pending.popleft().result()
        self._fill()
        return got

    def __exit__(self, *exc: object) -> None:
        for f in self._pending:
            f.cancel()
        self._pending.clear()
        self._pool.shutdown(wait=True, cancel_futures=True)


def simulated_latencies(clip: SimulatedClip) -> dict[str, float]:
    """The rig's calibrated constant latencies, as a lab would have measured them."""
    delay = clip.truth.parameters.get("camera_exposure_delay_s", 0.0)
    return {"camera": float(delay)}


def write_simulated_session(
    clip: SimulatedClip,
    path: Path,
    *,
    encoding: str = "png",
    operator: str = "simulated operator",
    clock: Callable[[], float] | None = None,
) -> WriteStats:
    """Write ``clip`` to ``path`` (``.partial`` first, renamed when whole)."""
    import time

    now = clock or time.perf_counter
    t0 = now()
    # Frames start first: their threads render and encode while this one sets up.
    with _FrameMaker(clip, encoding, now) as frame_stream:
        info = SessionInfo(
            clip=clip.clip,
            operator=operator,
            notes="simulated session (forcekit simulated rig)",
            start_time_ns=clip.truth.start_time_ns,
            rig=clip.geometry,
            devices=dict(SIM_DEVICES),
            software_version=software_version(),
            simulated=True,
            latency_s=simulated_latencies(clip),
        )
        streams: dict[str, tuple[np.ndarray, Iterator[bytes] | None]] = {
            topics.FORCE: (clip.force.host_receive_ns, force_messages(clip)),
            topics.SIM_CONTACT: (
                clip.truth.start_time_ns + np.round(clip.contact.t_s * 1e9).astype(np.int64),
                contact_messages(clip),
            ),
            topics.CAMERA_IMAGE: (clip.camera.host_receive_ns, None),
        }
        for topic, msgs in psm_messages(clip).items():
            streams[topic] = (clip.psm.host_receive_ns, msgs)
        names = list(streams)
        times = np.concatenate([streams[n][0] for n in names])
        which = np.concatenate([np.full(len(streams[n][0]), k) for k, n in enumerate(names)])
        order = np.argsort(times, kind="stable")
        which = which[order]
        # Each message's place in its own stream: a stream's messages go out in stream order,
        # each at the next of that stream's receive times in time order.
        place = np.empty_like(which)
        for k in range(len(names)):
            mine = which == k
            place[mine] = np.arange(np.count_nonzero(mine))
        gens = [streams[n][1] for n in names]  # None: the camera, whose frames come made
        cam = clip.camera
        render_s = encode_s = 0.0
        frames = 0
        with SessionWriter(path, info) as writer:
            writer.add_simulation_truth(clip.truth)
            writer.add_attachment(
                "simulation.json",
                clip.truth.model_dump_json(indent=2).encode(),
                "application/json",
                time_ns=clip.truth.start_time_ns,
            )
            write_json = writer.write_json
            rows = zip(times[order].tolist(), which.tolist(), place.tolist(), strict=True)
            for log_ns, k, i in rows:
                gen = gens[k]
                if gen is not None:
                    write_json(names[k], next(gen), log_ns, i)
                    continue
                data, r_s, e_s = next(frame_stream)
                render_s += r_s
                encode_s += e_s
                frame_index = int(cam.frame_index[i])
                writer.write_image(names[k], data, encoding, log_ns, sequence=frame_index)
                info_json = frame_info_message(clip, i, encoding)
                write_json(topics.CAMERA_FRAME_INFO, info_json, log_ns, sequence=frame_index)
                frames += 1
            messages = writer.messages_written
            final = writer.finish()
    return WriteStats(final, messages, frames, render_s, encode_s, now() - t0)


@dataclass(frozen=True)
class SimulateJob:
    """One clip to simulate and write."""

    clip: str
    out_dir: str
    seed: int
    clip_seconds: float
    size: tuple[int, int]
    encoding: str


def _build_quietly(build: Callable[..., object], *args: object) -> None:
    """``build(*args)`` for its cache, its errors left to the caller that needs the result (a
    bad image size is refused, with its message, by the simulation)."""
    try:
        build(*args)
    except Exception:  # raised again, and reported, where the result is used
        return


def run_job(job: SimulateJob) -> WriteStats:
    """Simulate and write one clip (the unit of work of a worker process)."""
    from acquisition.sim import simulate_clip
    from acquisition.sim.render_stage import static_scene

    name = ClipName.parse(job.clip)
    # The view's still picture (textures, lit tissue: numpy and OpenCV work that releases the
    # GIL) is built beside the physics, so the first frame does not wait for it.
    still = threading.Thread(
        target=_build_quietly,
        args=(static_scene, name.configuration, name.material, *job.size),
        name="sim-static-scene",
        daemon=True,
    )
    still.start()
    try:
        clip = simulate_clip(
            name, seed=job.seed, clip_seconds=job.clip_seconds, image_size=job.size
        )
    finally:
        still.join()
    return write_simulated_session(
        clip, Path(job.out_dir) / f"{name.name}.mcap", encoding=job.encoding
    )


def plan_jobs(
    clips: Sequence[ClipName],
    out_dir: Path,
    *,
    seed: int,
    clip_seconds: float,
    size: tuple[int, int],
    encoding: str = "png",
) -> list[SimulateJob]:
    """The jobs of a run; refuses if any target (or its ``.partial``) already exists."""
    existing = [
        p
        for c in clips
        for p in (out_dir / f"{c.name}.mcap", partial_path(out_dir / f"{c.name}.mcap"))
        if p.exists()
    ]
    if existing:
        shown = ", ".join(str(p) for p in existing[:3])
        more = f" and {len(existing) - 3} more" if len(existing) > 3 else ""
        raise SessionExistsError(f"not overwriting existing sessions: {shown}{more}")
    out_dir.mkdir(parents=True, exist_ok=True)
    return [SimulateJob(c.name, str(out_dir), seed, clip_seconds, size, encoding) for c in clips]


def simulate_sessions(
    jobs: Sequence[SimulateJob],
    *,
    workers: int = 1,
    on_done: Callable[[WriteStats], None] | None = None,
    executor: Executor | None = None,
) -> list[WriteStats]:
    """Run ``jobs`` (on ``executor`` if given, e.g. a Ray cluster's, else in a process pool
    when ``workers > 1``); results in job order. Jobs carry paths; each writes its own file."""
    results: dict[str, WriteStats] = {}
    if executor is not None:
        futures = {executor.submit(run_job, job): job for job in jobs}
        try:
            for fut in as_completed(futures):
                stats = fut.result()
                results[futures[fut].clip] = stats
                if on_done:
                    on_done(stats)
        finally:
            for fut in futures:
                fut.cancel()
    elif workers <= 1:
        for job in jobs:
            stats = run_job(job)
            results[job.clip] = stats
            if on_done:
                on_done(stats)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_job, job): job for job in jobs}
            for fut in as_completed(futures):
                stats = fut.result()
                results[futures[fut].clip] = stats
                if on_done:
                    on_done(stats)
    return [results[j.clip] for j in jobs]
