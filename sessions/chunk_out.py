"""The session writer's chunks, built in a ``bytearray`` and handed to ``mcap.writer.Writer``.

The MCAP library builds every Message record through a ``BytesIO`` and a handful of small
``struct.pack`` calls, and keeps its message index as a list of tuples: several microseconds a
message, the largest share of writing an imported session. ``ChunkOut`` packs each Message
record with one ``struct`` call into a ``bytearray`` and keeps each channel's index entries in an
``array``; ``write_chunk`` then writes the Chunk record and its Message Index records to the
library writer's stream and gives the library the Chunk Index and statistics it would have
kept, so its ``finish()`` writes the same summary. The bytes are the library's own (a test
writes the same messages both ways and compares the files): record layouts per the MCAP
specification, message indexes in the order each channel first appears in the chunk.

Reaches into ``Writer``'s private (name-mangled) fields: its stream, statistics, chunk
indexes and the chunk builder that ``register_schema`` / ``register_channel`` write into.
"""

from __future__ import annotations

import struct
import sys
from array import array
from typing import IO, Any

import zstandard
from isal import isal_zlib
from mcap.opcode import Opcode
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer

MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A Message record up to its data: opcode (u8), record length (u64), channel id (u16),
sequence (u32), log time ns (u64), publish time ns (u64)."""
_MESSAGE_FIXED = 22
"""Bytes of a Message record's body before its data."""
CHUNK_HEAD = struct.Struct("<BQQQQI")
"""A Chunk record up to its compression string: opcode (u8), record length (u64), message
start and end time ns (u64 each), uncompressed size (u64), uncompressed CRC-32 (u32)."""
MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
"""A Message Index record up to its entries: opcode (u8), record length (u64), channel id
(u16), entries' byte length (u32); then (log time ns u64, offset u64) per message."""
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")

_COMPRESSION_NAME = {CompressionType.NONE: "", CompressionType.ZSTD: "zstd"}


#: Payloads of at least this many bytes are kept by reference, not copied into the chunk.
BY_REFERENCE_BYTES = 64 * 1024


class ChunkOut:
    """The chunk in progress: its records (small ones packed into ``bytearray`` segments, large
    immutable payloads held as their own segments, uncopied) and each channel's message index.
    """

    def __init__(self) -> None:
        self.segments: list[bytes | bytearray | memoryview] = []
        """Finished segments of the records, in order; then ``tail``."""
        self.tail = bytearray()
        self.size = 0
        """Bytes of the records so far: the segments' and ``tail``'s."""
        self.index: dict[int, array[int]] = {}
        """Channel id → flat (log time ns, offset in the records) pairs, first-seen order: the
        messages' count and log-time span are read from it when the chunk closes."""

    def add_record(self, record: bytes) -> None:
        """A whole non-message record (a Schema or Channel) at the chunk's current end."""
        self.tail += record
        self.size += len(record)

    def add_small(self, channel_id: int, sequence: int, log_time_ns: int, data: bytes) -> None:
        """``add_message`` of one payload, always copied (a JSON message: the common case,
        kept short)."""
        entries = self.index.get(channel_id)
        if entries is None:
            entries = self.index[channel_id] = array("Q")
        size = self.size
        entries.append(log_time_ns)
        entries.append(size)
        tail = self.tail
        tail += MESSAGE_HEAD.pack(
            Opcode.MESSAGE,
            _MESSAGE_FIXED + len(data),
            channel_id,
            sequence,
            log_time_ns,
            log_time_ns,
        )
        tail += data
        self.size = size + MESSAGE_HEAD.size + len(data)

    def add_message(
        self, channel_id: int, sequence: int, log_time_ns: int, *parts: bytes | memoryview
    ) -> None:
        """A Message record whose data is ``parts`` joined; ``publish_time`` is
        ``log_time_ns``, as the session writer sets it. A large part that cannot change
        (``bytes``, a read-only ``memoryview``) is referenced until the chunk is written."""
        entries = self.index.get(channel_id)
        if entries is None:
            entries = self.index[channel_id] = array("Q")
        entries.append(log_time_ns)
        entries.append(self.size)
        size = 0
        for p in parts:
            size += len(p)
        tail = self.tail
        tail += MESSAGE_HEAD.pack(
            Opcode.MESSAGE, _MESSAGE_FIXED + size, channel_id, sequence, log_time_ns, log_time_ns
        )
        for p in parts:
            if len(p) >= BY_REFERENCE_BYTES and (
                isinstance(p, bytes) or (isinstance(p, memoryview) and p.readonly)
            ):
                self.segments.append(tail)
                self.segments.append(p)
                tail = self.tail = bytearray()
            else:
                tail += p
        self.size += MESSAGE_HEAD.size + size

    @property
    def messages(self) -> int:
        """Messages in the chunk."""
        return sum(len(entries) for entries in self.index.values()) // 2

    def span_ns(self) -> tuple[int, int]:
        """(earliest, latest) log time of the chunk's messages, ns; (0, 0) when it has none."""
        times = [entries[0::2] for entries in self.index.values() if entries]
        if not times:
            return 0, 0
        return min(min(t) for t in times), max(max(t) for t in times)

    def records(self) -> list[bytes | bytearray | memoryview]:
        """The chunk's records, as segments to write one after another."""
        return [*self.segments, self.tail]


