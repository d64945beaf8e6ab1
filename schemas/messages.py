"""Messages of a session file (contract 1), one pydantic model per MCAP channel schema.

Every message carries the device's own time (``device_time_s``, in the device's clock domain,
not aligned to the host) and what the device sent besides the data (sequence numbers, status
words, validity). The host receive time is the MCAP ``log_time``, not a field.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, TypeVar

import orjson
from pydantic import BaseModel, ConfigDict, Field

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class Message(BaseModel):
    """Base of every channel message; ``schema_name`` is the MCAP schema name."""

    model_config = ConfigDict(extra="forbid")
    schema_name: ClassVar[str]


class WrenchSample(Message):
    """A force/torque sample: the force sensor's (sensor frame) or the dVRK's estimate (body frame).

    ``rdt_sequence``, ``ft_sequence`` and ``status`` are what an ATI Net F/T sends per record
    (RDT sequence per record in the stream; the sensor's internal sample counter; status word,
    bit 31 = error). They are ``None`` for sources that have no such field.
    """

    schema_name: ClassVar[str] = "forcekit.WrenchSample"
    frame_id: str = Field(description="'sensor' (force sensor) or 'body' (tool-tip frame).")
    device_time_s: float | None = Field(description="Device clock, s, own domain.")
    force_n: Vec3
    torque_nm: Vec3
    rdt_sequence: int | None = None
    ft_sequence: int | None = None
    status: int | None = None


class JointState(Message):
    """Joint positions (rad, or m for insertion), velocities (rad/s, m/s), efforts (N·m, N)."""

    schema_name: ClassVar[str] = "forcekit.JointState"
    device_time_s: float | None = Field(description="dVRK clock: s since the dVRK started.")
    name: list[str]
    position: list[float]
    velocity: list[float] = Field(default_factory=list)
    effort: list[float] = Field(default_factory=list)
    valid: bool = True


class PoseSample(Message):
    """Tool-tip pose in the PSM base frame: position m, orientation quaternion x y z w."""

    schema_name: ClassVar[str] = "forcekit.PoseSample"
    device_time_s: float | None
    position_m: Vec3
    orientation_xyzw: Annotated[list[float], Field(min_length=4, max_length=4)]
    reference_frame: str = ""
    moving_frame: str = ""
    valid: bool = True


class TwistSample(Message):
    """Body-frame (tool-tip) twist: linear m/s, angular rad/s."""

    schema_name: ClassVar[str] = "forcekit.TwistSample"
    device_time_s: float | None
    linear_mps: Vec3
    angular_radps: Vec3
    valid: bool = True


class Jacobian(Message):
    """The PSM's 6×6 body Jacobian, row-major, linear rows first (m/rad or m/m, rad/rad)."""

    schema_name: ClassVar[str] = "forcekit.Jacobian"
    device_time_s: float | None
    rows: int = 6
    cols: int = 6
    data: Annotated[list[float], Field(min_length=1)]
    valid: bool = True


class FrameInfo(Message):
    """The camera frame's bookkeeping, on a sibling channel of the image.

    The image and its ``FrameInfo`` share ``log_time`` and the MCAP message ``sequence``
    (= ``frame_index``), so either finds the other.
    """

    schema_name: ClassVar[str] = "forcekit.FrameInfo"
    frame_index: int = Field(ge=0, description="The driver's frame counter, from 0.")
    device_time_s: float | None = Field(description="Backend/device timestamp, s, own domain.")
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    encoding: str = Field(description="'png' or 'jpeg'.")
    dropped_before: int = Field(
        default=0, ge=0, description="Frames inferred lost just before this one (timestamps)."
    )


class StreamStatus(BaseModel):
    """One stream's counters since the session started."""

    model_config = ConfigDict(extra="forbid")
    stream: str
    received: int = Field(ge=0)
    rejected: int = Field(ge=0, description="Input the driver could not parse or refused.")
    dropped: int = Field(ge=0, description="Samples the device sent that never arrived.")
    queue_depth: int = Field(ge=0)
    rate_hz: float = Field(ge=0.0, description="Receive rate over the last second.")
    silent_s: float = Field(default=0.0, ge=0.0, description="Time since the last sample.")


class EstimatorStatus(BaseModel):
    """The live force estimator's counters (``acq live``), carried in ``/diagnostics``.

    Latency is from a frame's arrival at the host (its ``log_time``) to its estimate, s.
    """

    model: str = Field(description="Model kind and run, e.g. 'vs runs/vs'.")
    runtime: str = Field(description="onnx, torch or bf16.")
    frames: int = Field(ge=0, description="Camera frames the estimator was offered.")
    estimated: int = Field(ge=0, description="Frames it wrote an estimate for.")
    skipped: int = Field(ge=0, description="Frames passed over for a newer one (model slower).")
    held: int = Field(
        default=0, ge=0, description="Estimates whose state was held (no later robot sample)."
    )
    latency_p50_s: float | None = None
    latency_p99_s: float | None = None
    state_delay_s: float = Field(
        ge=0.0, description="Longest wait for a robot sample after a frame's time, s."
    )


