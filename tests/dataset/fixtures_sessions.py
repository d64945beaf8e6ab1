"""Tiny synthetic session files, written with the real ``SessionWriter``, for the reader's,
manifest's and verifier's tests. Values are functions of time so a test can check them."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from schemas import topics as tp
from schemas.conditions import ClipName
from schemas.messages import FrameInfo, Jacobian, JointState, PoseSample, TwistSample, WrenchSample
from schemas.session import ClockTruth, CropBox, Pose, RigGeometry, SessionInfo, SimulationTruth
from sessions.writer import SessionWriter

START_NS = 1_700_000_000_000_000_000
WIDTH, HEIGHT = 32, 24


def session_info(clip: str, *, start_ns: int = START_NS) -> SessionInfo:
    """A valid ``SessionInfo`` for ``clip``."""
    return SessionInfo(
        clip=ClipName.parse(clip),
        operator="tester",
        start_time_ns=start_ns,
        rig=RigGeometry(
            camera_pose=Pose(position_m=[0.0, 0.0, 0.3], orientation_xyzw=[1.0, 0.0, 0.0, 0.0]),
            image_width=WIDTH,
            image_height=HEIGHT,
            robot_base_offset_m=[0.0, 0.0, 0.0],
            stage_drop_m=0.0,
            tissue_crop_box=CropBox(x=4, y=2, width=16, height=16),
        ),
        software_version="test",
        simulated=True,
    )


def force_value(t_s: float) -> list[float]:
    """The synthetic sensor force at ``t_s`` seconds after the start."""
    return [np.sin(t_s), np.cos(t_s), 0.5 * t_s]


def frame_png(index: int) -> bytes:
    """A small PNG whose pixel values encode ``index``."""
    img = np.full((HEIGHT, WIDTH, 3), index % 256, dtype=np.uint8)
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise RuntimeError("png encode failed")
    return bytes(buf)


def write_session(
    directory: Path,
    clip: str = "C_M1_T1_01",
    *,
    seconds: float = 2.0,
    force_hz: float = 1000.0,
    psm_hz: float = 200.0,
    camera_hz: float = 30.0,
    skip_topics: frozenset[str] = frozenset(),
    simulation: bool = True,
    chunk_span_s: float = 0.25,
    extra: dict[str, str] | None = None,
    compression: str = "zstd",
) -> Path:
    """Write ``directory/{clip}.mcap`` with every contract-1 topic; return its path.

    ``compression`` is the writer's for chunks that are not mostly images (``none``: every
    chunk is stored uncompressed, as image chunks of full-size frames are).
    """
    path = directory / f"{clip}.mcap"
    info = session_info(clip)
    streams: list[tuple[int, str, int]] = []  # (log_ns, topic, index)

    def add(topic: str, rate_hz: float, delay_ns: int) -> None:
        if topic in skip_topics:
            return
        n = int(seconds * rate_hz)
        for i in range(n):
            streams.append((START_NS + round(i / rate_hz * 1e9) + delay_ns, topic, i))

    add(tp.FORCE, force_hz, 300_000)
    add(tp.SIM_CONTACT, force_hz, 0)
    for topic in (
        tp.PSM_MEASURED_JS,
        tp.PSM_SETPOINT_JS,
        tp.JAW_MEASURED_JS,
        tp.JAW_SETPOINT_JS,
        tp.PSM_MEASURED_CP,
        tp.PSM_MEASURED_CV,
        tp.PSM_MEASURED_CF,
        tp.PSM_JACOBIAN,
    ):
        add(topic, psm_hz, 1_000_000)
    add(tp.CAMERA_IMAGE, camera_hz, 5_000_000)
    add(tp.DIAGNOSTICS, 1.0, 0)
    streams.sort()
    with SessionWriter(path, info, chunk_span_s=chunk_span_s, compression=compression) as writer:
        if simulation:
            writer.add_simulation_truth(
                SimulationTruth(
                    seed=7,
                    clip_seconds=seconds,
                    start_time_ns=START_NS,
                    clocks={"force_sensor": ClockTruth(offset_s=5.0, drift_ppm=10, delay_mean_s=0)},
                )
            )
        writer.add_attachment("rig.toml", b"[rig]\nname = 'test'\n", "application/toml")
        if extra:
            writer.add_metadata("extra", extra)
        for log_ns, topic, i in streams:
            _write_one(writer, topic, i, log_ns)
        writer.finish()
    return path


def _write_one(writer: SessionWriter, topic: str, i: int, log_ns: int) -> None:
    if topic in (tp.FORCE, tp.SIM_CONTACT):
        t = i / 1000.0
        writer.write(
            topic,
            WrenchSample(
                frame_id="sensor",
                device_time_s=None if topic == tp.SIM_CONTACT else 5.0 + t,
                force_n=force_value(t),
                torque_nm=[0.01 * i, 0.0, -0.01 * i],
                rdt_sequence=i if topic == tp.FORCE else None,
                ft_sequence=10 * i if topic == tp.FORCE else None,
                status=0 if topic == tp.FORCE else None,
            ),
            log_ns,
            i,
        )
    elif topic in (tp.PSM_MEASURED_JS, tp.PSM_SETPOINT_JS):
        names = list(tp.PSM_JOINT_NAMES)
        writer.write(
            topic,
            JointState(
                device_time_s=100.0 + i / 200.0,
                name=names,
                position=[0.001 * i + k for k in range(6)],
                velocity=[] if topic == tp.PSM_SETPOINT_JS else [0.2] * 6,
                effort=[0.5 * k for k in range(6)],
            ),
            log_ns,
            i,
        )
    elif topic in (tp.JAW_MEASURED_JS, tp.JAW_SETPOINT_JS):
        writer.write(
            topic,
            JointState(device_time_s=100.0 + i / 200.0, name=["jaw"], position=[0.3], effort=[0.1]),
            log_ns,
            i,
        )
    elif topic == tp.PSM_MEASURED_CP:
        writer.write(
            topic,
            PoseSample(
                device_time_s=100.0 + i / 200.0,
                position_m=[0.01, 0.02, -0.1 - 1e-5 * i],
                orientation_xyzw=[0.0, 0.0, 0.0, 1.0],
            ),
            log_ns,
            i,
        )
    elif topic == tp.PSM_MEASURED_CV:
        writer.write(
            topic,
            TwistSample(
                device_time_s=100.0 + i / 200.0,
                linear_mps=[0.001, 0.0, 0.0],
                angular_radps=[0.0, 0.0, 0.1],
            ),
            log_ns,
            i,
        )
    elif topic == tp.PSM_MEASURED_CF:
        writer.write(
            topic,
            WrenchSample(
                frame_id="body",
                device_time_s=100.0 + i / 200.0,
                force_n=[0.1, 0.2, 0.3],
                torque_nm=[0.0, 0.0, 0.0],
            ),
            log_ns,
            i,
        )
    elif topic == tp.PSM_JACOBIAN:
        writer.write(
            topic,
            Jacobian(device_time_s=100.0 + i / 200.0, data=[float(k) for k in range(36)]),
            log_ns,
            i,
        )
    elif topic == tp.CAMERA_IMAGE:
        writer.write_image(topic, frame_png(i), "png", log_ns, sequence=i)
        writer.write(
            tp.CAMERA_FRAME_INFO,
            FrameInfo(
                frame_index=i,
                device_time_s=50.0 + i / 30.0,
                width=WIDTH,
                height=HEIGHT,
                encoding="png",
                dropped_before=1 if i == 3 else 0,
            ),
            log_ns,
            i,
        )
    elif topic == tp.DIAGNOSTICS:
        writer.write_json(
            topic,
            json.dumps(
                {"elapsed_s": float(i), "file_size_bytes": 0, "streams": [], "warnings": []}
            ).encode(),
            log_ns,
            i,
        )


def write_stub(directory: Path, clip: str, *, file_name: str | None = None) -> Path:
    """A minimal valid session for ``clip``: metadata and one force sample (for manifests)."""
    path = directory / (file_name or f"{clip}.mcap")
    with SessionWriter(path, session_info(clip)) as writer:
        writer.write(
            tp.FORCE,
            WrenchSample(
                frame_id="sensor", device_time_s=0.0, force_n=[0, 0, 0], torque_nm=[0, 0, 0]
            ),
            START_NS,
        )
        writer.write(
            tp.FORCE,
            WrenchSample(
                frame_id="sensor", device_time_s=1.0, force_n=[0, 0, 0], torque_nm=[0, 0, 0]
            ),
            START_NS + 2_500_000_000,
        )
        writer.finish()
    return path


#: (configuration, material, tool, clips) the paper preset needs, exactly.
PAPER_NEEDS: tuple[tuple[str, str, str, int], ...] = (
    ("C", "M1", "T1", 8),
    ("L2", "M1", "T1", 8),
    ("R2", "M1", "T1", 8),
    ("Z2", "M1", "T1", 4),
    ("L1", "M1", "T1", 2),
    ("L3", "M1", "T1", 2),
    ("R1", "M1", "T1", 2),
    ("R3", "M1", "T1", 2),
    ("C", "M2", "T1", 2),
    ("C", "M1", "T2", 2),
    ("Z1", "M1", "T1", 1),
    ("Z3", "M1", "T1", 1),
)


def paper_clip_names(extra_per_group: int = 0) -> list[str]:
    """Clip names enough for the paper preset (plus ``extra_per_group`` more of each group)."""
    return [
        f"{c}_{m}_{t}_{i:02d}" for c, m, t, n in PAPER_NEEDS for i in range(n + extra_per_group)
    ]
