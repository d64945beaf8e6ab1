"""The salvage scan: a session file's whole records, read from its start without its summary.

A file whose recorder crashed, whose disk filled, whose copy was cut or whose bytes changed has
no usable summary, or a chunk that no longer reads (``docs/session-file.md``, "Damage").
``SalvageScan`` reads its records in file order and yields every whole one: the header, schemas,
channels, metadata, attachments, each chunk (decompressed, CRC checked, its inner records
framed) and each message outside a chunk. It ends at the Data End record (or the footer) or at
the file's end.

A record that is incomplete, does not decompress, fails its CRC or does not parse is damage:
the scan skips it and resynchronises on the next valid record (``_resume``, the one place that
decides where reading goes on), so one flipped bit costs one chunk, not the rest of the file.
Every skipped byte range is kept in ``skipped`` with why, and for a skipped chunk the messages
and log-time span its message indexes (or its own header) say it held. ``damage`` is the first
damage; ``report()`` says how much was kept and what was lost. The data section's own CRC is
not checked: every chunk carries one.

Resynchronising: first at the end the damaged record claims (a flipped bit inside a chunk
leaves its length whole), else at the next offset that holds a valid record. Valid means: a
known top-level opcode with a length that fits the file (found with one regular-expression
search over the bytes, so offsets lengths of 4 GiB or more are not candidates), and for a chunk
that it decompresses and passes its CRC, for any other record that it parses and is followed by
another plausible record header (or the file's end). A loose message is not accepted once the
file has shown chunks (an uncompressed chunk's own messages must not be taken for loose ones).

Metadata records and attachments are checked against their checksums (``sessions.checksums``):
a mismatch is yielded all the same and listed in ``problems``, for the reader to warn or refuse.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Metadata, Schema

from sessions.checksums import attachment_crc_problem, metadata_crc_problem
from sessions.records import (
    MAGIC,
    RECORD_HEADER,
    Buffer,
    ChunkMessage,
    RecordDamageError,
    chunk_records,
    message_at,
    message_index_times,
    parse_record,
    read_chunk,
    record_at,
)


@dataclass
class Skipped:
    """A byte range the scan (or the reader) skipped as damaged."""

    start: int
    """Offset of the damaged record, bytes."""
    end: int
    """Offset where reading went on (the file's size if nothing valid followed), bytes."""
    why: str
    messages: int | None = None
    """Messages the skipped chunk held, where its message indexes say (None: unknown)."""
    first_ns: int | None = None
    last_ns: int | None = None
    """Log-time span of the skipped chunk's messages, ns (None: unknown)."""

    def add_index(self, first_ns: int, last_ns: int, n: int) -> None:
        """Count a message index's entries as lost messages of this range."""
        self.messages = (self.messages or 0) + n
        self.first_ns = first_ns if self.first_ns is None else min(self.first_ns, first_ns)
        self.last_ns = last_ns if self.last_ns is None else max(self.last_ns, last_ns)

    def describe(self) -> str:
        """``bytes A-B (why; N messages, log time T1-T2 s)``."""
        parts = [self.why]
        if self.messages is not None:
            parts.append(f"{self.messages} messages")
        if self.first_ns is not None and self.last_ns is not None:
            parts.append(f"log time {self.first_ns / 1e9:.3f}-{self.last_ns / 1e9:.3f} s")
        return f"bytes {self.start}-{self.end} ({'; '.join(parts)})"


@dataclass(frozen=True)
class SalvageReport:
    """How much of a damaged file was kept, and what was skipped."""

    kept_chunks: int
    kept_messages: int
    kept_seconds: float
    """Log-time span of the kept messages, s."""
    file_bytes: int
    kept_bytes: int
    """Bytes read as whole records: up to the end of the last one kept, less skipped ranges."""
    skipped: tuple[Skipped, ...] = ()

    @property
    def lost_messages(self) -> int | None:
        """Messages in skipped chunks, where known (None: some skipped range's count is unknown)."""
        counts = [s.messages for s in self.skipped]
        if any(c is None for c in counts):
            return None
        return sum(c for c in counts if c is not None)

    def describe(self) -> str:
        """One line for a warning, a report or a dataset's ``info.json``."""
        line = (
            f"kept {self.kept_messages} messages in {self.kept_chunks} whole chunks "
            f"({self.kept_seconds:.2f} s, {self.kept_bytes} of {self.file_bytes} bytes)"
        )
        if self.skipped:
            lost = self.lost_messages
            what = f"{lost} messages" if lost is not None else "messages"
            ranges = "; ".join(s.describe() for s in self.skipped[:5])
            more = f"; and {len(self.skipped) - 5} more" if len(self.skipped) > 5 else ""
            line += f"; lost {what} in {len(self.skipped)} skipped ranges: {ranges}{more}"
        return line


@dataclass(frozen=True)
class WholeChunk:
    """A chunk that decompressed and passed its CRC, with its inner records parsed.

    ``records`` are in file order (a channel before its first message); messages' ``data`` is
    ``b""`` when the scan was asked for no payloads.
    """

    offset: int
    """Byte offset of the chunk record in the file."""
    records: list[Schema | Channel | ChunkMessage]
    end: int = 0
    """Byte offset just past the chunk record."""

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

_KNOWN = frozenset(int(op) for op in Opcode)
_CANDIDATE = re.compile(rb"(?=[\x01-\x0f][\x00-\xff]{4}\x00\x00\x00\x00)", re.DOTALL)
"""Where a record of a known opcode with a length under 4 GiB could start."""
_CHUNK_TIMES = struct.Struct("<QQ")
"""A Chunk record's body opens with its messages' start and end log time, ns."""


def _name(opcode: int) -> str:
    """``attachment``, ``chunk``, ... for an opcode (its hex value if unknown)."""
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode {opcode:#x}"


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
        self.skipped: list[Skipped] = []
        """Every damaged range skipped, in file order."""
        self.problems: list[str] = []
        """Metadata and attachments that failed their checksum (yielded all the same)."""
        self.data_end = False
        """The scan reached the Data End record (or the footer)."""
        self.kept_end = len(MAGIC)
        """Offset just past the last whole record read."""
        self.kept_chunks = 0
        self.kept_messages = 0
        self._chunked = False
        self._lost: Skipped | None = None
        """The skipped chunk whose message indexes may follow."""
        self._first_ns: int | None = None
        self._last_ns: int | None = None

    @property
    def whole(self) -> bool:
        """Nothing was lost: the scan reached the data's end and skipped nothing."""
        return self.data_end and not self.skipped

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
                pos = self._resume(pos, exc)
                continue
            except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
                why = f"{_name(opcode)} record does not parse: {str(exc) or type(exc).__name__}"
                pos = self._resume(pos, RecordDamageError(pos, why))
                continue
            if opcode == Opcode.MESSAGE_INDEX and self._lost is not None:
                _cid, times = message_index_times(self._buf, body, end)
                if len(times):
                    self._lost.add_index(int(times.min()), int(times.max()), len(times))
            elif opcode != Opcode.MESSAGE_INDEX:
                self._lost = None
            self.kept_end = pos = end
            if record is not None:
                self._count(record)
                yield record

    # -- damage ------------------------------------------------------------------------------
    def _resume(self, pos: int, damage: RecordDamageError) -> int | None:
        """Where to go on after the damaged record at ``pos`` (None: nothing valid follows)."""
        if self.damage is None:
            self.damage = damage
        if pos >= self._size:
            return None  # the file ends on a record boundary, before its Data End
        claimed = self._claimed_end(pos)
        if claimed is not None and self._valid_at(claimed):
            nxt: int | None = claimed
        else:
            nxt = self._next_valid(pos + 1)
        lost = Skipped(pos, self._size if nxt is None else nxt, damage.why)
        if nxt is not None and nxt == claimed and self._buf[pos] != Opcode.CHUNK:
            lost.messages = 0  # one record, not a chunk: it held no messages
        self._chunk_header_times(pos, lost)
        self.skipped.append(lost)
        self._lost = lost
        return nxt

    def _claimed_end(self, pos: int) -> int | None:
        if pos + RECORD_HEADER.size > self._size:
            return None
        opcode, length = RECORD_HEADER.unpack_from(self._buf, pos)
        if opcode == Opcode.CHUNK:
            self._chunked = True
        end = pos + RECORD_HEADER.size + length
        return end if opcode in _KNOWN and end < self._size else None

    def _chunk_header_times(self, pos: int, lost: Skipped) -> None:
        """A damaged chunk's own start/end times, when they read as a plausible span."""
        body = pos + RECORD_HEADER.size
        if body + _CHUNK_TIMES.size > self._size or self._buf[pos] != Opcode.CHUNK:
            return
        start, end = _CHUNK_TIMES.unpack_from(self._buf, body)
        if 0 < start <= end and end - start < 86_400 * 10**9:
            lost.first_ns, lost.last_ns = start, end

    def _next_valid(self, start: int) -> int | None:
        """The first offset at or after ``start`` holding a valid record (None: none)."""
        found = _CANDIDATE.search(self._buf, start)
        while found is not None:
            pos = found.start()
            if self._valid_at(pos):
                return int(pos)
            found = _CANDIDATE.search(self._buf, pos + 1)
        return None

    def _plausible(self, pos: int) -> tuple[int, int, int] | None:
        if pos + RECORD_HEADER.size > self._size:
            return None
        opcode, length = RECORD_HEADER.unpack_from(self._buf, pos)
        body = pos + RECORD_HEADER.size
        if opcode not in _KNOWN or body + length > self._size:
            return None
        return opcode, body, body + length

    def _valid_at(self, pos: int) -> bool:
        """Whether a whole, valid record starts at ``pos`` (see the module's docstring)."""
        framed = self._plausible(pos)
        if framed is None:
            return False
        opcode, body, end = framed
        if opcode in (Opcode.HEADER, Opcode.MESSAGE) and (opcode == Opcode.HEADER or self._chunked):
            return False
        try:
            if opcode == Opcode.CHUNK:
                read_chunk(self._buf, pos, self._size)
                return True
            cls = _PARSED.get(opcode)
            if cls is not None:
                parse_record(cls, self._buf, body, end)
            elif opcode == Opcode.MESSAGE:
                message_at(self._buf, body, end, pos, False)
        except (RecordDamageError, McapError, struct.error, ValueError, UnicodeDecodeError):
            return False
        if opcode == Opcode.FOOTER:
            return bytes(self._buf[end : end + len(MAGIC)]) == MAGIC
        return end == self._size or self._plausible(end) is not None

    # -- records -----------------------------------------------------------------------------
    def _parse(self, opcode: int, pos: int, body: int, end: int) -> ScanRecord | None:
        buf = self._buf
        if opcode == Opcode.CHUNK:
            self._chunked = True
            _chunk, data, _end = read_chunk(buf, pos, self._size)
            records: list[Schema | Channel | ChunkMessage] = []
            for inner, ibody, iend in chunk_records(data, pos):
                if inner == Opcode.MESSAGE:
                    records.append(message_at(data, ibody, iend, pos, self._payloads))
                elif inner == Opcode.SCHEMA:
                    records.append(parse_record(Schema, data, ibody, iend))
                elif inner == Opcode.CHANNEL:
                    records.append(parse_record(Channel, data, ibody, iend))
            return WholeChunk(pos, records, end)
        if opcode == Opcode.MESSAGE:
            return LooseMessage(pos, message_at(buf, body, end, pos, self._payloads))
        cls = _PARSED.get(opcode)
        if cls is None:
            return None  # indexes, statistics and records this reader does not know
        parsed: ScanRecord = parse_record(cls, buf, body, end)
        if isinstance(parsed, Metadata):
            problem = metadata_crc_problem(parsed.name, dict(parsed.metadata))
            if problem is not None:
                self.problems.append(f"{problem} (record at byte {pos})")
        elif isinstance(parsed, Attachment):
            problem = attachment_crc_problem(parsed.name, buf, body, end)
            if problem is not None:
                self.problems.append(f"{problem} (record at byte {pos})")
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
        """What the scan kept and skipped (call after iterating)."""
        span = self.span_ns
        seconds = 0.0 if span is None else (span[1] - span[0]) / 1e9
        lost = sum(
            min(s.end, self.kept_end) - s.start for s in self.skipped if s.start < self.kept_end
        )
        return SalvageReport(
            self.kept_chunks,
            self.kept_messages,
            seconds,
            self._size,
            self.kept_end - lost,
            tuple(self.skipped),
        )
