"""A camera frame's ``foxglove.CompressedImage`` read straight off its protobuf wire bytes.

Curation reads every frame of a session once; protobuf's own decoder copies the image bytes
into the message and again out of it (about 0.3 ms a 750 kB frame, twice the bytes moved),
where the frame only needs to be found. ``image_fields`` finds it: the encoded image is a
``memoryview`` of the payload, not a copy.

It takes the message as a recorder writes it: each of ``timestamp`` (1), ``data`` (2),
``format`` (3) and ``frame_id`` (4) at most once, with its own wire type, a timestamp of
``seconds`` (1) and ``nanos`` (2) in their valid ranges, and nothing else. Anything else
(unknown or repeated fields, a cut message, text that is not UTF-8, a time protobuf will not
convert) is ``None``, for protobuf's decoder to read or refuse; what both accept they read the
same (``tests/sessions/test_image_wire.py``).
"""

from __future__ import annotations

from typing import NamedTuple

_LEN = 2  # protobuf wire type of length-delimited fields
_VARINT = 0
_TIMESTAMP, _DATA, _FORMAT, _FRAME_ID = 1, 2, 3, 4
_NANOS_PER_S = 1_000_000_000
#: The seconds a ``Timestamp`` may hold (years 1 to 9999); protobuf refuses others to convert.
_SECONDS_RANGE = (-62_135_596_800, 253_402_300_799)


class ImageFields(NamedTuple):
    """A frame's format (``png``, ``jpeg``), encoded bytes (a view of the payload) and
    timestamp (ns)."""

    format: str
    data: memoryview
    timestamp_ns: int


def _varint(buf: bytes, pos: int, end: int) -> tuple[int, int] | None:
    """(value, next position) of the varint at ``pos``; None if cut off or over 64 bits."""
    value = 0
    shift = 0
    while pos < end:
        byte = buf[pos]
        pos += 1
        if shift == 63 and byte > 1:
            return None  # more than 64 bits
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
    return None


def _signed(value: int, bits: int) -> int:
    """``value``'s low ``bits`` bits as two's complement (protobuf's int64 and int32)."""
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >> (bits - 1) else value


def _tag(buf: bytes, pos: int, end: int) -> tuple[int, int, int] | None:
    """(field number, wire type, next position) of the field tag at ``pos``; None if cut."""
    got = _varint(buf, pos, end)
    if got is None:
        return None
    key, pos = got
    return key >> 3, key & 7, pos


def _timestamp_ns(buf: bytes, pos: int, end: int) -> int | None:
    """A ``google.protobuf.Timestamp`` body's ``seconds * 1e9 + nanos``; None if unusual."""
    seconds = nanos = 0
    seen: set[int] = set()
    while pos < end:
        tag = _tag(buf, pos, end)
        if tag is None:
            return None
        field, wire, pos = tag
        if wire != _VARINT or field not in (1, 2) or field in seen:
            return None
        seen.add(field)
        got = _varint(buf, pos, end)
        if got is None:
            return None
        value, pos = got
        if field == 1:
            seconds = _signed(value, 64)
        else:
            nanos = _signed(value, 32)
    if not _SECONDS_RANGE[0] <= seconds <= _SECONDS_RANGE[1] or not 0 <= nanos < _NANOS_PER_S:
        return None
    return seconds * _NANOS_PER_S + nanos


def image_fields(payload: bytes) -> ImageFields | None:
    """The frame in a ``CompressedImage`` payload, or None where protobuf must decide."""
    end = len(payload)
    spans: dict[int, tuple[int, int]] = {}
    pos = 0
    while pos < end:
        tag = _tag(payload, pos, end)
        if tag is None:
            return None
        field, wire, pos = tag
        if wire != _LEN or field not in (_TIMESTAMP, _DATA, _FORMAT, _FRAME_ID) or field in spans:
            return None
        size = _varint(payload, pos, end)
        if size is None:
            return None
        length, pos = size
        if pos + length > end:
            return None
        spans[field] = (pos, pos + length)
        pos += length
    stamp = 0
    if _TIMESTAMP in spans:
        got = _timestamp_ns(payload, *spans[_TIMESTAMP])
        if got is None:
            return None
        stamp = got
    try:
        fmt = _text(payload, spans.get(_FORMAT))
        _text(payload, spans.get(_FRAME_ID))  # protobuf refuses a frame_id that is not UTF-8
    except UnicodeDecodeError:
        return None
    start, stop = spans.get(_DATA, (0, 0))
    return ImageFields(fmt, memoryview(payload)[start:stop], stamp)


def _text(payload: bytes, span: tuple[int, int] | None) -> str:
    if span is None:
        return ""
    return payload[span[0] : span[1]].decode("utf-8")
