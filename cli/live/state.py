"""The robot state at a camera frame's instant, from the samples received so far (causal).

The live counterpart of curation's alignment (``dataset.align.align_clip``): each device's
clock is mapped onto the host clock by a running lower-envelope fit of its (device time,
receive time) pairs (``schemas.clockfit``, the fit curation makes on the whole clip), its
known constant latency (``SessionInfo.latency_s``) is subtracted, and every PSM stream is read
at the frame's mapped instant: linearly interpolated between the two samples around it
(quaternions normalised-lerped along the shorter arc), or, when no sample after that instant
has arrived yet, the latest one held. The 54 features are assembled by the function curation
uses (``dataset.features.assemble_state``), so offline and live rows agree up to what the
causal reading explains: curation low-pass filters each stream (zero phase) before
interpolating and fits each clock on the whole clip.

Times are host seconds since the session start (``SessionInfo.start_time_ns``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from acquisition.drivers.base import Frame, Sample
from dataset.features import assemble_state, joints_with_jaw
from schemas import topics
from schemas.ati import RDT_STATUS_ERROR_BIT
from schemas.clockfit import RunningClockFit
from schemas.messages import JointState, Message, PoseSample, TwistSample, WrenchSample
from schemas.session import SessionInfo

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

#: Samples kept per stream (s at 200 Hz: 2.5 s; the force sensor keeps 0.5 s at 1 kHz).
HISTORY = 512

_ARM = len(topics.PSM_JOINT_NAMES)
_JAW = len(topics.JAW_JOINT_NAMES)


def _fixed(values: list[float], width: int) -> list[float]:
    """``values`` cut or zero-padded to ``width`` (a field the source never sends is 0, as
    curation fills it)."""
    out = list(values[:width])
    return out + [0.0] * (width - len(out))


def _joint_row(width: int) -> Callable[[Message], list[float] | None]:
    def row(m: Message) -> list[float] | None:
        if not isinstance(m, JointState) or not m.valid:
            return None
        return _fixed(m.position, width) + _fixed(m.velocity, width) + _fixed(m.effort, width)

    return row


def _pose_row(m: Message) -> list[float] | None:
    if not isinstance(m, PoseSample) or not m.valid:
        return None
    return [*m.position_m, *m.orientation_xyzw]


def _twist_row(m: Message) -> list[float] | None:
    if not isinstance(m, TwistSample) or not m.valid:
        return None
    return [*m.linear_mps, *m.angular_radps]


def _wrench_row(m: Message) -> list[float] | None:
    if not isinstance(m, WrenchSample):
        return None
    return [*m.force_n, *m.torque_nm]


def _sensor_row(m: Message) -> list[float] | None:
    if not isinstance(m, WrenchSample):
        return None
    if m.status is not None and m.status >= 0 and m.status & RDT_STATUS_ERROR_BIT:
        return None
    return list(m.force_n)


#: The PSM streams the state is read from, and how a message becomes a row of numbers.
PSM_ROWS: dict[str, Callable[[Message], list[float] | None]] = {
    topics.PSM_MEASURED_JS: _joint_row(_ARM),
    topics.PSM_SETPOINT_JS: _joint_row(_ARM),
    topics.JAW_MEASURED_JS: _joint_row(_JAW),
    topics.JAW_SETPOINT_JS: _joint_row(_JAW),
    topics.PSM_MEASURED_CP: _pose_row,
    topics.PSM_MEASURED_CV: _twist_row,
    topics.PSM_MEASURED_CF: _wrench_row,
}


@dataclass
class _Stream:
    """One stream's recent samples: device time (None: none sent), receive time, values."""

    device: str
    quaternion_at: int | None = None
    """Column where a quaternion x y z w starts (interpolated on the sphere)."""

    def __post_init__(self) -> None:
        self.samples: deque[tuple[float | None, float, list[float]]] = deque(maxlen=HISTORY)


