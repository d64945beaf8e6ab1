"""Codec of the dVRK's sawSocketStreamer wire format: CRTK read commands as JSON datagrams.

The streamer sends, per period (200 Hz here), one datagram per configured command:
``{"<command>": <payload>}`` followed by a newline; streamers before 2022 packed all commands
of a period into one object, which parses the same way (``docs/protocols.md``, "dVRK PSM").
Each command becomes the schema message of its topic (one MCAP channel per topic):

==================  =============================  =====================================
command             topic                          message
==================  =============================  =====================================
measured_js         ``/PSM/measured_js``           ``JointState`` (6 arm joints)
setpoint_js         ``/PSM/setpoint_js``           ``JointState``
jaw/measured_js     ``/PSM/jaw/measured_js``       ``JointState`` (``jaw``)
jaw/setpoint_js     ``/PSM/jaw/setpoint_js``       ``JointState``
measured_cp         ``/PSM/measured_cp``           ``PoseSample`` (PSM base frame)
local/measured_cv   ``/PSM/local/measured_cv``     ``TwistSample`` (body frame)
measured_cs         ``/PSM/body/measured_cf``      ``WrenchSample`` (body frame, dVRK ≥ 2.4)
(computed)          ``/PSM/body/jacobian``         ``Jacobian`` (6×6, row-major; the driver)
==================  =============================  =====================================

What a real streamer sends, and what the parser makes of it:

- ``body/jacobian`` and ``body/measured_cf`` are always ``null`` (cisst has no JSON serialiser
  for them): "not provided", counted in ``not_provided`` (not rejected). A non-null payload of
  either is not used either: the driver derives both.
- ``measured_cs`` (dVRK ≥ 2.4) carries the wrench estimate with its ``Force`` in the *base*
  frame (``R · F_body``, R the rotation of the same message's ``Position``); the parser
  rotates it back (``Rᵀ · F``) and gives the body wrench. ``ForceIsValid`` (or
  ``PositionIsValid``) false: no wrench for that period (``not_provided``).

What it tolerates (all counted as rejected, never raised): bytes that are not JSON, JSON that
is not one object, payloads of a known command with missing or ill-shaped fields, and per
command a ``Timestamp`` not later than the last one accepted (a duplicated or out-of-order
datagram). A ``Timestamp`` that jumps more than ``MAX_JUMP_S`` is held until the next
datagrams of that command decide (``acquisition.drivers.sequence``): an outlier they refute
is rejected, a restart they confirm is followed and logged. Unknown commands and unknown keys
are ignored without counting. ``null`` fields become empty lists (efforts) or ``None``
(timestamps).

A payload without a device time has nothing to order by, so every one is kept: duplicates are
decided by device time only, never by equal values.

Datagrams are decoded in two ways that decide alike: first into typed structs
(``acquisition.drivers.dvrk_typed``, in C: nearly every datagram a streamer sends), and what
those do not take as it is through ``orjson`` and this module's checks, field by field.

The codec works on bytes and knows no socket: the driver (``acquisition.drivers.dvrk``) feeds
it what it receives, and tests and benchmarks feed it datagrams directly. The fake
(``acquisition.fakes.dvrk``) writes its poses with ``schemas.rotations.quaternion_to_matrix``,
the inverse of what the parser reads.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import orjson

from acquisition.drivers.dvrk_typed import (
    DETERMINANT_RANGE,
    UntypedError,
    split_commands,
    typed_message,
)
from acquisition.drivers.sequence import SequenceTracker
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

log = logging.getLogger(__name__)

#: Largest advance of a command's ``Timestamp`` taken as the same stream (s); a longer jump
#: waits for the next datagrams to confirm it.
MAX_JUMP_S = 1.0
#: Datagrams of one command that must agree with a jump before it is followed.
CONFIRM_DATAGRAMS = 3
#: A confirmed forward jump up to this long (s) is a silence: its periods count as dropped.
#: Longer, the streamer's clock is taken to have been reset.
MAX_SILENCE_S = 3600.0

#: Command name → topic of its channel.
COMMAND_TOPICS: dict[str, str] = {
    "measured_js": topics.PSM_MEASURED_JS,
    "setpoint_js": topics.PSM_SETPOINT_JS,
    "jaw/measured_js": topics.JAW_MEASURED_JS,
    "jaw/setpoint_js": topics.JAW_SETPOINT_JS,
    "measured_cp": topics.PSM_MEASURED_CP,
    "local/measured_cv": topics.PSM_MEASURED_CV,
    "body/measured_cf": topics.PSM_MEASURED_CF,
    "measured_cs": topics.PSM_MEASURED_CF,
    "body/jacobian": topics.PSM_JACOBIAN,
}

#: Commands the streamer sends but cannot fill (always ``null``); their topics are derived.
NOT_SERIALISED: tuple[str, ...] = ("body/jacobian", "body/measured_cf")


class PayloadError(ValueError):
    """A known command's payload has a missing or ill-shaped field (the datagram is rejected)."""


