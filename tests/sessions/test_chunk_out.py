"""The session writer's own chunk building gives the MCAP library's bytes, and its image
wrapping the protobuf library's."""

from __future__ import annotations

import io

import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.writer import CompressionType, Writer

from sessions.chunk_out import ChunkOut, take_registered, write_chunk
from sessions.writer import image_wrapping

_NEVER = 1 << 62
# (channel index, log time ns, payload): out of order in time, channels interleaved, a channel
# first seen in the second chunk, an empty payload, payloads large enough to be kept by reference.
_MESSAGES = [
    (0, 1_000, b'{"a":1}'),
    (1, 900, bytes(range(256)) * 300),
    (0, 1_200, b""),
    (1, 1_100, b"y" * 70_000),
    (0, 1_300, b"z"),
]


def _library(compression: CompressionType) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=_NEVER, compression=compression)
    w.start(profile="p", library="l")
    sid = w.register_schema("s", "jsonschema", b"{}")
    chans = [w.register_channel("/a", "json", sid)]
    for i, (c, t, data) in enumerate(_MESSAGES):
        w.add_message(chans[c], t, data, t, sequence=i)
        if i == 0:
            chans.append(w.register_channel("/b", "json", sid))
        if i == 1:
            w.add_metadata("m", {"k": "v"})
            w.flush()  # type: ignore[no-untyped-call]
    w.register_channel("/never", "json", sid)  # no message follows: never written
    w.finish()  # type: ignore[no-untyped-call]
    return out.getvalue()


def _ours(compression: CompressionType) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=_NEVER, compression=compression)
    w.start(profile="p", library="l")
    chunk = ChunkOut()
    sid = w.register_schema("s", "jsonschema", b"{}")
    take_registered(w, chunk)
    chans = [w.register_channel("/a", "json", sid)]
    take_registered(w, chunk)
    for i, (c, t, data) in enumerate(_MESSAGES):
        if i % 2:
            view = memoryview(data)
            chunk.add_message(chans[c], i, t, view[:3], view[3:])
        else:
            chunk.add_small(chans[c], i, t, data)
        if i == 0:
            chans.append(w.register_channel("/b", "json", sid))
            take_registered(w, chunk)
        if i == 1:
            w.add_metadata("m", {"k": "v"})
            chunk = write_chunk(w, chunk, compression)
            w.flush()  # type: ignore[no-untyped-call]
    w.register_channel("/never", "json", sid)
    take_registered(w, chunk)
    chunk = write_chunk(w, chunk, compression)
    assert chunk.messages == 0
    w.finish()  # type: ignore[no-untyped-call]
    return out.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
def test_chunks_are_the_librarys_bytes(compression: CompressionType) -> None:
    ours, theirs = _ours(compression), _library(compression)
    assert b"/never" in ours  # the summary repeats every channel
    assert ours == theirs


@pytest.mark.parametrize(
    ("frame_id", "size", "fmt", "t_ns"),
    [
        ("camera_left", 300, "jpeg", 1_700_000_000_123_456_789),
        ("camera_right", 1, "png", 5_000_000_000),  # whole seconds: no nanos field
        ("", 0, "", 7),  # nothing but a stamp of nanos
        ("c", 200_000, "jpeg", 0),  # a zero stamp: an empty (but present) timestamp
    ],
)
def test_image_wrapping_is_protobufs(frame_id: str, size: int, fmt: str, t_ns: int) -> None:
    data = bytes(range(256)) * (size // 256) + bytes(size % 256)
    msg = CompressedImage(frame_id=frame_id, data=data, format=fmt)
    msg.timestamp.FromNanoseconds(t_ns)
    head, tail = image_wrapping(frame_id, len(data), fmt, t_ns)
    assert head + data + tail == msg.SerializeToString()