class LiveState:
    """Samples in, the state (54,) at a frame's instant out; see the module docstring."""

    def __init__(self, info: SessionInfo) -> None:
        self.start_ns = info.start_time_ns
        self.clip = info.clip.name
        self.latency_s = {
            d: float(info.latency_s.get(d, 0.0)) for d in ("force_sensor", "psm", "camera")
        }
        self.fits = {d: RunningClockFit() for d in ("force_sensor", "psm", "camera")}
        self.streams = {t: _Stream("psm") for t in PSM_ROWS}
        self.streams[topics.PSM_MEASURED_CP].quaternion_at = 3
        self.sensor = _Stream("force_sensor")

    # -- input ------------------------------------------------------------------------------
    def _recv_s(self, host_time_ns: int) -> float:
        return (host_time_ns - self.start_ns) / 1e9

    def add_sample(self, sample: Sample) -> None:
        """Take one received sample (streams the state does not use are ignored)."""
        topic = sample.topic
        recv = self._recv_s(sample.host_time_ns)
        device_s = getattr(sample.message, "device_time_s", None)
        if topic == topics.FORCE:
            row = _sensor_row(sample.message)
            if device_s is not None:
                self.fits["force_sensor"].add(device_s, recv)
            if row is not None:
                self.sensor.samples.append((device_s, recv, row))
            return
        make_row = PSM_ROWS.get(topic)
        if make_row is None:
            return
        if topic == topics.PSM_MEASURED_JS and device_s is not None:
            self.fits["psm"].add(device_s, recv)  # curation fits the PSM clock on measured_js
        row = make_row(sample.message)
        if row is not None:
            self.streams[topic].samples.append((device_s, recv, row))

    def frame_time_s(self, frame: Frame) -> float:
        """The frame's instant on the host clock (s since the session start, latency removed);
        adds its (device time, arrival) pair to the camera's clock fit first."""
        recv = self._recv_s(frame.host_time_ns)
        fit = self.fits["camera"]
        if frame.device_time_s is None:
            return recv - self.latency_s["camera"]
        fit.add(frame.device_time_s, recv)
        return fit.to_host_s(frame.device_time_s) - self.latency_s["camera"]

    # -- reading ----------------------------------------------------------------------------
    def _host_s(self, stream: _Stream, device_s: float | None, recv: float) -> float:
        fit = self.fits[stream.device]
        if device_s is None or not fit.ready:
            return recv  # receive time, as curation reads a stream without device times
        return fit.to_host_s(device_s) - self.latency_s[stream.device]

    def covered(self, t_s: float) -> bool:
        """Whether every PSM stream has a sample at or after ``t_s`` (no need to wait)."""
        for s in self.streams.values():
            if not s.samples:
                return False
            d, r, _ = s.samples[-1]
            if self._host_s(s, d, r) < t_s:
                return False
        return True

    def _at(self, s: _Stream, t_s: float) -> tuple[F64 | None, bool]:
        """(values at t_s, held): interpolated between the samples around ``t_s``, or the
        nearest end sample held when ``t_s`` lies outside what has arrived."""
        if not s.samples:
            return None, True
        after: tuple[float, list[float]] | None = None
        for d, r, row in reversed(s.samples):
            t = self._host_s(s, d, r)
            if t <= t_s:
                if after is None:
                    return np.asarray(row, np.float64), True
                t1, row1 = after
                w = (t_s - t) / (t1 - t) if t1 > t else 1.0
                return _blend(np.asarray(row), np.asarray(row1), w, s.quaternion_at), False
            after = (t, row)
        if after is None:
            return None, True
        return np.asarray(after[1], np.float64), True  # before the oldest kept: nearest

    def state_at(self, t_s: float) -> tuple[F32, bool]:
        """(state (54,) float32, held): the 54 features at host instant ``t_s``; ``held`` when
        some PSM stream had no sample after ``t_s`` yet. Missing streams read as zeros."""
        values: dict[str, F64] = {}
        held = False
        for topic, s in self.streams.items():
            v, h = self._at(s, t_s)
            held |= h
            width = _width(topic)
            values[topic] = v if v is not None else np.zeros(width)
        mjs = values[topics.PSM_MEASURED_JS][None]
        sjs = values[topics.PSM_SETPOINT_JS][None]
        jm = values[topics.JAW_MEASURED_JS][None]
        js = values[topics.JAW_SETPOINT_JS][None]
        cp = values[topics.PSM_MEASURED_CP][None]
        cv = values[topics.PSM_MEASURED_CV][None]
        cf = values[topics.PSM_MEASURED_CF][None]
        a, j = _ARM, _JAW
        state = assemble_state(
            {
                "position": cp[:, :3],
                "orientation": cp[:, 3:7],
                "linear_velocity": cv[:, :3],
                "angular_velocity": cv[:, 3:6],
                "joint_position": joints_with_jaw(mjs[:, :a], jm[:, :j]),
                "joint_velocity": joints_with_jaw(mjs[:, a : 2 * a], jm[:, j : 2 * j]),
                "joint_effort": joints_with_jaw(mjs[:, 2 * a :], jm[:, 2 * j :]),
                "joint_position_desired": joints_with_jaw(sjs[:, :a], js[:, :j]),
                "joint_effort_desired": joints_with_jaw(sjs[:, 2 * a :], js[:, 2 * j :]),
                "psm_force": cf[:, :3],
                "psm_torque": cf[:, 3:6],
            },
            clip=self.clip,
        )
        return np.nan_to_num(state[0]), held

    def sensor_at(self, t_s: float) -> F32 | None:
        """The force sensor's reading (3,) N at ``t_s``, if it has sent any."""
        v, _ = self._at(self.sensor, t_s)
        return None if v is None else v.astype(np.float32)


def _width(topic: str) -> int:
    if topic in (topics.PSM_MEASURED_JS, topics.PSM_SETPOINT_JS):
        return 3 * _ARM
    if topic in (topics.JAW_MEASURED_JS, topics.JAW_SETPOINT_JS):
        return 3 * _JAW
    return 7 if topic == topics.PSM_MEASURED_CP else 6


def _blend(a: F64, b: F64, w: float, quaternion_at: int | None) -> F64:
    """Linear blend ``a + w (b - a)``; a quaternion's 4 columns by normalised lerp on the
    shorter arc (within a 5 ms step, indistinguishable from slerp)."""
    out = a + w * (b - a)
    if quaternion_at is not None:
        q0 = a[quaternion_at : quaternion_at + 4]
        q1 = b[quaternion_at : quaternion_at + 4]
        if float(np.dot(q0, q1)) < 0.0:
            q1 = -q1
        q = q0 + w * (q1 - q0)
        n = float(np.linalg.norm(q))
        out[quaternion_at : quaternion_at + 4] = q / n if n > 0 else q0
    return out