def take_registered(writer: Writer, chunk: ChunkOut) -> None:
    """Move the Schema and Channel records that ``writer.register_*`` just put in the library's
    own chunk builder into ``chunk`` (where the library would have kept them: before the next
    message)."""
    builder: Any = getattr(writer, "_Writer__chunk_builder")  # noqa: B009 (name-mangled)
    if builder.count:
        chunk.add_record(builder.end())


class PlannedChunk:
    """A chunk whose place in the file and whose index entries are settled (the library writer
    already counts it), waiting to be written: ``write`` takes its CRC and writes its records,
    GIL-free work that may run on another thread, provided nothing else writes meanwhile."""

    def __init__(
        self,
        chunk: ChunkOut,
        span_ns: tuple[int, int],
        compression: str,
        stored: list[bytes | bytearray | memoryview],
        stored_size: int,
        index: bytes,
    ) -> None:
        self._raw = chunk.records()
        self._head = (*span_ns, chunk.size)
        self._name = compression.encode()
        self._stored = stored
        self._stored_size = stored_size
        self._index = index

    def write(self, stream: IO[bytes]) -> None:
        """Write the Chunk record and its Message Index records; raises what the stream raises
        (``OSError`` on a full disk)."""
        crc = 0
        for seg in self._raw:  # ISA-L's CRC-32 (the same value): some 14 times zlib's speed
            crc = isal_zlib.crc32(seg, crc)
        name = self._name
        length = 8 + 8 + 8 + 4 + 4 + len(name) + 8 + self._stored_size
        start_ns, end_ns, size = self._head
        stream.write(
            CHUNK_HEAD.pack(Opcode.CHUNK, length, start_ns, end_ns, size, crc)
            + _U32.pack(len(name))
            + name
            + _U64.pack(self._stored_size)
        )
        for seg in self._stored:
            stream.write(seg)
        stream.write(self._index)


def plan_chunk(
    writer: Writer, chunk: ChunkOut, compression: CompressionType
) -> PlannedChunk | None:
    """Settle ``chunk`` at the current end of ``writer``'s stream: compress it (zstd), give the
    library writer its Chunk Index and statistics as its ``flush`` would, and return what is
    left to write (``None``, and ``chunk`` kept, when it has no message: its records go out
    with the next one, as in the library). ``write`` must follow before anything else is
    written to the stream."""
    messages = chunk.messages
    if messages == 0:
        return None
    start_ns, end_ns = chunk.span_ns()  # before the index may be byte-swapped below
    w: Any = writer
    stream: IO[bytes] = w._Writer__stream
    stats = w._Writer__statistics
    name = _COMPRESSION_NAME[compression]
    stored = chunk.records()
    if name:
        stored = [zstandard.compress(b"".join(stored))]
    stored_size = sum(len(seg) for seg in stored)
    length = 8 + 8 + 8 + 4 + 4 + len(name.encode()) + 8 + stored_size
    start = stream.tell()
    index_start = start + 9 + length
    offsets: dict[int, int] = {}
    parts: list[bytes] = []
    pos = index_start
    for cid, entries in chunk.index.items():
        if sys.byteorder != "little":
            entries.byteswap()
        body = entries.tobytes()
        offsets[cid] = pos
        record = MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), cid, len(body))
        parts.append(record + body)
        pos += len(record) + len(body)
        stats.channel_message_counts[cid] += len(entries) // 2
    w._Writer__chunk_indices.append(
        ChunkIndex(
            message_start_time=start_ns,
            message_end_time=end_ns,
            chunk_start_offset=start,
            chunk_length=9 + length,
            message_index_offsets=offsets,
            message_index_length=pos - index_start,
            compression=name,
            compressed_size=stored_size,
            uncompressed_size=chunk.size,
        )
    )
    if stats.message_count == 0:
        stats.message_start_time = start_ns
    else:
        stats.message_start_time = min(stats.message_start_time, start_ns)
    stats.message_end_time = max(stats.message_end_time, end_ns)
    stats.message_count += messages
    stats.chunk_count += 1
    return PlannedChunk(chunk, (start_ns, end_ns), name, stored, stored_size, b"".join(parts))


def write_chunk(writer: Writer, chunk: ChunkOut, compression: CompressionType) -> ChunkOut:
    """Write ``chunk`` (if it holds a message) and its message indexes to ``writer``'s stream as
    the library's ``flush`` would; returns the next, empty chunk (or ``chunk`` itself, kept,
    when it has no message).

    Raises what the stream raises (``OSError`` on a full disk)."""
    planned = plan_chunk(writer, chunk, compression)
    if planned is None:
        return chunk
    planned.write(getattr(writer, "_Writer__stream"))  # noqa: B009 (name-mangled)
    return ChunkOut()