# -- field helpers -----------------------------------------------------------------------------
_FLOAT_ONLY = frozenset((float,))
_NUMBERS = frozenset((float, int))


def _floats(value: Any, what: str, length: int | None = None) -> list[float]:
    """A JSON list of numbers (``null`` → empty list); ``length`` checked when given.

    Checked by the set of element types (``bool`` is its own type, so ``true`` is no number)
    and ``map``: the per-element Python of a generator costs more than the rest of a parse."""
    if value is None:
        out: list[float] = []
    elif isinstance(value, list):
        kinds = set(map(type, value))
        if kinds <= _FLOAT_ONLY:
            out = list(value)
        elif kinds <= _NUMBERS:
            try:
                out = list(map(float, value))
            except OverflowError:
                raise PayloadError(f"{what}: a number too large for a float") from None
        else:
            raise PayloadError(f"{what}: expected a list of numbers, got a list of other values")
    else:
        raise PayloadError(f"{what}: expected a list of numbers, got {type(value).__name__}")
    if length is not None and len(out) != length:
        raise PayloadError(f"{what}: expected {length} numbers, got {len(out)}")
    if not all(map(math.isfinite, out)):
        raise PayloadError(f"{what}: not finite")
    return out


def _timestamp(payload: dict[str, Any]) -> float | None:
    value = payload.get("Timestamp")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PayloadError(f"Timestamp: expected a number, got {type(value).__name__}")
    try:
        stamp = float(value)
    except OverflowError:
        raise PayloadError("Timestamp: a number too large for a float") from None
    if not math.isfinite(stamp):
        raise PayloadError(f"Timestamp: not finite ({stamp})")
    return stamp


def _valid(payload: dict[str, Any]) -> bool:
    value = payload.get("Valid", True)
    return value if isinstance(value, bool) else True


def _names(value: Any, n: int, default: Sequence[str]) -> list[str]:
    if isinstance(value, list) and len(value) == n and all(isinstance(v, str) for v in value):
        return list(value)
    if len(default) == n:
        return list(default)
    return [f"joint_{i}" for i in range(n)]


def _rotation(value: Any) -> list[list[float]]:
    if not isinstance(value, list) or len(value) != 3:
        raise PayloadError("Position.Rotation: expected 3 rows")
    rows = [_floats(row, "Position.Rotation row", 3) for row in value]
    det = determinant_one(rows)
    low, high = DETERMINANT_RANGE
    if not low < det < high:
        raise PayloadError(f"Position.Rotation: not a rotation (determinant {det:.3g})")
    return rows


# -- payload parsers ---------------------------------------------------------------------------
def _joint_state(payload: Any, default_names: Sequence[str]) -> JointState:
    if not isinstance(payload, dict):
        raise PayloadError("expected an object")
    position = _floats(payload.get("Position"), "Position")
    if not position:
        raise PayloadError("Position: empty")
    n = len(position)
    velocity = _floats(payload.get("Velocity"), "Velocity")
    effort = _floats(payload.get("Effort"), "Effort")
    for what, values in (("Velocity", velocity), ("Effort", effort)):
        if values and len(values) != n:
            raise PayloadError(f"{what}: {len(values)} values for {n} joints")
    return checked_message(
        JointState,
        {
            "device_time_s": _timestamp(payload),
            "name": _names(payload.get("Name"), n, default_names),
            "position": position,
            "velocity": velocity,
            "effort": effort,
            "valid": _valid(payload),
        },
    )


def _pose(payload: Any) -> PoseSample:
    if not isinstance(payload, dict):
        raise PayloadError("expected an object")
    position = payload.get("Position")
    if not isinstance(position, dict):
        raise PayloadError("Position: expected {Rotation, Translation}")
    rotation = _rotation(position.get("Rotation"))
    translation = _floats(position.get("Translation"), "Position.Translation", 3)
    moving = payload.get("MovingFrame")
    reference = payload.get("ReferenceFrame")
    return checked_message(
        PoseSample,
        {
            "device_time_s": _timestamp(payload),
            "position_m": translation,
            "orientation_xyzw": matrix_to_quaternion_one(rotation),
            "reference_frame": reference if isinstance(reference, str) else "",
            "moving_frame": moving if isinstance(moving, str) else "",
            "valid": _valid(payload),
        },
    )


def _twist(payload: Any) -> TwistSample:
    if not isinstance(payload, dict):
        raise PayloadError("expected an object")
    return checked_message(
        TwistSample,
        {
            "device_time_s": _timestamp(payload),
            "linear_mps": _floats(payload.get("VelocityLinear"), "VelocityLinear", 3),
            "angular_radps": _floats(payload.get("VelocityAngular"), "VelocityAngular", 3),
            "valid": _valid(payload),
        },
    )


