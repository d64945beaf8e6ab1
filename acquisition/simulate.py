"""Writing simulated clips as session files, laid out exactly as live recordings.

``write_simulated_session`` turns one ``SimulatedClip`` into a contract-1 MCAP file through the
same ``SessionWriter`` the live recorder uses: every stream stamped with its simulated host
receive time, written in receive order, plus the ``simulation`` metadata (ground truth) and the
true contact wrench on ``/simulation/contact_wrench``. ``simulate_sessions`` runs a preset of
clips over a process pool.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acquisition.encoding import encode_image
from acquisition.errors import AcquisitionError, SessionExistsError
from acquisition.sim.clip import SimulatedClip
from acquisition.writer import SessionWriter, partial_path, software_version
from schemas import topics
from schemas.conditions import ClipName, Configuration, Material, Tool
from schemas.session import DeviceInfo, SessionInfo

#: How many clips of each condition the paper preset writes (what the paper manifest needs).
PAPER_PRESET: tuple[tuple[Configuration, Material, Tool, int], ...] = (
    (Configuration.C, Material.M1, Tool.T1, 8),
    (Configuration.L2, Material.M1, Tool.T1, 8),
    (Configuration.R2, Material.M1, Tool.T1, 8),
    (Configuration.Z2, Material.M1, Tool.T1, 4),
    (Configuration.L1, Material.M1, Tool.T1, 2),
    (Configuration.L3, Material.M1, Tool.T1, 2),
    (Configuration.R1, Material.M1, Tool.T1, 2),
    (Configuration.R3, Material.M1, Tool.T1, 2),
    (Configuration.C, Material.M2, Tool.T1, 2),
    (Configuration.C, Material.M1, Tool.T2, 2),
    (Configuration.Z1, Material.M1, Tool.T1, 1),
    (Configuration.Z3, Material.M1, Tool.T1, 1),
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


def _dumps(obj: object) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def _vec(a: np.ndarray) -> list[list[float]]:
    rows: list[list[float]] = a.tolist()
    return rows


def _force_messages(clip: SimulatedClip) -> Iterator[bytes]:
    f = clip.force
    for t_dev, seq, force, torque, status, k in zip(
        f.device_time_s.tolist(),
        f.ft_sequence.tolist(),
        _vec(f.force_n),
        _vec(f.torque_nm),
        f.status.tolist(),
        range(1, len(f.t_s) + 1),
        strict=True,
    ):
        yield _dumps(
            {
                "frame_id": "sensor",
                "device_time_s": t_dev,
                "force_n": force,
                "torque_nm": torque,
                "rdt_sequence": k,
                "ft_sequence": seq,
                "status": status,
            }
        )


def _contact_messages(clip: SimulatedClip) -> Iterator[bytes]:
    c = clip.contact
    for force, torque in zip(_vec(c.force_n), _vec(c.torque_nm), strict=True):
        yield _dumps(
            {"frame_id": "sensor", "device_time_s": None, "force_n": force, "torque_nm": torque}
        )


def _joint_messages(
    t_dev: np.ndarray, names: Sequence[str], pos: np.ndarray, vel: np.ndarray, eff: np.ndarray
) -> Iterator[bytes]:
    if pos.ndim == 1:
        pos, vel, eff = pos[:, None], vel[:, None], eff[:, None]
    name_list = list(names)
    for t, p, v, e in zip(t_dev.tolist(), _vec(pos), _vec(vel), _vec(eff), strict=True):
        yield _dumps(
            {
                "device_time_s": t,
                "name": name_list,
                "position": p,
                "velocity": v,
                "effort": e,
                "valid": True,
            }
        )


def _psm_messages(clip: SimulatedClip) -> dict[str, Iterator[bytes]]:
    p = clip.psm
    t = p.device_time_s
    arm, jaw = topics.PSM_JOINT_NAMES, topics.JAW_JOINT_NAMES

    def pose() -> Iterator[bytes]:
        for td, pos, quat in zip(
            t.tolist(), _vec(p.tip_position_m), _vec(p.tip_orientation_xyzw), strict=True
        ):
            yield _dumps(
                {
                    "device_time_s": td,
                    "position_m": pos,
                    "orientation_xyzw": quat,
                    "reference_frame": "PSM2_base",
                    "moving_frame": "PSM2",
                    "valid": True,
                }
            )

    def twist() -> Iterator[bytes]:
        for td, lin, ang in zip(
            t.tolist(), _vec(p.twist_linear_mps), _vec(p.twist_angular_radps), strict=True
        ):
            yield _dumps(
                {"device_time_s": td, "linear_mps": lin, "angular_radps": ang, "valid": True}
            )

    def wrench() -> Iterator[bytes]:
        for td, w in zip(t.tolist(), _vec(p.wrench_estimate), strict=True):
            yield _dumps(
                {"frame_id": "body", "device_time_s": td, "force_n": w[:3], "torque_nm": w[3:]}
            )

    def jacobian() -> Iterator[bytes]:
        flat = p.jacobian.reshape(len(t), 36)
        for td, j in zip(t.tolist(), _vec(flat), strict=True):
            yield _dumps({"device_time_s": td, "rows": 6, "cols": 6, "data": j, "valid": True})

    return {
        topics.PSM_MEASURED_JS: _joint_messages(
            t, arm, p.measured_position, p.measured_velocity, p.measured_effort
        ),
        topics.PSM_SETPOINT_JS: _joint_messages(
            t, arm, p.setpoint_position, p.setpoint_velocity, p.setpoint_effort
        ),
        topics.JAW_MEASURED_JS: _joint_messages(
            t, jaw, p.jaw_measured_position, p.jaw_measured_velocity, p.jaw_measured_effort
        ),
        topics.JAW_SETPOINT_JS: _joint_messages(
            t, jaw, p.jaw_setpoint_position, p.jaw_setpoint_velocity, p.jaw_setpoint_effort
        ),
        topics.PSM_MEASURED_CP: pose(),
        topics.PSM_MEASURED_CV: twist(),
        topics.PSM_MEASURED_CF: wrench(),
        topics.PSM_JACOBIAN: jacobian(),
    }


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
        topics.FORCE: (clip.force.host_receive_ns, _force_messages(clip)),
        topics.SIM_CONTACT: (
            clip.truth.start_time_ns + np.round(clip.contact.t_s * 1e9).astype(np.int64),
            _contact_messages(clip),
        ),
        topics.CAMERA_IMAGE: (clip.camera.host_receive_ns, None),
    }
    for topic, msgs in _psm_messages(clip).items():
        streams[topic] = (clip.psm.host_receive_ns, msgs)
    names = list(streams)
    times = np.concatenate([streams[n][0] for n in names])
    which = np.concatenate([np.full(len(streams[n][0]), k) for k, n in enumerate(names)])
    order = np.argsort(times, kind="stable")
    cam = clip.camera
    height, width = clip.geometry.image_height, clip.geometry.image_width
    render_s = encode_s = 0.0
    frames = 0
    seq = {n: 0 for n in names}
    with SessionWriter(path, info) as writer:
        writer.add_simulation_truth(clip.truth)
        writer.add_attachment(
            "simulation.json",
            clip.truth.model_dump_json(indent=2).encode(),
            "application/json",
            time_ns=clip.truth.start_time_ns,
        )
        for log_ns, k in zip(times[order].tolist(), which[order].tolist(), strict=True):
            topic = names[k]
            i = seq[topic]
            seq[topic] = i + 1
            if topic == topics.CAMERA_IMAGE:
                r0 = now()
                image = clip.render(i)
                r1 = now()
                data = encode_image(image, encoding)
                r2 = now()
                render_s += r1 - r0
                encode_s += r2 - r1
                frame_index = int(cam.frame_index[i])
                writer.write_image(topic, data, encoding, log_ns, sequence=frame_index)
                frame_info = {
                    "frame_index": frame_index,
                    "device_time_s": float(cam.device_time_s[i]),
                    "width": width,
                    "height": height,
                    "encoding": encoding,
                    "dropped_before": 0,
                }
                writer.write_json(
                    topics.CAMERA_FRAME_INFO, _dumps(frame_info), log_ns, sequence=frame_index
                )
                frames += 1
            else:
                gen = streams[topic][1]
                if gen is None:  # pragma: no cover - only the camera has no generator
                    continue
                writer.write_json(topic, next(gen), log_ns, sequence=i)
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


def run_job(job: SimulateJob) -> WriteStats:
    """Simulate and write one clip (the unit of work of a worker process)."""
    from acquisition.sim import simulate_clip

    name = ClipName.parse(job.clip)
    clip = simulate_clip(name, seed=job.seed, clip_seconds=job.clip_seconds, image_size=job.size)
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