class RecorderStatus(Message):
    """The recorder's ``/diagnostics`` message, once a second."""

    schema_name: ClassVar[str] = "forcekit.RecorderStatus"
    elapsed_s: float = Field(ge=0.0)
    file_size_bytes: int = Field(ge=0)
    streams: list[StreamStatus]
    warnings: list[str] = Field(default_factory=list)
    estimator: EstimatorStatus | None = Field(
        default=None, description="The live estimator's counters (acq live only)."
    )


class ForceEstimate(Message):
    """A force estimated live from one camera frame and the robot state at its time.

    The message's ``log_time`` is when the estimate was made (host clock); ``frame_log_time_ns``
    is the frame's arrival (its ``log_time`` on the camera topics), so
    ``latency_s = log_time - frame_log_time_ns``. Force in N, sensor frame (the label's frame).
    """

    schema_name: ClassVar[str] = "forcekit.ForceEstimate"
    frame_index: int = Field(ge=0, description="The camera's frame counter of the frame used.")
    frame_log_time_ns: int = Field(description="Host arrival time of that frame, UNIX ns.")
    frame_time_s: float = Field(
        description="The frame's instant on the host clock (mapped, latency removed), s since "
        "the session start: where the state was read."
    )
    model: str = Field(description="Model kind and run directory name, e.g. 'vs vs-run'.")
    force_n: Vec3
    latency_s: float = Field(ge=0.0, description="Frame arrival to estimate, s.")
    skipped_before: int = Field(
        default=0, ge=0, description="Frames passed over since the previous estimate."
    )
    state_held: bool = Field(
        default=False, description="No robot sample after the frame's time yet: state held."
    )
    sensor_force_n: Vec3 | None = Field(
        default=None, description="The force sensor's reading at the frame's time, if any, N."
    )


#: Every JSON message model, by MCAP schema name.
MESSAGE_TYPES: dict[str, type[Message]] = {
    m.schema_name: m
    for m in (
        WrenchSample,
        JointState,
        PoseSample,
        TwistSample,
        Jacobian,
        FrameInfo,
        RecorderStatus,
        ForceEstimate,
    )
}

FLAT_MESSAGE_TYPES: frozenset[type[Message]] = frozenset(
    (WrenchSample, JointState, PoseSample, TwistSample, Jacobian, FrameInfo, ForceEstimate)
)
"""The message models whose fields are all JSON scalars or lists of them (no nested model):
their validated field values serialise as pydantic does, straight from ``__dict__``."""


M = TypeVar("M", bound=Message)
_set = object.__setattr__


def checked_message(cls: type[M], fields: dict[str, Any]) -> M:
    """An instance of the flat model ``cls`` from ``fields``, values a driver has already
    checked, without pydantic validating them a second time.

    ``fields`` must hold every field, in declaration order, each of its declared type as
    validation leaves it: ``float`` (never ``int`` or ``bool``) where a float is declared,
    finite numbers only, ``list`` of those, ``str``, ``bool``, ``int`` (and ``None`` where
    allowed), and lists of the declared lengths. The dict is kept, not copied. The instance
    is the one validation gives (equal, same JSON, same fields set): a test holds every flat
    model to that. A recorder builds thousands a second, and the validating constructor
    costs some twice as much, all of it re-checking what the parser has just checked.

    Sets the four slots ``BaseModel`` keeps, as ``model_construct`` does (pydantic 2).
    """
    m = cls.__new__(cls)
    _set(m, "__dict__", fields)
    _set(m, "__pydantic_fields_set__", set(fields))
    _set(m, "__pydantic_extra__", None)
    _set(m, "__pydantic_private__", None)
    return m


def message_json(message: Message) -> bytes:
    """The message as compact JSON, the bytes ``model_dump_json`` gives.

    A flat message (``FLAT_MESSAGE_TYPES``) is written by ``orjson`` from its fields, about a
    third of pydantic's cost (some 1.5 against 4.8 us for a joint state): a recorder writes
    thousands a second. Both write the shortest round-trip float and ``null`` for NaN and
    infinities, and validation leaves only plain ``float``, ``int``, ``str`` and ``bool``
    values. A value ``orjson`` refuses (a numpy scalar put there without validation, an
    integer beyond 64 bits) goes to pydantic, as does every other model."""
    if type(message) in FLAT_MESSAGE_TYPES:
        try:
            return orjson.dumps(message.__dict__)
        except TypeError:
            pass
    return message.model_dump_json().encode()


#: The schema name of camera images (protobuf, Foxglove's well-known schema).
COMPRESSED_IMAGE_SCHEMA = "foxglove.CompressedImage"
