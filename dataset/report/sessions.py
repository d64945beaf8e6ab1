"""What the reports take from session files, read through the one session reader.

This module is the only place the report package touches session files, so a move of the reader
changes one import here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from dataset.errors import DatasetError
from schemas import topics as tp
from schemas.session import SessionInfo
from sessions.decode import decode_image
from sessions.reader import SessionReader
from sessions.salvage import SalvageReport

U8 = npt.NDArray[np.uint8]
I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Frame:
    """One camera frame: its position in the file, time from the session start, RGB pixels."""

    position: int
    time_s: float
    rgb: U8


@dataclass(frozen=True)
class SessionView:
    """A session as the session report shows it (times in s from the first message)."""

    path: Path
    size_bytes: int
    info: SessionInfo
    salvage: SalvageReport | None
    start_ns: int
    log_times_s: dict[str, F64]
    """Per topic, every message's host receive time, sorted."""
    force_t_s: F64
    force_n: F64
    """Force sensor (n, 3), N, sensor frame; empty when the topic is missing."""
    psm_force_t_s: F64
    psm_force_n: F64
    """The dVRK's wrench estimate, force (n, 3), N, body frame; empty when missing."""
    frames: list[Frame]
    problems: list[str]
    """What could not be read (the rest of the report still shows)."""


def _decode(data: bytes) -> U8 | None:
    _fmt, payload, _ts = decode_image(data)
    img = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return None
    return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def _frames(reader: SessionReader, fractions: Sequence[float], start_ns: int) -> list[Frame]:
    summary = reader.topics.get(tp.CAMERA_IMAGE)
    if summary is None or summary.count == 0:
        return []
    n = summary.count
    wanted = sorted({min(n - 1, max(0, round(f * (n - 1)))) for f in fractions})
    out: list[Frame] = []
    for i, raw in enumerate(reader.iter_raw([tp.CAMERA_IMAGE])):
        if i > wanted[-1]:
            break
        if i in wanted:
            rgb = _decode(raw.data)
            if rgb is not None:
                out.append(Frame(i, (raw.log_time_ns - start_ns) / 1e9, rgb))
    return out


def session_frames(path: Path, fractions: Sequence[float]) -> tuple[SessionInfo, list[Frame]]:
    """The session's info and its camera frames at ``fractions`` (0..1) of the frame count."""
    with SessionReader(path) as reader:
        starts = [t.first_log_time_ns for t in reader.topics.values() if t.first_log_time_ns]
        return reader.info, _frames(reader, fractions, min(starts, default=0))


def read_session_view(path: Path, fractions: Sequence[float]) -> SessionView:
    """Read what the session report needs in a few passes (a damaged file is salvaged)."""
    problems: list[str] = []
    with SessionReader(path) as reader:
        by_topic: dict[str, list[int]] = {}
        for msg in reader.iter_raw():
            by_topic.setdefault(msg.topic, []).append(msg.log_time_ns)
        start = min((v[0] for v in by_topic.values() if v), default=0)
        times = {
            t: (np.sort(np.asarray(v, np.int64)) - start) / 1e9 for t, v in sorted(by_topic.items())
        }
        empty = np.zeros((0, 3))
        force_t, force, psm_t, psm = np.zeros(0), empty, np.zeros(0), empty
        try:
            arrays = reader.read_arrays(images=False)
        except DatasetError as exc:
            problems.append(f"streams not read: {exc}")
        else:
            force_t = (arrays.force.log_time_ns - start) / 1e9
            force = arrays.force.force_n
            psm_t = (arrays.psm_wrench.log_time_ns - start) / 1e9
            psm = arrays.psm_wrench.force_n
        frames = _frames(reader, fractions, start)
        return SessionView(
            path=Path(path),
            size_bytes=Path(path).stat().st_size,
            info=reader.info,
            salvage=reader.salvage,
            start_ns=start,
            log_times_s=times,
            force_t_s=force_t,
            force_n=force,
            psm_force_t_s=psm_t,
            psm_force_n=psm,
            frames=frames,
            problems=problems,
        )
