"""Where everything is in a session file: schemas, channels, chunks, counts, metadata.

``index_from_summary`` builds it from an intact file's summary, its metadata and attachment
indexes and its message indexes, without decompressing a chunk (so opening is fast; ``acq
manifest`` opens every session). A damaged metadata record or attachment costs only itself, and
each is checked against its checksum (``sessions.checksums``); ``problems`` names those that
fail. ``index_from_scan`` builds it from the salvage scan when the file has no usable summary,
and says how much was kept and what was skipped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Header, Metadata, Schema

from sessions.checksums import attachment_crc_problem, metadata_crc_problem
from sessions.records import (
    Buffer,
    RecordDamageError,
    chunk_messages,
    message_index_times,
    parse_record,
    read_chunk,
    record_at,
)
from sessions.salvage import LooseMessage, SalvageReport, SalvageScan, WholeChunk


@dataclass(frozen=True)
class ChunkRef:
    """A chunk (or a message outside any chunk, ``loose``) at ``offset``, spanning these log
    times (ns)."""

    offset: int
    start_ns: int
    end_ns: int
    loose: bool = False
    length: int = 0
    """Bytes of the chunk record (0: unknown)."""
    messages: int | None = None
    """Messages in the chunk, where its message indexes say."""


@dataclass
class ChannelCount:
    """How many messages a channel has, and their first and last log time (ns)."""

    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, first_ns: int, last_ns: int, n: int) -> None:
        """Count ``n`` more messages spanning ``first_ns``..``last_ns``."""
        self.count += n
        self.first_ns = first_ns if self.first_ns is None else min(self.first_ns, first_ns)
        self.last_ns = last_ns if self.last_ns is None else max(self.last_ns, last_ns)


@dataclass
class FileIndex:
    """A session file's structure; ``salvage`` and ``damage`` are set for a damaged file."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    refs: list[ChunkRef] = field(default_factory=list)
    counts: dict[int, ChannelCount] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    salvage: SalvageReport | None = None
    damage: str = ""
    problems: list[str] = field(default_factory=list)
    """Metadata and attachments that are damaged or fail their checksum, one line each."""

    def count(self, cid: int, first_ns: int, last_ns: int, n: int) -> None:
        """Add ``n`` messages of channel ``cid``."""
        self.counts.setdefault(cid, ChannelCount()).add(first_ns, last_ns, n)


def index_from_summary(file: IO[bytes], buf: Buffer, size: int) -> FileIndex | None:
    """The index of an intact file, or None if it has no usable summary."""
    try:
        file.seek(0)
        summary = SeekingReader(file).get_summary()
    except (McapError, struct.error, ValueError, OSError, UnicodeDecodeError, KeyError):
        return None
    if summary is None or (not summary.chunk_indexes and summary.statistics is None):
        return None
    idx = FileIndex(schemas=dict(summary.schemas), channels=dict(summary.channels))
    try:
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length > size:
                return None
            n = _count_index(ci, buf, size, idx) if ci.message_index_offsets else None
            if ci.message_index_offsets and n is None:
                return None
            idx.refs.append(
                ChunkRef(
                    ci.chunk_start_offset,
                    ci.message_start_time,
                    ci.message_end_time,
                    length=ci.chunk_length,
                    messages=n,
                )
            )
        if summary.chunk_indexes and not any(
            ci.message_index_offsets for ci in summary.chunk_indexes
        ):
            for ref in idx.refs:  # no message indexes: count by reading the chunks once
                _chunk, data, _ = read_chunk(buf, ref.offset, size)
                for m in chunk_messages(data, ref.offset, payload=set(), ordered=False):
                    idx.count(m.channel_id, m.log_time_ns, m.log_time_ns, 1)
    except (RecordDamageError, McapError, struct.error, ValueError, UnicodeDecodeError):
        return None
    for mi in summary.metadata_indexes:
        _read_metadata(buf, mi.offset, size, mi.name, idx)
    for ai in summary.attachment_indexes:
        _read_attachment(buf, ai.offset, size, ai.name, idx)
    stats = summary.statistics
    if stats is not None and stats.message_count != sum(c.count for c in idx.counts.values()):
        return None  # messages outside chunks, or indexes that disagree: read it all
    return idx