def _is_true(payload: dict[str, Any], key: str) -> bool:
    value = payload.get(key, True)
    return value if isinstance(value, bool) else True


def _cartesian_state_wrench(payload: Any) -> WrenchSample | None:
    """``measured_cs``: its ``Force`` [6] (base-oriented force N, torque N·m) rotated into the
    body frame with the transpose of its own ``Position`` rotation.

    ``None`` (not provided) for a ``null`` payload or ``Force``, or when ``ForceIsValid`` or
    ``PositionIsValid`` is false.
    """
    if payload is None:
        return None
    if not isinstance(payload, dict):
        raise PayloadError("expected an object or null")
    force = payload.get("Force")
    if force is None:
        return None
    values = _floats(force, "Force", 6)
    position = payload.get("Position")
    if not isinstance(position, dict):
        raise PayloadError("Position: expected {Rotation, Translation}")
    rotation = _rotation(position.get("Rotation"))
    if not (_is_true(payload, "ForceIsValid") and _is_true(payload, "PositionIsValid")):
        return None
    return checked_message(
        WrenchSample,
        {
            "frame_id": "body",
            "device_time_s": _timestamp(payload),
            "force_n": transposed_times_one(rotation, values[0], values[1], values[2]),
            "torque_nm": transposed_times_one(rotation, values[3], values[4], values[5]),
            "rdt_sequence": None,
            "ft_sequence": None,
            "status": None,
        },
    )


def _not_serialised(payload: Any) -> None:
    """``body/jacobian`` and ``body/measured_cf``: never filled by the streamer; not used."""
    return None


def _psm_joint_state(payload: Any) -> JointState:
    return _joint_state(payload, topics.PSM_JOINT_NAMES)


def _jaw_joint_state(payload: Any) -> JointState:
    return _joint_state(payload, topics.JAW_JOINT_NAMES)


_PARSERS: dict[str, Callable[[Any], Message | None]] = {
    "measured_js": _psm_joint_state,
    "setpoint_js": _psm_joint_state,
    "jaw/measured_js": _jaw_joint_state,
    "jaw/setpoint_js": _jaw_joint_state,
    "measured_cp": _pose,
    "local/measured_cv": _twist,
    "body/measured_cf": _not_serialised,
    "measured_cs": _cartesian_state_wrench,
    "body/jacobian": _not_serialised,
}
"""The payload parser of each known command."""


def parse_payload(command: str, payload: Any) -> Message | None:
    """The message of one known command's payload; ``None`` if it provides nothing (``null``,
    a command the streamer never fills, or a wrench flagged invalid). Raises ``PayloadError``
    for a malformed payload, ``KeyError`` for a command this driver does not use."""
    return _PARSERS[command](payload)


_DECODER = json.JSONDecoder()
_JSON_SPACE = " \t\n\r"
"""What JSON counts as whitespace (not every Unicode space)."""


def _decode(datagram: bytes) -> Any:
    """The one JSON value of a UTF-8 datagram, whitespace around it allowed; raises
    ``ValueError`` (``UnicodeDecodeError``, ``json.JSONDecodeError``) or ``RecursionError``
    otherwise.

    ``orjson`` decodes the datagrams a streamer sends about 4 times faster than the standard
    library (most of a datagram's parse: some 40 floats). It is strict RFC 8259, so what it
    refuses goes to ``_decode_standard``, which decides as ``json.loads`` always did: ``NaN``
    and ``Infinity`` literals, integers beyond 64 bits and lone surrogates are read there (and
    the number checks reject a payload's non-finite or too large values, one command at a
    time), everything else it refuses too."""
    try:
        return orjson.loads(datagram)
    except orjson.JSONDecodeError:
        return _decode_standard(datagram)


def _decode_standard(datagram: bytes) -> Any:
    """``json.loads`` of UTF-8 bytes (a leading byte-order mark allowed, as there), without its
    per-call encoding detection."""
    text = datagram.decode("utf-8-sig")
    start = len(text) - len(text.lstrip(_JSON_SPACE)) if text[:1] in _JSON_SPACE else 0
    value, end = _DECODER.raw_decode(text, start)
    if end != len(text) and text[end:].strip(_JSON_SPACE):
        raise json.JSONDecodeError("Extra data", text, end)
    return value


# -- the stateful datagram parser ----------------------------------------------------------------
@dataclass
class ParseResult:
    """What one datagram gave: messages by topic, and how many items were rejected."""

    messages: list[tuple[str, Message]] = field(default_factory=list)
    rejected: int = 0
    dropped: int = 0
    ignored: int = 0
    not_provided: int = 0
    failed: int = 0
    """Datagrams on which the parser itself failed (a bug; also counted in ``rejected``)."""


