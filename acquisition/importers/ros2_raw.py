"""ROS 2 messages of the importer's six types, decoded straight from their CDR bytes.

CDR (as ROS 2 serialises a message) opens with a 4-byte encapsulation header, ``00 01`` for
little-endian; every primitive is then aligned to its own size, counted from the end of that
header. A ``Header`` is ``int32 sec``, ``uint32 nanosec``, ``string frame_id`` (``uint32`` length
counting the closing NUL, the bytes, the NUL); a sequence is a ``uint32`` count and its elements.
The values are those ``ros1_raw`` gives for ROS 1 (the plain values ``conversion`` takes). The
decoders take little-endian messages (``little_endian``); others are left to ``rosbags``.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable
from typing import Any

from acquisition.importers.profiles import IMAGE, JOINTS, MATRIX, POSE, TWIST, WRENCH

Raw = bytes | memoryview

_LE = b"\x00\x01"
"""The encapsulation of little-endian plain CDR (the first two bytes of a message)."""
_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id's length
_U32 = struct.Struct("<I")
_D6 = struct.Struct("<6d")
_D7 = struct.Struct("<7d")


def little_endian(raw: Raw) -> bool:
    """Whether ``raw`` is plain little-endian CDR, the form the decoders read."""
    return bytes(raw[:2]) == _LE


def _align(o: int, n: int) -> int:
    """``o`` (an offset in the message) moved up to a multiple of ``n`` past the header."""
    return 4 + ((o - 4 + n - 1) & ~(n - 1))


def _string(raw: Raw, o: int) -> tuple[str, int]:
    """(the string at aligned offset ``o``, the offset after it)."""
    o = _align(o, 4)
    (n,) = _U32.unpack_from(raw, o)
    if n == 0 or o + 4 + n > len(raw):
        raise struct.error("a string past the message's end")
    return bytes(raw[o + 4 : o + 3 + n]).decode(), o + 4 + n


def _header(raw: Raw) -> tuple[float | None, str, int]:
    """(stamp s or None when zero, frame_id, offset after the header)."""
    sec, nsec, n = _STAMP.unpack_from(raw, 4)
    if 16 + n > len(raw):
        raise struct.error("a frame id past the message's end")
    stamp = None if sec == 0 and nsec == 0 else float(sec) + float(nsec) * 1e-9
    return stamp, bytes(raw[16 : 15 + n]).decode() if n else "", 16 + n


@functools.lru_cache(maxsize=64)
def _doubles(n: int) -> struct.Struct:
    """The layout of ``n`` little-endian float64s (joint states and matrices repeat a few
    lengths, each compiled once)."""
    return struct.Struct(f"<{n}d")


def _f64s(raw: Raw, o: int) -> tuple[tuple[float, ...], int]:
    o = _align(o, 4)
    (n,) = _U32.unpack_from(raw, o)
    o = _align(o + 4, 8) if n else o + 4
    return _doubles(n).unpack_from(raw, o), o + 8 * n


def wrench(raw: Raw) -> tuple[float | None, tuple[float, ...]]:
    """``WrenchStamped`` → (stamp, (fx, fy, fz, tx, ty, tz))."""
    stamp, _f, o = _header(raw)
    return stamp, _D6.unpack_from(raw, _align(o, 8))


def twist(raw: Raw) -> tuple[float | None, tuple[float, ...], tuple[float, ...]]:
    """``TwistStamped`` → (stamp, linear, angular)."""
    stamp, _f, o = _header(raw)
    v = _D6.unpack_from(raw, _align(o, 8))
    return stamp, v[:3], v[3:]


def pose(raw: Raw) -> tuple[float | None, tuple[float, ...], tuple[float, ...], str]:
    """``PoseStamped`` → (stamp, position, quaternion x y z w, header frame_id)."""
    stamp, frame, o = _header(raw)
    v = _D7.unpack_from(raw, _align(o, 8))
    return stamp, v[:3], v[3:], frame


def joints(
    raw: Raw,
) -> tuple[float | None, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """``JointState`` → (stamp, position, velocity, effort); the names are skipped."""
    stamp, _f, o = _header(raw)
    o = _align(o, 4)
    (count,) = _U32.unpack_from(raw, o)
    o += 4
    for _ in range(count):
        _name, o = _string(raw, o)
    pos, o = _f64s(raw, o)
    vel, o = _f64s(raw, o)
    eff, _o = _f64s(raw, o)
    return stamp, pos, vel, eff


def matrix(raw: Raw) -> tuple[float, ...]:
    """``Float64MultiArray`` → its data; the layout (dimensions, offset) is skipped."""
    (dims,) = _U32.unpack_from(raw, 4)
    o = 8
    for _ in range(dims):
        _label, o = _string(raw, o)
        o = _align(o, 4) + 8  # size, stride
    o = _align(o, 4) + 4  # data_offset
    return _f64s(raw, o)[0]


def image(raw: Raw) -> tuple[float | None, str, Raw]:
    """``CompressedImage`` → (stamp, format, the image's bytes as a slice of ``raw``)."""
    stamp, _f, o = _header(raw)
    fmt, o = _string(raw, o)
    o = _align(o, 4)
    (size,) = _U32.unpack_from(raw, o)
    if o + 4 + size > len(raw):
        raise struct.error("image data past the message's end")
    return stamp, fmt, raw[o + 4 : o + 4 + size]


DECODERS: dict[str, Callable[[Raw], Any]] = {
    WRENCH: wrench,
    JOINTS: joints,
    POSE: pose,
    TWIST: twist,
    MATRIX: matrix,
    IMAGE: image,
}
