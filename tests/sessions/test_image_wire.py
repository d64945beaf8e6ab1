"""The wire reading of camera frames against protobuf's own decoder, on written and broken
payloads."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError

from schemas import topics as tp
from sessions.assemble import Assembler
from sessions.decode import decode_image, image_payload
from sessions.errors import SessionFormatError
from sessions.image_wire import image_fields
from sessions.records import ChunkMessage


def _written(rng: random.Random) -> bytes:
    """A payload as protobuf writes it, with any mix of fields set."""
    msg = CompressedImage()
    if rng.random() < 0.9:
        msg.timestamp.seconds = rng.choice([0, rng.randrange(-(2**35), 2**37), -62135596800])
        msg.timestamp.nanos = rng.choice([0, rng.randrange(0, 10**9), 10**9 - 1])
    if rng.random() < 0.7:
        msg.frame_id = rng.choice(["", "camera", "kamera-ü", "相机"])
    msg.data = rng.randbytes(rng.choice([0, 1, 127, 128, 300, 20000]))
    msg.format = rng.choice(["png", "jpeg", "", "ŵebp"])
    return msg.SerializeToString()


def _broken(rng: random.Random, data: bytes) -> bytes:
    """``data`` cut, flipped, extended, or with a field repeated, unknown or reordered."""
    kind = rng.randrange(8)
    if kind == 0 and data:
        return data[: rng.randrange(len(data))]
    if kind == 1 and data:
        i = rng.randrange(len(data))
        return data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1 :]
    if kind == 2:
        return data + rng.randbytes(rng.randrange(1, 6))
    if kind == 3:  # an unknown field (number 5..20, any wire type)
        key = (rng.randrange(5, 20) << 3) | rng.choice([0, 1, 2, 5])
        body = {0: b"\x05", 1: bytes(8), 2: b"\x02ab", 5: bytes(4)}[key & 7]
        return data + bytes([key]) + body
    if kind == 4:  # a time out of Timestamp's range (protobuf will not convert it)
        msg = CompressedImage.FromString(data)
        msg.timestamp.seconds = rng.choice([2**62, -(2**62), 253402300800])
        msg.timestamp.nanos = rng.choice([0, -1, 10**9])
        return msg.SerializeToString()
    if kind == 6:  # a known field again (protobuf keeps the last, or merges a timestamp)
        extra = CompressedImage(format="jpeg", data=b"x")
        extra.timestamp.nanos = 7
        parts = extra.SerializeToString()
        return data + parts
    if kind == 5:  # the same fields in another order
        msg = CompressedImage.FromString(data)
        tail = CompressedImage(format=msg.format).SerializeToString()
        head = CompressedImage(data=msg.data, frame_id=msg.frame_id)
        head.timestamp.CopyFrom(msg.timestamp)
        return tail + head.SerializeToString()
    i = rng.randrange(len(data) + 1)  # garbage inside
    return data[:i] + rng.randbytes(rng.randrange(1, 4)) + data[i:]


def _protobuf(data: bytes) -> tuple[str, bytes, int] | None:
    try:
        msg = CompressedImage.FromString(data)
        return str(msg.format), bytes(msg.data), int(msg.timestamp.ToNanoseconds())
    except (DecodeError, ValueError):  # ValueError: a timestamp out of Timestamp's range
        return None


def test_written_payloads_are_read_on_the_wire_as_protobuf_reads_them() -> None:
    rng = random.Random(7)
    for _ in range(3000):
        data = _written(rng)
        fields = image_fields(data)
        assert fields is not None  # a recorder's frame never needs protobuf
        assert (fields.format, bytes(fields.data), fields.timestamp_ns) == _protobuf(data)
        assert fields.data.obj is data  # a view, not a copy


def test_broken_payloads_go_to_protobuf_and_are_read_or_refused_as_it_does() -> None:
    rng = random.Random(11)
    taken = refused = 0
    for _ in range(6000):
        data = _broken(rng, _written(rng))
        expected = _protobuf(data)
        fields = image_fields(data)
        if fields is not None:
            taken += 1
            assert expected is not None, data
            assert (fields.format, bytes(fields.data), fields.timestamp_ns) == expected
        if expected is None:
            refused += 1
            with pytest.raises((DecodeError, ValueError)):
                image_payload(data)
        else:
            assert decode_image(data) == expected
    assert taken > 500 and refused > 500  # both ways were exercised


def test_the_readers_arrays_refuse_a_frame_that_is_no_compressed_image() -> None:
    good = CompressedImage(format="png", data=b"\x89PNG").SerializeToString()
    frames = [ChunkMessage(5, 1, 0, 0, good), ChunkMessage(6, 1, 1, 0, b"\xff\xff")]
    with pytest.raises(
        SessionFormatError, match=r"s\.mcap: topic .*, message at log time 6 ns: not a foxglove"
    ):
        Assembler(Path("s.mcap"), {tp.CAMERA_IMAGE: frames}).camera(images=True)
    camera = Assembler(Path("s.mcap"), {tp.CAMERA_IMAGE: frames[:1]}).camera(images=True)
    assert camera.images == [b"\x89PNG"] and camera.formats == ["png"]
