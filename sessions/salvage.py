"""The salvage scan: a session file's whole records, read from its start without its summary.

A file whose recorder crashed, whose disk filled or whose copy was cut has no usable summary
(``docs/session-file.md``, "Damage"). ``SalvageScan`` reads its records in file order and yields
every whole one: the header, schemas, channels, metadata, attachments, each chunk (decompressed,
CRC checked, its inner records framed) and each message outside a chunk. It stops at the Data
End record (the data section was whole) or at the first record that is incomplete, does not
decompress or fails its CRC; ``damage`` then says where and why, and ``report()`` how much was
kept. The data section's own CRC is not checked: every chunk carries one.

Both the reader (a file without a usable summary) and ``acq recover`` read damaged files through
this one scan. Where reading resumes after damage is decided in one place, ``_resume``: today it
stops, and a scan that skips a damaged chunk and goes on from the next whole one changes only it.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Metadata, Schema

from sessions.records import (
    MAGIC,
    Buffer,
    ChunkMessage,
    RecordDamageError,
    chunk_records,
    message_at,
    parse_record,
    read_chunk,
    record_at,
)


@dataclass(frozen=True)
class SalvageReport:
    """How much of a damaged file was kept."""

    kept_chunks: int
    kept_messages: int
    kept_seconds: float
    """Log-time span of the kept messages, s."""
    file_bytes: int
    kept_bytes: int
    """Bytes from the file's start up to the end of the last whole record kept."""

    def describe(self) -> str:
        """One line for a warning or a report."""
        return (
            f"kept {self.kept_messages} messages in {self.kept_chunks} whole chunks "
            f"({self.kept_seconds:.2f} s, {self.kept_bytes} of {self.file_bytes} bytes)"
        )


@dataclass(frozen=True)
class WholeChunk:
    """A chunk that decompressed and passed its CRC, with its inner records parsed.

    ``records`` are in file order (a channel before its first message); messages' ``data`` is
    ``b""`` when the scan was asked for no payloads.
    """

    offset: int
    """Byte offset of the chunk record in the file."""
    records: list[Schema | Channel | ChunkMessage]

    @property
    def messages(self) -> list[ChunkMessage]:
        """The chunk's messages, in the order they were written."""
        return [r for r in self.records if isinstance(r, ChunkMessage)]


@dataclass(frozen=True)
class LooseMessage:
    """A message record outside any chunk (an unchunked MCAP writer's output)."""

    offset: int
    message: ChunkMessage


ScanRecord = Header | Schema | Channel | Metadata | Attachment | WholeChunk | LooseMessage
"""What the scan yields, in file order."""

_PARSED: dict[int, type] = {
    Opcode.HEADER: Header,
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
    Opcode.ATTACHMENT: Attachment,
}


class SalvageScan:
    """One pass over ``buf`` (``size`` bytes) from its start; iterate it once.

    ``payloads=False`` leaves every message's ``data`` empty (timing and counts only).
    """

    def __init__(self, buf: Buffer, size: int, *, payloads: bool = True) -> None:
        self._buf = buf
        self._size = size
        self._payloads = payloads
        self.damage: RecordDamageError | None = None
        """The first damaged record, or None."""
        self.data_end = False
        """The scan reached the Data End record (or the footer): no data record was lost."""
        self.kept_end = len(MAGIC)
        """Offset just past the last whole record read."""
        self.kept_chunks = 0
        self.kept_messages = 0
        self._first_ns: int | None = None
        self._last_ns: int | None = None

    def __iter__(self) -> Iterator[ScanRecord]:
        if bytes(self._buf[: len(MAGIC)]) != MAGIC:
            self.damage = RecordDamageError(0, "not an MCAP file (wrong magic bytes)")
            return
        pos: int | None = len(MAGIC)
        while pos is not None:
            try:
                opcode, body, end = record_at(self._buf, pos, self._size)
                if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    self.kept_end = end
                    self.data_end = True
                    return
                record = self._parse(opcode, pos, body, end)
            except RecordDamageError as exc:
                pos = self._resume(exc)
                continue
            except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
                pos = self._resume(RecordDamageError(pos, str(exc) or type(exc).__name__))
                continue
            self.kept_end = pos = end
            if record is not None:
                self._count(record)
                yield record

    def _resume(self, damage: RecordDamageError) -> int | None:
        """Where to go on after ``damage`` (None: stop). Only the first damage is kept."""
        if self.damage is None:
            self.damage = damage
        return None

    def _parse(self, opcode: int, pos: int, body: int, end: int) -> ScanRecord | None:
        buf = self._buf
        if opcode == Opcode.CHUNK:
            _chunk, data, _end = read_chunk(buf, pos, self._size)
            records: list[Schema | Channel | ChunkMessage] = []
            for inner, ibody, iend in chunk_records(data, pos):
                if inner == Opcode.MESSAGE:
                    records.append(message_at(data, ibody, iend, pos, self._payloads))
                elif inner == Opcode.SCHEMA:
                    records.append(parse_record(Schema, data, ibody, iend))
                elif inner == Opcode.CHANNEL:
                    records.append(parse_record(Channel, data, ibody, iend))
            return WholeChunk(pos, records)
        if opcode == Opcode.MESSAGE:
            return LooseMessage(pos, message_at(buf, body, end, pos, self._payloads))
        cls = _PARSED.get(opcode)
        if cls is None:
            return None  # indexes, statistics and records this reader does not know
        parsed: ScanRecord = parse_record(cls, buf, body, end)
        return parsed

    def _count(self, record: ScanRecord) -> None:
        if isinstance(record, WholeChunk):
            self.kept_chunks += 1
            messages = record.messages
            if messages:
                self._time(min(m.log_time_ns for m in messages))
                self._time(max(m.log_time_ns for m in messages))
            self.kept_messages += len(messages)
        elif isinstance(record, LooseMessage):
            self.kept_messages += 1
            self._time(record.message.log_time_ns)

    def _time(self, t: int) -> None:
        self._first_ns = t if self._first_ns is None or t < self._first_ns else self._first_ns
        self._last_ns = t if self._last_ns is None or t > self._last_ns else self._last_ns

    @property
    def span_ns(self) -> tuple[int, int] | None:
        """(first, last) log time of the messages kept so far, ns; None before any."""
        if self._first_ns is None or self._last_ns is None:
            return None
        return self._first_ns, self._last_ns

    def report(self) -> SalvageReport:
        """What the scan kept (call after iterating)."""
        span = self.span_ns
        seconds = 0.0 if span is None else (span[1] - span[0]) / 1e9
        return SalvageReport(
            self.kept_chunks, self.kept_messages, seconds, self._size, self.kept_end
        )
