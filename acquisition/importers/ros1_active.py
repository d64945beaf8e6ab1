"""A forward scan of an unindexed ROS 1 bag (``.bag.active`` left by a killed ``rosbag record``).

``rosbag record`` writes the index (connection and chunk-info records) only when it closes the
bag, so ``rosbags`` cannot open a bag whose recorder was killed. Its chunks are all there
though. The ROS 1 bag format 2.0 (wiki.ros.org/Bags/Format/2.0):

- the magic line ``#ROSBAG V2.0\\n``, then records, each
  ``uint32 header_len | header | uint32 data_len | data`` (little-endian);
- a header is fields ``uint32 field_len | name=value``; field ``op`` (1 byte) is the record kind:
  ``0x03`` bag header, ``0x05`` chunk (fields ``compression`` none/bz2/lz4 and ``size``, the
  uncompressed size; data: connection and message records), ``0x07`` connection (field ``conn``;
  data: a header with ``topic``, ``type``, ``md5sum``, ``message_definition``), ``0x02`` message
  (fields ``conn`` and ``time`` = uint32 sec, uint32 nsec; data: the serialised message),
  ``0x04`` index data and ``0x06`` chunk info (skipped here).

This reads chunk by chunk (memory: one chunk) and stops at the first record that is cut off.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import lz4.frame

from acquisition.importers.errors import NotABagError

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG_DATA = 0x02
OP_BAG_HEADER = 0x03
OP_CHUNK = 0x05
OP_CONNECTION = 0x07

_U32 = struct.Struct("<I")  # lengths, connection ids
_TIME = struct.Struct("<II")  # sec, nsec


class TruncatedError(Exception):
    """A record runs past the end of the bytes available."""


def parse_header(data: bytes) -> dict[str, bytes]:
    """A record header → {field name: raw value}."""
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < len(data):
        if pos + 4 > len(data):
            raise TruncatedError
        (n,) = _U32.unpack_from(data, pos)
        pos += 4
        if pos + n > len(data):
            raise TruncatedError
        name, sep, value = data[pos : pos + n].partition(b"=")
        if not sep:
            raise ValueError(f"header field without '=' at byte {pos}")
        fields[name.decode()] = value
        pos += n
    return fields


def read_record(buf: bytes, pos: int) -> tuple[dict[str, bytes], bytes, int]:
    """The record at ``pos`` of ``buf``: (header fields, data, position after it)."""
    if pos + 4 > len(buf):
        raise TruncatedError
    (hlen,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + hlen + 4 > len(buf):
        raise TruncatedError
    header = parse_header(buf[pos : pos + hlen])
    pos += hlen
    (dlen,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + dlen > len(buf):
        raise TruncatedError
    return header, buf[pos : pos + dlen], pos + dlen


def _read_file_record(f: IO[bytes]) -> tuple[dict[str, bytes], bytes] | None:
    """The next top-level record of the file, or ``None`` at its end or a cut-off record."""
    raw = f.read(4)
    if len(raw) < 4:
        return None
    (hlen,) = _U32.unpack(raw)
    header_bytes = f.read(hlen)
    raw = f.read(4)
    if len(header_bytes) < hlen or len(raw) < 4:
        return None
    (dlen,) = _U32.unpack(raw)
    data = f.read(dlen)
    if len(data) < dlen:
        return None
    try:
        return parse_header(header_bytes), data
    except (TruncatedError, ValueError):
        return None


@dataclass(frozen=True)
class Ros1Connection:
    """A connection as its record declares it (``msgtype`` as written, e.g. ``pkg/Type``)."""

    conn: int
    topic: str
    msgtype: str
    msgdef: str
    md5sum: str


@dataclass
class ScanResult:
    """What the scan found besides the messages: whole chunks read, and why it stopped."""

    chunks: int = 0
    stopped: str = ""
    connections: dict[int, Ros1Connection] = field(default_factory=dict)


def _decompress(kind: bytes, data: bytes, size: int) -> bytes:
    if kind == b"none":
        return data
    if kind == b"bz2":
        return bz2.decompress(data)
    if kind == b"lz4":
        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unknown chunk compression {kind.decode(errors='replace')!r}")


def _connection(header: dict[str, bytes], data: bytes) -> Ros1Connection:
    (conn,) = _U32.unpack(header["conn"])
    inner = parse_header(data)
    return Ros1Connection(
        conn=conn,
        topic=header["topic"].decode(),
        msgtype=inner["type"].decode(),
        msgdef=inner.get("message_definition", b"").decode(),
        md5sum=inner.get("md5sum", b"").decode(),
    )


def check_magic(path: Path) -> None:
    """Refuse a file that does not start like a ROS 1 bag."""
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise NotABagError(f"{path}: not a ROS 1 bag (no '#ROSBAG V2.0' line)")


def scan(path: Path, result: ScanResult) -> Iterator[tuple[Ros1Connection, int, bytes]]:
    """(connection, receive time ns, serialised message) for every message of every whole chunk.

    ``result`` is filled as the scan goes (connections, chunks read, why it stopped).
    """
    check_magic(path)
    size_bytes = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(len(MAGIC))
        while True:
            start = f.tell()
            rec = _read_file_record(f)
            if rec is None:
                if start < size_bytes:
                    result.stopped = f"a record cut off at byte {start} of {size_bytes}"
                return
            header, data = rec
            op = header.get("op", b"\x00")[0]
            if op == OP_CONNECTION:
                c = _connection(header, data)
                result.connections[c.conn] = c
            elif op == OP_CHUNK:
                (size,) = _U32.unpack(header["size"])
                try:
                    body = _decompress(header.get("compression", b"none"), data, size)
                except (OSError, ValueError, RuntimeError) as exc:
                    result.stopped = f"chunk {result.chunks + 1} cannot be decompressed ({exc})"
                    return
                if len(body) != size:
                    result.stopped = f"chunk {result.chunks + 1} is incomplete"
                    return
                yield from _chunk_messages(body, result)
                result.chunks += 1


def _chunk_messages(body: bytes, result: ScanResult) -> Iterator[tuple[Ros1Connection, int, bytes]]:
    pos = 0
    while pos < len(body):
        try:
            header, data, pos = read_record(body, pos)
        except (TruncatedError, ValueError):
            return
        op = header.get("op", b"\x00")[0]
        if op == OP_CONNECTION:
            c = _connection(header, data)
            result.connections[c.conn] = c
        elif op == OP_MSG_DATA:
            (conn,) = _U32.unpack(header["conn"])
            sec, nsec = _TIME.unpack(header["time"])
            connection = result.connections.get(conn)
            if connection is not None:
                yield connection, sec * 1_000_000_000 + nsec, data
