"""Typed decoding of the streamer's well-formed datagrams (``msgspec``), in C.

Nearly every datagram a streamer sends is well formed, and checking one in Python (``orjson``
to dicts, then each field's type, length and finiteness, ``dvrk_codec``) costs some 9 us;
``msgspec`` decodes the same bytes straight into typed structs, checking every type on the
way, in about one. So the parser splits a datagram into its commands (``split_commands``),
decodes each known command's payload into its struct and builds the message from it
(``typed_message``). Whatever the structs do not accept as it is (a missing or ill-typed
field, ``NaN`` or numbers out of range, a lenient case such as ``"Valid": 1`` or a ``Name`` list
of the wrong length, a rotation that is not one) raises ``UntypedError``, and the codec decides that
payload with its own checks exactly as before, so the outcome of every payload is unchanged;
a test holds the two paths to the same messages and counts.

``msgspec`` gives numbers as Python ``float`` (JSON integers converted), never ``bool``, and
never a non-finite one (JSON has no literal for them; out-of-range numbers fail to decode),
so messages are built with ``checked_message``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import msgspec

from schemas import topics
from schemas.messages import (
    JointState,
    Message,
    PoseSample,
    TwistSample,
    WrenchSample,
    checked_message,
)
from schemas.rotations import determinant_one, matrix_to_quaternion_one, transposed_times_one

#: A 3×3 matrix is read as a rotation when its determinant lies strictly within this range
#: (the streamer's are 1 to rounding; a reflection, a scaled matrix or garbage is not).
DETERMINANT_RANGE = (0.5, 1.5)


class UntypedError(Exception):
    """The payload is not of the well-formed kind: the codec's own checks decide it."""


class _Joint(msgspec.Struct):
    Position: list[float]
    Velocity: list[float] | None = None
    Effort: list[float] | None = None
    Name: list[str] | None = None
    Timestamp: float | None = None
    Valid: bool = True


class _Frame(msgspec.Struct):
    Rotation: list[list[float]]
    Translation: list[float]


class _Pose(msgspec.Struct):
    Position: _Frame
    Timestamp: float | None = None
    Valid: bool = True
    MovingFrame: str = ""
    ReferenceFrame: str = ""


class _Twist(msgspec.Struct):
    VelocityLinear: list[float]
    VelocityAngular: list[float]
    Timestamp: float | None = None
    Valid: bool = True


class _Orientation(msgspec.Struct):
    Rotation: list[list[float]]


class _State(msgspec.Struct):
    Force: list[float] | None = None
    Position: _Orientation | None = None
    ForceIsValid: bool = True
    PositionIsValid: bool = True
    Timestamp: float | None = None


_COMMANDS = msgspec.json.Decoder(dict[str, msgspec.Raw])
_JOINT = msgspec.json.Decoder(_Joint)
_POSE = msgspec.json.Decoder(_Pose)
_TWIST = msgspec.json.Decoder(_Twist)
_STATE = msgspec.json.Decoder(_State | None)


def split_commands(datagram: bytes) -> dict[str, msgspec.Raw] | None:
    """A datagram's JSON object as command → raw payload bytes; ``None`` if it is not one JSON
    object to this decoder (the codec then decodes it the standard way and decides)."""
    try:
        return _COMMANDS.decode(datagram)
    except (msgspec.DecodeError, UnicodeDecodeError):
        return None


def _rotation(rows: list[list[float]]) -> list[list[float]]:
    """The 3×3 rotation (row-major) as given, if it is one (as ``dvrk_codec._rotation``)."""
    if len(rows) != 3 or len(rows[0]) != 3 or len(rows[1]) != 3 or len(rows[2]) != 3:
        raise UntypedError
    low, high = DETERMINANT_RANGE
    if not low < determinant_one(rows) < high:
        raise UntypedError
    return rows


