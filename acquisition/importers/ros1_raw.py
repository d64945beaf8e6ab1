"""ROS 1 messages of the importer's six types, decoded straight from their serialised bytes.

ROS 1 serialisation is little-endian and unpadded: a ``Header`` is ``uint32 seq``, ``time stamp``
(``uint32 sec``, ``uint32 nsec``), ``string frame_id`` (``uint32`` length + bytes); arrays are a
``uint32`` count and their elements. A message of one of these types (checked by its definition's
MD5, so a same-named type of another layout is left to ``rosbags``) is read with a few
``struct`` calls into the plain values ``conversion`` takes, about a tenth of the cost of
``rosbags``' generic deserialiser building the message object. The values are the same
(Python floats of the same doubles); the image data is a slice of the message, never copied
twice.

Also ``indexed_messages``: the raw messages of an indexed bag in the order ``rosbags`` gives
them, from the index its reader already read, without its per-message stream reads.
"""

from __future__ import annotations

import contextlib
import functools
import mmap
import struct
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from acquisition.importers.errors import NotABagError, WrongTypeError
from acquisition.importers.profiles import IMAGE, JOINTS, MATRIX, POSE, TWIST, WRENCH

_HEADER = struct.Struct("<IIII")  # seq, stamp sec, stamp nsec, frame_id's length
_U32 = struct.Struct("<I")
_D3 = struct.Struct("<3d")
_D6 = struct.Struct("<6d")
_D7 = struct.Struct("<7d")

#: MD5 of each type's ROS 1 definition (as ``rosbags`` and ``rosbag`` compute it).
MD5: dict[str, str] = {
    WRENCH: "d78d3cb249ce23087ade7e7d0c40cfa7",
    JOINTS: "3066dcd76a6cfaef579bd0f34173e9fd",
    POSE: "d3812c3cbc69362b77dc0b19b345f8f5",
    TWIST: "98d34b0043a2093cf9d9345ab6eef12e",
    MATRIX: "4b7d974086d4060e7db4613a7e6c3ba4",
    IMAGE: "8f7a12909da2c9d3332d540a0977563f",
}

Raw = bytes | memoryview


def _header(raw: Raw) -> tuple[float | None, int, int]:
    """(stamp s or None when zero, frame_id length, offset after the header)."""
    _seq, sec, nsec, n = _HEADER.unpack_from(raw, 0)
    stamp = None if sec == 0 and nsec == 0 else float(sec) + float(nsec) * 1e-9
    return stamp, n, 16 + n


def wrench(raw: Raw) -> tuple[float | None, tuple[float, ...]]:
    """``WrenchStamped`` → (stamp, (fx, fy, fz, tx, ty, tz))."""
    stamp, _n, o = _header(raw)
    return stamp, _D6.unpack_from(raw, o)


def twist(raw: Raw) -> tuple[float | None, tuple[float, ...], tuple[float, ...]]:
    """``TwistStamped`` → (stamp, linear, angular)."""
    stamp, _n, o = _header(raw)
    v = _D6.unpack_from(raw, o)
    return stamp, v[:3], v[3:]


def pose(raw: Raw) -> tuple[float | None, tuple[float, ...], tuple[float, ...], str]:
    """``PoseStamped`` → (stamp, position, quaternion x y z w, header frame_id)."""
    stamp, n, o = _header(raw)
    v = _D7.unpack_from(raw, o)
    return stamp, v[:3], v[3:], bytes(raw[16 : 16 + n]).decode()


@functools.lru_cache(maxsize=64)
def _doubles(n: int) -> struct.Struct:
    """The layout of ``n`` little-endian float64s (joint states and matrices repeat a few
    lengths, each compiled once)."""
    return struct.Struct(f"<{n}d")


def _f64s(raw: Raw, o: int) -> tuple[tuple[float, ...], int]:
    (n,) = _U32.unpack_from(raw, o)
    return _doubles(n).unpack_from(raw, o + 4), o + 4 + 8 * n


