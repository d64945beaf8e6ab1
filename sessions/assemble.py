"""Building the columnar arrays (``sessions.arrays``) from a topic's stored messages.

Each builder takes a topic's messages in log-time order, validates their JSON against the
topic's model (``sessions.decode``, read a field at a time) and stacks the fields into numpy
arrays: NaN for a missing device time, -1 for a missing sequence or status, NaN padding for
joint lists shorter than the widest one (e.g. a setpoint without velocities).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from schemas import topics as tp
from schemas.messages import (
    FrameInfo,
    Jacobian,
    JointState,
    Message,
    PoseSample,
    TwistSample,
    WrenchSample,
)
from sessions.arrays import (
    F64,
    I64,
    CameraArrays,
    JacobianArrays,
    JointArrays,
    PoseArrays,
    SessionArrays,
    TwistArrays,
    WrenchArrays,
)
from sessions.decode import Columns, decode_columns, image_payload
from sessions.errors import SessionFormatError
from sessions.records import ChunkMessage


def _times(msgs: Sequence[ChunkMessage]) -> I64:
    return np.fromiter((m.log_time_ns for m in msgs), dtype=np.int64, count=len(msgs))


def _nan_if_none(values: Iterable[float | None]) -> F64:
    return np.array(list(values), dtype=np.float64)  # None becomes NaN


def _int_or(values: Iterable[int | None], default: int = -1) -> I64:
    return np.array([default if v is None else v for v in values], dtype=np.int64)


def _vec(rows: list[list[float]], width: int) -> F64:
    return np.array(rows, dtype=np.float64).reshape(len(rows), width)


def _ragged(rows: list[list[float]], width: int) -> F64:
    """(n, width) float array; rows shorter than ``width`` (e.g. empty) are NaN-padded."""
    n = len(rows)
    if all(len(r) == width for r in rows):
        return np.array(rows, dtype=np.float64).reshape(n, width)
    out = np.full((n, width), np.nan)
    for i, r in enumerate(rows):
        if r:
            out[i, : len(r)] = r
    return out


def _valid(cols: Columns) -> Any:
    return np.array(cols["valid"], dtype=np.bool_)


class Assembler:
    """The arrays of one file's topics, from their stored messages (``by_topic``)."""

    def __init__(self, path: Path, by_topic: dict[str, list[ChunkMessage]]) -> None:
        self.path = path
        self.by_topic = by_topic

    def _decode(self, topic: str, model: type[Message]) -> tuple[I64, Columns]:
        items = self.by_topic.get(topic, [])
        return _times(items), decode_columns(self.path, topic, model, items)

    def wrench(self, topic: str) -> WrenchArrays:
        """A wrench topic (force sensor, dVRK estimate, simulated contact)."""
        times, c = self._decode(topic, WrenchSample)
        return WrenchArrays(
            log_time_ns=times,
            device_time_s=_nan_if_none(c["device_time_s"]),
            force_n=_vec(c["force_n"], 3),
            torque_nm=_vec(c["torque_nm"], 3),
            rdt_sequence=_int_or(c["rdt_sequence"]),
            ft_sequence=_int_or(c["ft_sequence"]),
            status=_int_or(c["status"]),
            frame_id=str(c.first("frame_id", "")),
        )

    def joints(self, topic: str) -> JointArrays:
        """A joint-state topic (arm or jaw, measured or setpoint)."""
        times, c = self._decode(topic, JointState)
        position = c["position"]
        width = max((len(p) for p in position), default=0)
        return JointArrays(
            log_time_ns=times,
            device_time_s=_nan_if_none(c["device_time_s"]),
            position=_ragged(position, width),
            velocity=_ragged(c["velocity"], width),
            effort=_ragged(c["effort"], width),
            valid=_valid(c),
            names=tuple(c.first("name", ())),
        )

    def pose(self, topic: str) -> PoseArrays:
        """The tool-tip pose topic."""
        times, c = self._decode(topic, PoseSample)
        return PoseArrays(
            log_time_ns=times,
            device_time_s=_nan_if_none(c["device_time_s"]),
            position_m=_vec(c["position_m"], 3),
            orientation_xyzw=_vec(c["orientation_xyzw"], 4),
            valid=_valid(c),
        )

    def twist(self, topic: str) -> TwistArrays:
        """The body-frame twist topic."""
        times, c = self._decode(topic, TwistSample)
        return TwistArrays(
            log_time_ns=times,
            device_time_s=_nan_if_none(c["device_time_s"]),
            linear_mps=_vec(c["linear_mps"], 3),
            angular_radps=_vec(c["angular_radps"], 3),
            valid=_valid(c),
        )

    def jacobian(self, topic: str) -> JacobianArrays:
        """The body Jacobian topic; every message must be 6×6."""
        times, c = self._decode(topic, Jacobian)
        data = c["data"]
        for t, rows, cols, values in zip(times, c["rows"], c["cols"], data, strict=True):
            if rows != 6 or cols != 6 or len(values) != 36:
                raise SessionFormatError(
                    f"{self.path}: topic {topic}, message at log time {t} ns: Jacobian is "
                    f"{rows}x{cols} with {len(values)} values, expected 6x6 (36 values)"
                )
        return JacobianArrays(
            log_time_ns=times,
            device_time_s=_nan_if_none(c["device_time_s"]),
            data=_vec(data, 36).reshape(len(data), 6, 6),
            valid=_valid(c),
        )

    def camera(self, *, images: bool) -> CameraArrays:
        """Camera frames with their ``FrameInfo`` (matched by log time and sequence)."""
        items = self.by_topic.get(tp.CAMERA_IMAGE, [])
        info_items = self.by_topic.get(tp.CAMERA_FRAME_INFO, [])
        _info_times, infos = self._decode(tp.CAMERA_FRAME_INFO, FrameInfo)
        info_index = infos["frame_index"]
        info_device = infos["device_time_s"]
        info_dropped = infos["dropped_before"]
        info_width = infos["width"]
        info_height = infos["height"]
        info_encoding = infos["encoding"]
        by_key: dict[tuple[int, int], int] = {}
        by_seq: dict[int, int] = {}
        for k, it in enumerate(info_items):
            by_key[(it.log_time_ns, it.sequence)] = k
            by_seq.setdefault(it.sequence, k)
        n = len(items)
        frame_index = np.empty(n, dtype=np.int64)
        device_time = np.full(n, np.nan)
        dropped = np.zeros(n, dtype=np.int64)
        width = np.full(n, -1, dtype=np.int64)
        height = np.full(n, -1, dtype=np.int64)
        formats: list[str] = []
        frames: list[bytes] = []
        for i, m in enumerate(items):
            j = by_key.get((m.log_time_ns, m.sequence))
            if j is None:
                j = by_seq.get(m.sequence)
            if j is None:
                frame_index[i] = m.sequence
            else:
                frame_index[i] = info_index[j]
                dt = info_device[j]
                device_time[i] = np.nan if dt is None else dt
                dropped[i] = info_dropped[j]
                width[i] = info_width[j]
                height[i] = info_height[j]
                if not images:
                    formats.append(info_encoding[j])
            if images:
                try:
                    frame = image_payload(m.data)
                except Exception as exc:  # protobuf's DecodeError derives from Exception
                    raise SessionFormatError(
                        f"{self.path}: topic {tp.CAMERA_IMAGE}, message at log time "
                        f"{m.log_time_ns} ns: not a foxglove.CompressedImage ({exc})"
                    ) from exc
                formats.append(frame.format)
                frames.append(bytes(frame.data))
            elif j is None:
                formats.append("")
        return CameraArrays(
            log_time_ns=_times(items),
            frame_index=frame_index,
            device_time_s=device_time,
            dropped_before=dropped,
            formats=formats,
            images=frames,
            width=width,
            height=height,
        )

    def session(self, *, images: bool) -> SessionArrays:
        """Every stream curation needs (the simulated contact only where the file has it)."""
        contact = self.wrench(tp.SIM_CONTACT) if self.by_topic.get(tp.SIM_CONTACT) else None
        return SessionArrays(
            force=self.wrench(tp.FORCE),
            contact=contact,
            psm_wrench=self.wrench(tp.PSM_MEASURED_CF),
            measured_js=self.joints(tp.PSM_MEASURED_JS),
            setpoint_js=self.joints(tp.PSM_SETPOINT_JS),
            jaw_measured_js=self.joints(tp.JAW_MEASURED_JS),
            jaw_setpoint_js=self.joints(tp.JAW_SETPOINT_JS),
            pose=self.pose(tp.PSM_MEASURED_CP),
            twist=self.twist(tp.PSM_MEASURED_CV),
            jacobian=self.jacobian(tp.PSM_JACOBIAN),
            camera=self.camera(images=images),
        )