def _joint(raw: msgspec.Raw, default_names: Sequence[str]) -> JointState:
    try:
        p = _JOINT.decode(raw)
    except msgspec.DecodeError:
        raise UntypedError from None
    position = p.Position
    n = len(position)
    velocity = p.Velocity or []
    effort = p.Effort or []
    if not n or (velocity and len(velocity) != n) or (effort and len(effort) != n):
        raise UntypedError
    names = p.Name
    if names is None or len(names) != n:
        if len(default_names) != n:
            raise UntypedError
        names = list(default_names)
    return checked_message(
        JointState,
        {
            "device_time_s": p.Timestamp,
            "name": names,
            "position": position,
            "velocity": velocity,
            "effort": effort,
            "valid": p.Valid,
        },
    )


def _psm_joint(raw: msgspec.Raw) -> JointState:
    return _joint(raw, topics.PSM_JOINT_NAMES)


def _jaw_joint(raw: msgspec.Raw) -> JointState:
    return _joint(raw, topics.JAW_JOINT_NAMES)


def _pose(raw: msgspec.Raw) -> PoseSample:
    try:
        p = _POSE.decode(raw)
    except msgspec.DecodeError:
        raise UntypedError from None
    rotation = _rotation(p.Position.Rotation)
    translation = p.Position.Translation
    if len(translation) != 3:
        raise UntypedError
    return checked_message(
        PoseSample,
        {
            "device_time_s": p.Timestamp,
            "position_m": translation,
            "orientation_xyzw": matrix_to_quaternion_one(rotation),
            "reference_frame": p.ReferenceFrame,
            "moving_frame": p.MovingFrame,
            "valid": p.Valid,
        },
    )


def _twist(raw: msgspec.Raw) -> TwistSample:
    try:
        p = _TWIST.decode(raw)
    except msgspec.DecodeError:
        raise UntypedError from None
    if len(p.VelocityLinear) != 3 or len(p.VelocityAngular) != 3:
        raise UntypedError
    return checked_message(
        TwistSample,
        {
            "device_time_s": p.Timestamp,
            "linear_mps": p.VelocityLinear,
            "angular_radps": p.VelocityAngular,
            "valid": p.Valid,
        },
    )


def _state_wrench(raw: msgspec.Raw) -> WrenchSample | None:
    """``measured_cs`` as ``dvrk_codec._cartesian_state_wrench``: the base-oriented ``Force``
    rotated into the body frame by the transpose of its ``Position`` rotation."""
    try:
        p = _STATE.decode(raw)
    except msgspec.DecodeError:
        raise UntypedError from None
    if p is None or p.Force is None:
        return None
    force = p.Force
    if len(force) != 6 or p.Position is None:
        raise UntypedError
    rotation = _rotation(p.Position.Rotation)
    if not (p.ForceIsValid and p.PositionIsValid):
        return None
    fx, fy, fz, tx, ty, tz = force
    return checked_message(
        WrenchSample,
        {
            "frame_id": "body",
            "device_time_s": p.Timestamp,
            "force_n": transposed_times_one(rotation, fx, fy, fz),
            "torque_nm": transposed_times_one(rotation, tx, ty, tz),
            "rdt_sequence": None,
            "ft_sequence": None,
            "status": None,
        },
    )


def _not_serialised(raw: msgspec.Raw) -> None:
    return None


_TYPED: dict[str, Callable[[msgspec.Raw], Message | None]] = {
    "measured_js": _psm_joint,
    "setpoint_js": _psm_joint,
    "jaw/measured_js": _jaw_joint,
    "jaw/setpoint_js": _jaw_joint,
    "measured_cp": _pose,
    "local/measured_cv": _twist,
    "body/measured_cf": _not_serialised,
    "measured_cs": _state_wrench,
    "body/jacobian": _not_serialised,
}


def typed_message(command: str, raw: msgspec.Raw) -> Message | None:
    """The message of a known command's raw payload, as ``dvrk_codec.parse_payload`` gives
    it (``None``: provides nothing); raises ``UntypedError`` where the codec must decide."""
    return _TYPED[command](raw)