class StreamerParser:
    """Turns sawSocketStreamer datagrams into messages, per command dropping stale timestamps.

    ``rate_hz`` is the streamer's period, used to infer lost datagrams from timestamp gaps (a
    gap of more than 1.5 periods counts ``round(gap·rate) − 1`` as dropped).
    """

    def __init__(self, rate_hz: float = 200.0) -> None:
        self.rate_hz = rate_hz
        self.heard: set[str] = set()
        """Known commands seen so far (parseable or not)."""
        self.not_provided: dict[str, int] = {}
        """Per command, payloads that provided nothing (``null``, or an invalid wrench)."""
        self._trackers: dict[str, SequenceTracker[Message]] = {}

    def tracker(self, command: str) -> SequenceTracker[Message]:
        """The ``Timestamp`` tracker of one command (created on first use)."""
        tracker = self._trackers.get(command)
        if tracker is None:
            tracker = SequenceTracker(
                step=1.0 / self.rate_hz,
                max_jump=MAX_JUMP_S,
                confirm=CONFIRM_DATAGRAMS,
                max_gap=MAX_SILENCE_S,
                name=f"sawSocketStreamer {command} Timestamp",
            )
            self._trackers[command] = tracker
        return tracker

    def parse(self, datagram: bytes) -> ParseResult:
        """Parse one datagram (never raises: a failure of the parser itself costs this one
        datagram, counted as rejected and ``failed``, and is logged)."""
        result = ParseResult()
        self.parse_into(datagram, result)
        return result

    def parse_into(self, datagram: bytes, result: ParseResult) -> None:
        """Parse one datagram, adding its messages and counts to ``result`` (one result for a
        whole read's datagrams); never raises, as ``parse``. A datagram on which the parser
        itself fails adds no messages."""
        kept = len(result.messages)
        try:
            self._parse(datagram, result)
        except Exception:
            log.exception("sawSocketStreamer: parser failed on a %d-byte datagram", len(datagram))
            del result.messages[kept:]
            result.rejected += 1
            result.failed += 1

    def _parse(self, datagram: bytes, result: ParseResult) -> None:
        commands = split_commands(datagram)
        if commands is None:  # not a JSON object to the typed decoder: decided as JSON text
            self._parse_standard(datagram, result)
            return
        if not commands:
            result.rejected += 1
            return
        for command, raw in commands.items():
            if not self._known(command, result):
                continue
            try:
                message = typed_message(command, raw)
            except UntypedError:
                try:
                    payload = _decode(bytes(raw))
                except (ValueError, RecursionError):
                    result.rejected += 1
                    continue
                self._parse_command(command, payload, result)
                continue
            self._accept(command, message, result)

    def _parse_standard(self, datagram: bytes, result: ParseResult) -> None:
        """``_parse`` of a datagram the typed decoder refused, from its decoded JSON value."""
        try:
            decoded = _decode(datagram)
        except (ValueError, RecursionError):
            result.rejected += 1
            return
        if not isinstance(decoded, dict) or not decoded:
            result.rejected += 1
            return
        for command, payload in decoded.items():
            if self._known(command, result):
                self._parse_command(command, payload, result)

    def _known(self, command: str, result: ParseResult) -> bool:
        """Whether ``command`` is one this parser reads (then it counts as heard); an unknown
        one is counted as ignored."""
        if command not in COMMAND_TOPICS:
            result.ignored += 1
            return False
        self.heard.add(command)
        return True

    def _parse_command(self, command: str, payload: Any, result: ParseResult) -> None:
        try:
            message = parse_payload(command, payload)
        except (PayloadError, ValueError, TypeError, OverflowError):
            result.rejected += 1
            return
        self._accept(command, message, result)

    def _accept(self, command: str, message: Message | None, result: ParseResult) -> None:
        """Count or order one command's parsed message (``None``: it provided nothing)."""
        if message is None:
            self.not_provided[command] = self.not_provided.get(command, 0) + 1
            result.not_provided += 1
            return
        device_time = getattr(message, "device_time_s", None)
        if device_time is None:
            # No timestamp: nothing to order by, so it is kept.
            result.messages.append((COMMAND_TOPICS[command], message))
            return
        tracker = self.tracker(command)
        missed = tracker.follow(device_time)
        if missed is not None:  # the next period of this command: nearly always
            result.dropped += missed
            result.messages.append((COMMAND_TOPICS[command], message))
            return
        stats = tracker.stats
        before = stats.stale + stats.outliers
        released = tracker.push(device_time, message)
        result.rejected += stats.stale + stats.outliers - before
        for accepted in released:
            result.dropped += accepted.missed
            result.messages.append((COMMAND_TOPICS[command], accepted.item))