def _indexed(buf: Buffer, offset: int, size: int, opcode: int, cls: Any) -> tuple[Any, int, int]:
    op, body, end = record_at(buf, offset, size)
    if op != opcode:
        raise RecordDamageError(offset, f"index points at opcode {op:#x}, expected {opcode:#x}")
    return parse_record(cls, buf, body, end), body, end


_DAMAGE = (RecordDamageError, McapError, struct.error, ValueError, UnicodeDecodeError)


def _read_metadata(buf: Buffer, offset: int, size: int, name: str, idx: FileIndex) -> None:
    """Add the metadata record the summary points at, or a problem naming it."""
    try:
        md: Metadata = _indexed(buf, offset, size, Opcode.METADATA, Metadata)[0]
    except _DAMAGE as exc:
        idx.problems.append(f"metadata record {name!r} at byte {offset} is damaged ({exc})")
        return
    idx.metadata[md.name] = dict(md.metadata)
    problem = metadata_crc_problem(md.name, idx.metadata[md.name])
    if problem is not None:
        idx.problems.append(f"{problem} (record at byte {offset})")


def _read_attachment(buf: Buffer, offset: int, size: int, name: str, idx: FileIndex) -> None:
    """Add the attachment the summary points at, or a problem naming it."""
    try:
        at, body, end = _indexed(buf, offset, size, Opcode.ATTACHMENT, Attachment)
    except _DAMAGE as exc:
        idx.problems.append(f"attachment {name!r} at byte {offset} is damaged ({exc})")
        return
    idx.attachments[at.name] = bytes(at.data)
    problem = attachment_crc_problem(at.name, buf, body, end)
    if problem is not None:
        idx.problems.append(f"{problem} (record at byte {offset})")


def _count_index(ci: Any, buf: Buffer, size: int, idx: FileIndex) -> int | None:
    """Add a chunk's message-index records to the per-channel counts; the chunk's message
    count (None: out of bounds)."""
    pos = ci.chunk_start_offset + ci.chunk_length
    end = pos + ci.message_index_length
    if end > size:
        return None
    n = 0
    while pos < end:
        op, body, rec_end = record_at(buf, pos, end)
        if op == Opcode.MESSAGE_INDEX:
            cid, times = message_index_times(buf, body, rec_end)
            if len(times):
                idx.count(cid, int(times.min()), int(times.max()), len(times))
                n += len(times)
        pos = rec_end
    return n


def index_from_scan(buf: Buffer, size: int) -> FileIndex:
    """The index of a file read by the salvage scan; ``salvage`` is set unless it was whole."""
    idx = FileIndex()
    scan = SalvageScan(buf, size, payloads=False)
    for record in scan:
        if isinstance(record, WholeChunk):
            times = []
            for inner in record.records:
                if isinstance(inner, Schema):
                    idx.schemas[inner.id] = inner
                elif isinstance(inner, Channel):
                    idx.channels[inner.id] = inner
                else:
                    idx.count(inner.channel_id, inner.log_time_ns, inner.log_time_ns, 1)
                    times.append(inner.log_time_ns)
            if times:
                idx.refs.append(
                    ChunkRef(
                        record.offset,
                        min(times),
                        max(times),
                        length=record.end - record.offset,
                        messages=len(times),
                    )
                )
        elif isinstance(record, LooseMessage):
            t = record.message.log_time_ns
            idx.refs.append(ChunkRef(record.offset, t, t, loose=True))
            idx.count(record.message.channel_id, t, t, 1)
        elif isinstance(record, Schema):
            idx.schemas[record.id] = record
        elif isinstance(record, Channel):
            idx.channels[record.id] = record
        elif isinstance(record, Metadata):
            idx.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            idx.attachments[record.name] = bytes(record.data)
        elif not isinstance(record, Header):  # pragma: no cover - ScanRecord is closed
            raise TypeError(f"unexpected record {type(record).__name__}")
    idx.problems.extend(scan.problems)
    if not scan.whole:
        idx.salvage = scan.report()
        idx.damage = str(scan.damage) if scan.damage is not None else "file ends early"
    return idx
