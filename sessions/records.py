"""MCAP records at the byte level, for the session reader and the salvage scan.

Records are parsed with the MCAP library's codecs (``mcap.records``) and its opcodes. Two
layouts are unpacked here directly because they sit in loops over every message of a file,
where the library's per-field stream reads cost several times more than the rest of reading:
the fixed prefix of a Message record and the entries of a Message Index record. Their layouts
follow the MCAP specification and a test checks them against the library's own ``write``.

A damaged record raises ``RecordDamageError`` with the byte offset of the record it belongs to (for
a record inside a chunk: the chunk's offset), so a caller can report it and stop, or later skip
to the next whole chunk.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Iterator
from io import BytesIO
from operator import attrgetter
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from isal import isal_zlib
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Chunk

from sessions.errors import SessionError

Buffer = mmap.mmap | bytes

MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes that open (and close) every MCAP file."""

RECORD_HEADER = struct.Struct("<BQ")
"""Every record's framing: opcode (u8), body length in bytes (u64)."""
MESSAGE_PREFIX = struct.Struct("<HIQQ")
"""A Message record's body before its data: channel id (u16), sequence (u32), log time ns
(u64), publish time ns (u64)."""
MESSAGE_INDEX_PREFIX = struct.Struct("<HI")
"""A Message Index record's body before its entries: channel id (u16), entries' byte length
(u32); then 16-byte entries of log time ns (u64) and offset in the chunk's records (u64)."""


class RecordDamageError(SessionError):
    """A record at byte ``offset`` is incomplete or corrupt (``why`` says how)."""

    def __init__(self, offset: int, why: str) -> None:
        super().__init__(f"at byte {offset}: {why}")
        self.offset = offset
        self.why = why


class ChunkMessage(NamedTuple):
    """One message as stored: ``data`` is the JSON or protobuf payload, undecoded.

    ``data`` is ``b""`` where a caller asked for the message's timing only.
    """

    log_time_ns: int
    channel_id: int
    sequence: int
    publish_time_ns: int
    data: bytes


log_time_of = attrgetter("log_time_ns")
"""The sort and merge key of ``ChunkMessage``s: the log time, ns."""


def parse_record(cls: Any, buf: Buffer, body: int, end: int) -> Any:
    """Parse one record's body (``buf[body:end]``) with the MCAP library's codec ``cls``."""
    return cls.read(ReadDataStream(BytesIO(bytes(buf[body:end]))))


def record_at(buf: Buffer, offset: int, limit: int) -> tuple[int, int, int]:
    """(opcode, body start, body end) of the record at ``offset``; damage if it passes ``limit``."""
    if offset + RECORD_HEADER.size > limit:
        raise RecordDamageError(offset, "file ends inside a record header")
    opcode, length = RECORD_HEADER.unpack_from(buf, offset)
    body = offset + RECORD_HEADER.size
    end = body + length
    if end > limit:
        raise RecordDamageError(offset, f"record of {length} bytes cut off at the file's end")
    return opcode, body, end


