"""The columnar arrays ``SessionReader.read_arrays`` returns: one dataclass per kind of stream.

Every array is in log-time order. ``log_time_ns`` is the MCAP log time, the host receive time in
UNIX ns; ``device_time_s`` is the device's own clock, unaligned (NaN where a message has none).
Frames are named per stream in ``schemas/messages.py`` (sensor frame, body frame, PSM base frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
BoolArr = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class WrenchArrays:
    """A wrench topic: force N and torque N·m in the message's frame (sensor or body).

    ``rdt_sequence``, ``ft_sequence`` and ``status`` are -1 where the message has none.
    """

    log_time_ns: I64
    device_time_s: F64
    force_n: F64  # (n, 3)
    torque_nm: F64  # (n, 3)
    rdt_sequence: I64
    ft_sequence: I64
    status: I64
    frame_id: str = ""


@dataclass(frozen=True)
class JointArrays:
    """A joint-state topic: (n, k) positions (rad or m), velocities, efforts; NaN where empty."""

    log_time_ns: I64
    device_time_s: F64
    position: F64
    velocity: F64
    effort: F64
    valid: BoolArr
    names: tuple[str, ...] = ()


@dataclass(frozen=True)
class PoseArrays:
    """Tool-tip pose, PSM base frame: position m (n, 3), quaternion x y z w (n, 4)."""

    log_time_ns: I64
    device_time_s: F64
    position_m: F64
    orientation_xyzw: F64
    valid: BoolArr


@dataclass(frozen=True)
class TwistArrays:
    """Body-frame twist: linear m/s (n, 3), angular rad/s (n, 3)."""

    log_time_ns: I64
    device_time_s: F64
    linear_mps: F64
    angular_radps: F64
    valid: BoolArr


@dataclass(frozen=True)
class JacobianArrays:
    """Body Jacobians (n, 6, 6), linear rows first."""

    log_time_ns: I64
    device_time_s: F64
    data: F64
    valid: BoolArr


@dataclass(frozen=True)
class CameraArrays:
    """Camera frames in log-time order, with their ``FrameInfo`` bookkeeping.

    ``images`` holds each frame's encoded bytes as recorded (PNG or JPEG, see ``formats``), or
    is empty when read with ``images=False``. Frames without a ``FrameInfo`` get their MCAP
    sequence as ``frame_index``, NaN ``device_time_s``, and -1 ``width``/``height``.
    """

    log_time_ns: I64
    frame_index: I64
    device_time_s: F64
    dropped_before: I64
    formats: list[str]
    images: list[bytes]
    width: I64
    height: I64


@dataclass(frozen=True)
class SessionArrays:
    """Every stream curation needs, as numpy arrays, each in log-time order."""

    force: WrenchArrays
    contact: WrenchArrays | None
    psm_wrench: WrenchArrays
    measured_js: JointArrays
    setpoint_js: JointArrays
    jaw_measured_js: JointArrays
    jaw_setpoint_js: JointArrays
    pose: PoseArrays
    twist: TwistArrays
    jacobian: JacobianArrays
    camera: CameraArrays

    @property
    def message_count(self) -> int:
        """Messages these arrays were built from (frames counted once per channel)."""
        n = 0
        for arr in (
            self.force,
            self.contact,
            self.psm_wrench,
            self.measured_js,
            self.setpoint_js,
            self.jaw_measured_js,
            self.jaw_setpoint_js,
            self.pose,
            self.twist,
            self.jacobian,
        ):
            if arr is not None:
                n += len(arr.log_time_ns)
        return n + 2 * len(self.camera.log_time_ns)