def joints(
    raw: Raw,
) -> tuple[float | None, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """``JointState`` → (stamp, position, velocity, effort); the names are skipped (the
    contract's names are given by order)."""
    stamp, _n, o = _header(raw)
    (count,) = _U32.unpack_from(raw, o)
    o += 4
    for _ in range(count):
        o += 4 + _U32.unpack_from(raw, o)[0]
    pos, o = _f64s(raw, o)
    vel, o = _f64s(raw, o)
    eff, _o = _f64s(raw, o)
    return stamp, pos, vel, eff


def matrix(raw: Raw) -> tuple[float, ...]:
    """``Float64MultiArray`` → its data; the layout (dimensions, offset) is skipped."""
    (dims,) = _U32.unpack_from(raw, 0)
    o = 4
    for _ in range(dims):
        o += 4 + _U32.unpack_from(raw, o)[0] + 8  # label, size, stride
    return _f64s(raw, o + 4)[0]  # after data_offset


def image(raw: Raw) -> tuple[float | None, str, Raw]:
    """``CompressedImage`` → (stamp, format, the image's bytes as a slice of ``raw``)."""
    stamp, _n, o = _header(raw)
    (n,) = _U32.unpack_from(raw, o)
    fmt = bytes(raw[o + 4 : o + 4 + n]).decode()
    o += 4 + n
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


def decode_error(where: str, msgtype: str, exc: Exception) -> WrongTypeError:
    """The one-line error of a message that does not decode as its type."""
    return WrongTypeError(f"{where}: a message that does not decode as {msgtype} ({exc})")


_OP_MSGDATA, _OP_CONNECTION = 2, 7
_RECORD_HEAD = struct.Struct("<II3sB")
"""A record's start where rosbag writes ``op`` first: header length (u32), the first field's
length (u32, 4), ``op=`` and the opcode (u8). Any other field order is looked for."""


def _op(buf: Raw, start: int, end: int) -> int:
    """The ``op`` field of the record header ``buf[start:end]`` (0 if it has none)."""
    pos = start
    while pos + 4 <= end:
        (n,) = _U32.unpack_from(buf, pos)
        if bytes(buf[pos + 4 : pos + 7]) == b"op=" and n == 4:
            return int(buf[pos + 7])
        pos += 4 + n
    return 0


def indexed_messages(reader: Any, connections: Sequence[Any]) -> Iterator[tuple[int, int, Raw]]:
    """(place of its connection in ``connections``, receive time ns, serialised message) of
    the messages of ``connections`` in an open ``rosbags.rosbag1.Reader``, in the order its
    ``messages`` gives: by time, ties by the connection's place, then by the connection's own
    index order.

    Reads the chunks through an ``mmap`` (uncompressed chunks are sliced, never copied); the
    messages are read-only ``memoryview`` slices of the map. Raises ``NotABagError`` where
    the index points at a record that is not message data."""
    columns = []
    for rank, c in enumerate(connections):
        entries = reader.indexes.get(c.id, [])
        if entries:
            arr = np.array(entries, dtype=np.int64).reshape(-1, 3)  # time, chunk_pos, offset
            columns.append(np.column_stack([arr, np.full(len(arr), rank, dtype=np.int64)]))
    if not columns:
        return
    table = np.concatenate(columns)
    order = np.lexsort((table[:, 3], table[:, 0]))  # stable: index order within a connection
    with open(reader.path, "rb") as f:
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        yield from _walk(reader, table[order].tolist(), memoryview(mm))
    except struct.error as exc:
        raise NotABagError(f"{reader.path}: a chunk cut short ({exc})") from exc
    finally:
        # Slices handed out may still be alive: the map then closes when the last one goes.
        with contextlib.suppress(BufferError):
            mm.close()


def _walk(reader: Any, rows: list[list[int]], view: memoryview) -> Iterator[tuple[int, int, Raw]]:
    chunks: dict[int, Raw] = {}
    head = _RECORD_HEAD.unpack_from
    u32 = _U32.unpack_from
    here: int = -1
    buf: Raw = view
    for t, chunk_pos, offset, rank in rows:
        if chunk_pos != here:
            got = chunks.get(chunk_pos)
            if got is None:
                if len(chunks) >= 4:
                    chunks.clear()
                info = reader.chunks[chunk_pos]
                raw = view[info.datapos : info.datapos + info.datasize]
                plain = info.decompressor(raw)
                got = chunks[chunk_pos] = raw if plain is raw else memoryview(plain)
            here, buf = chunk_pos, got
        pos = offset
        while True:
            hl, first, name, op = head(buf, pos)
            end = pos + 4 + hl
            if first != 4 or name != b"op=":
                op = _op(buf, pos + 4, end)
            (size,) = u32(buf, end)
            if op == _OP_CONNECTION:
                pos = end + 4 + size
                continue
            if op != _OP_MSGDATA:
                raise NotABagError(
                    f"{reader.path}: chunk at byte {chunk_pos}: no message data at the index's "
                    f"offset {offset}"
                )
            yield rank, t, buf[end + 4 : end + 4 + size]
            break