def _decompress(offset: int, compression: str, data: bytes | memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        out: bytes = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        return out
    if compression == "lz4":
        try:
            import lz4.frame  # type: ignore[import-not-found,import-untyped,unused-ignore]
        except ImportError as exc:
            raise RecordDamageError(
                offset, "lz4 compression, but the lz4 package is not installed"
            ) from exc
        out_lz4: bytes = lz4.frame.decompress(data)
        return out_lz4
    raise RecordDamageError(offset, f"unknown chunk compression {compression!r}")


CHUNK_PREFIX = struct.Struct("<QQQII")
"""A Chunk record's body before its compression name: message start and end times ns (u64),
uncompressed size (u64), uncompressed CRC-32 (u32), the name's byte length (u32); then the name,
the compressed records' byte length (u64) and the compressed records."""


def chunk_header(buf: Buffer, offset: int, body: int, end: int) -> tuple[Chunk, int, int]:
    """The Chunk record whose body is ``buf[body:end]``, without its bytes (``data`` is ``b""``),
    and where its compressed records lie (start, end): read in place, not copied, because chunks
    are the bulk of a file."""
    size = CHUNK_PREFIX.size
    if end - body < size:
        raise RecordDamageError(offset, "chunk record too short")
    start_ns, end_ns, usize, crc, name_len = CHUNK_PREFIX.unpack_from(buf, body)
    pos = body + size
    if pos + name_len + 8 > end:
        raise RecordDamageError(offset, "chunk record too short for its compression name")
    try:
        compression = bytes(buf[pos : pos + name_len]).decode()
    except UnicodeDecodeError as exc:
        raise RecordDamageError(offset, f"chunk compression name is not UTF-8: {exc}") from exc
    pos += name_len
    (data_len,) = struct.unpack_from("<Q", buf, pos)
    pos += 8
    if pos + data_len > end:
        raise RecordDamageError(offset, "chunk records run past the chunk record's end")
    chunk = Chunk(
        compression=compression,
        data=b"",
        message_end_time=end_ns,
        message_start_time=start_ns,
        uncompressed_crc=crc,
        uncompressed_size=usize,
    )
    return chunk, pos, pos + data_len


class ChunkRecords(NamedTuple):
    """Where a chunk's records lie: ``buf[start:stop]``. For a compressed chunk ``buf`` is its
    decompressed bytes (``start`` 0); for an uncompressed one it is the file's own buffer, read
    in place, not copied (most of a session's bytes are uncompressed image chunks)."""

    buf: Buffer
    start: int
    stop: int


def load_chunk(
    buf: Buffer, offset: int, limit: int, *, verify: bool = True
) -> tuple[Chunk, ChunkRecords, int]:
    """The Chunk record at ``offset`` (its ``data`` left empty), where its records lie, and the
    record's end offset. ``verify=False`` skips the CRC, for a chunk whose CRC a reader already
    checked (the size is still checked).

    Raises ``RecordDamageError`` when the record is cut off, does not decompress to its stated size,
    or fails its CRC.
    """
    opcode, body, end = record_at(buf, offset, limit)
    if opcode != Opcode.CHUNK:
        raise RecordDamageError(offset, f"expected a chunk record, found opcode {opcode:#x}")
    chunk, start, stop = chunk_header(buf, offset, body, end)
    if chunk.compression == "":
        records = ChunkRecords(buf, start, stop)
    else:
        try:
            with memoryview(buf) as view, view[start:stop] as compressed:
                data = _decompress(offset, chunk.compression, compressed, chunk.uncompressed_size)
        except RecordDamageError:
            raise
        except Exception as exc:  # zstandard.ZstdError, lz4's errors, ...
            raise RecordDamageError(offset, f"chunk does not decompress: {exc}") from exc
        records = ChunkRecords(data, 0, len(data))
    size = records.stop - records.start
    if size != chunk.uncompressed_size:
        raise RecordDamageError(
            offset, f"chunk decompressed to {size} bytes, expected {chunk.uncompressed_size}"
        )
    if verify and chunk.uncompressed_crc != 0 and _crc32(records) != chunk.uncompressed_crc:
        raise RecordDamageError(offset, "chunk CRC mismatch")
    return chunk, records, end


def _crc32(records: ChunkRecords) -> int:
    """CRC-32 (zlib's) of the records, by ISA-L: a session is mostly image chunks, and ISA-L
    checks them about three times as fast as zlib."""
    if records.start == 0 and records.stop == len(records.buf):
        return int(isal_zlib.crc32(records.buf))
    with memoryview(records.buf) as view, view[records.start : records.stop] as part:
        return int(isal_zlib.crc32(part))


def read_chunk(buf: Buffer, offset: int, limit: int) -> tuple[Chunk, bytes, int]:
    """The Chunk record at ``offset`` (its ``data`` left empty), its decompressed records as
    bytes, and the record's end offset (``load_chunk``, copied out of ``buf`` when in place).

    Raises ``RecordDamageError`` when the record is cut off, does not decompress to its stated size,
    or fails its CRC.
    """
    chunk, records, end = load_chunk(buf, offset, limit)
    data = records.buf
    if records.start != 0 or records.stop != len(data) or not isinstance(data, bytes):
        data = bytes(data[records.start : records.stop])
    return chunk, data, end


def chunk_records(
    data: Buffer, offset: int, start: int = 0, stop: int | None = None
) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of each record inside the decompressed chunk at ``offset``
    whose records are ``data[start:stop]`` (positions are in ``data``)."""
    pos = start
    n = len(data) if stop is None else stop
    unpack = RECORD_HEADER.unpack_from
    while pos < n:
        if pos + RECORD_HEADER.size > n:
            raise RecordDamageError(offset, "record header cut off inside a chunk")
        opcode, length = unpack(data, pos)
        body = pos + RECORD_HEADER.size
        end = body + length
        if end > n:
            raise RecordDamageError(offset, "record cut off inside a chunk")
        yield opcode, body, end
        pos = end


def message_at(buf: Buffer, body: int, end: int, offset: int, payload: bool = True) -> ChunkMessage:
    """The Message record whose body is ``buf[body:end]`` (``offset``: where damage is reported)."""
    if end - body < MESSAGE_PREFIX.size:
        raise RecordDamageError(offset, "message record too short")
    cid, seq, log_ns, pub_ns = MESSAGE_PREFIX.unpack_from(buf, body)
    data = bytes(buf[body + MESSAGE_PREFIX.size : end]) if payload else b""
    return ChunkMessage(log_ns, cid, seq, pub_ns, data)


class LeftOut(NamedTuple):
    """A message whose bytes a read left out, and where they lie (``buf[start:stop]`` of the
    chunk's ``ChunkRecords``), so that a later read can take them without walking the chunk."""

    log_time_ns: int
    channel_id: int
    sequence: int
    publish_time_ns: int
    start: int
    stop: int


def chunk_messages(
    data: Buffer,
    offset: int,
    wanted: set[int] | None = None,
    payload: set[int] | None = None,
    *,
    ordered: bool = True,
    start: int = 0,
    stop: int | None = None,
    channels: set[int] | None = None,
    left_out: list[LeftOut] | None = None,
) -> list[ChunkMessage]:
    """The messages of a decompressed chunk (its records ``data[start:stop]``), sorted (stably)
    by log time unless not ``ordered`` (then in the order they were written).

    ``wanted``: channels to keep (None: all). ``payload``: channels whose bytes are sliced
    (None: all); the others get ``b""``, for reading timing without copying images.
    ``channels`` collects the channel of every message of the chunk (wanted or not);
    ``left_out`` collects where the kept messages without their bytes lie (in write order).
    """
    out: list[ChunkMessage] = []
    append = out.append
    size = MESSAGE_PREFIX.size
    unpack = MESSAGE_PREFIX.unpack_from
    header = RECORD_HEADER.unpack_from
    header_size = RECORD_HEADER.size
    message = int(Opcode.MESSAGE)
    new = tuple.__new__  # the NamedTuple's own __new__ is a Python call per message
    last_cid = -1  # messages of a channel come in runs: the set is added to once a run
    # chunk_records' walk, written out here: this loop runs once a message of every read.
    pos = start
    n = len(data) if stop is None else stop
    while pos < n:
        if pos + header_size > n:
            raise RecordDamageError(offset, "record header cut off inside a chunk")
        opcode, length = header(data, pos)
        body = pos + header_size
        pos = end = body + length
        if end > n:
            raise RecordDamageError(offset, "record cut off inside a chunk")
        if opcode != message:
            continue
        if length < size:
            raise RecordDamageError(offset, "message record too short inside a chunk")
        cid, seq, log_ns, pub_ns = unpack(data, body)
        if channels is not None and cid != last_cid:
            channels.add(cid)
            last_cid = cid
        if wanted is not None and cid not in wanted:
            continue
        if payload is None or cid in payload:
            item = data[body + size : end]
        else:
            item = b""
            if left_out is not None:
                left_out.append(new(LeftOut, (log_ns, cid, seq, pub_ns, body + size, end)))
        append(new(ChunkMessage, (log_ns, cid, seq, pub_ns, item)))
    if ordered:
        out.sort(key=log_time_of)
    return out


def message_index_times(buf: Buffer, body: int, end: int) -> tuple[int, npt.NDArray[np.uint64]]:
    """(channel id, log times ns) of the Message Index record whose body is ``buf[body:end]``."""
    cid, nbytes = MESSAGE_INDEX_PREFIX.unpack_from(buf, body)
    start = body + MESSAGE_INDEX_PREFIX.size
    n = min(nbytes, end - start) // 16
    raw = bytes(buf[start : start + 16 * n])
    return cid, np.frombuffer(raw, dtype="<u8")[0::2]
