"""``acq recover``: make a finished session file out of a truncated one.

A recorder killed with SIGKILL (or a full disk, or a power cut) leaves ``NAME.mcap.partial``:
the header, the metadata and attachments written at the start, and every chunk flushed so far,
then perhaps half a chunk. Recovery reads it with the salvage scan (``sessions.salvage``, the
same one the reader uses), which keeps every whole record and skips those that are cut off or
corrupt (a chunk is only kept when it decompresses and its CRC matches), going on at the next
valid record. It writes what it kept through a fresh writer, with the original schemas,
channels, metadata and attachments, and a new summary. What it kept is reported as the
log-time span of the messages and their count per topic, and what it skipped as byte ranges
(with the messages and log times of a skipped chunk, where the file's indexes tell).
"""

from __future__ import annotations

import mmap
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Metadata, Schema
from mcap.writer import CompressionType, Writer

from sessions.errors import RecoveryError, SessionExistsError, SessionWriteError
from sessions.files import MCAP_SUFFIX, PARTIAL_SUFFIX, PROFILE, free_space
from sessions.records import ChunkMessage
from sessions.salvage import LooseMessage, SalvageScan, ScanRecord, Skipped, WholeChunk


@dataclass
class RecoveryReport:
    """What ``recover_session`` kept."""

    source: Path
    output: Path
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    metadata: int = 0
    attachments: int = 0
    complete: bool = False
    """The source's data section was whole (the scan reached its end): nothing was lost."""
    stopped_at: str = ""
    """Why reading stopped before the end of the data (the truncation), if it did."""
    bytes_read: int = 0
    """Bytes of the source up to the end of the last whole record kept."""
    bytes_total: int = 0
    skipped: list[Skipped] = field(default_factory=list)
    """Damaged byte ranges the scan skipped (it went on at the next valid record)."""
    problems: list[str] = field(default_factory=list)
    """Metadata and attachments that failed their checksum; such an attachment is not copied
    (the new file would give it a fresh, matching CRC), such metadata keeps its stale key."""

    @property
    def kept_s(self) -> float:
        """Seconds of log time between the first and last message kept."""
        if self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        return (self.last_log_time_ns - self.first_log_time_ns) / 1e9


def default_output(source: Path) -> Path:
    """``NAME.mcap`` for ``NAME.mcap.partial``; ``NAME.recovered.mcap`` for ``NAME.mcap``."""
    if source.name.endswith(PARTIAL_SUFFIX):
        return source.with_name(source.name[: -len(PARTIAL_SUFFIX)])
    name = source.name
    stem = name[: -len(MCAP_SUFFIX)] if name.endswith(MCAP_SUFFIX) else name
    return source.with_name(f"{stem}.recovered{MCAP_SUFFIX}")


def recover_session(
    source: Path, output: Path | None = None, *, chunk_size_bytes: int = 4 * 1024 * 1024
) -> RecoveryReport:
    """Write every whole record of ``source`` into ``output`` (default: ``default_output``).

    Refuses to overwrite ``output``. Messages keep their channel, log and publish time and
    sequence; schemas, channels, metadata and attachments are copied as they were.
    """
    source = Path(source)
    output = Path(output) if output is not None else default_output(source)
    if output.exists():
        raise SessionExistsError(f"{output}: already exists; not overwriting")
    if output.resolve() == source.resolve():
        raise RecoveryError(f"{source}: output would overwrite the source")
    report = RecoveryReport(source=source, output=output)
    try:
        report.bytes_total = source.stat().st_size
        src = open(source, "rb")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise RecoveryError(f"{source}: cannot read: {exc.strerror}") from exc
    tmp = output.with_name(output.name + ".recovering")
    try:
        if report.bytes_total == 0:
            raise RecoveryError(f"{source}: not a readable MCAP file (empty)")
        with mmap.mmap(src.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            scan = SalvageScan(buf, report.bytes_total)
            records = iter(scan)
            first = next(records, None)
            if first is None:
                why = str(scan.damage) if scan.damage is not None else "empty"
                raise RecoveryError(f"{source}: not a readable MCAP file ({why})")
            if not isinstance(first, Header):
                raise RecoveryError(f"{source}: no MCAP header")
            _rewrite(first, _checked(records, scan), tmp, report, chunk_size_bytes)
            report.complete = scan.whole
            report.stopped_at = "" if scan.damage is None else str(scan.damage)
            report.bytes_read = scan.report().kept_bytes
            report.skipped = list(scan.skipped)
            report.problems = list(scan.problems)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        src.close()
    if report.messages == 0:
        tmp.unlink(missing_ok=True)
        raise RecoveryError(
            f"{source}: no whole chunk of messages to keep ({report.stopped_at or 'empty'})"
        )
    if output.exists():
        tmp.unlink(missing_ok=True)
        raise SessionExistsError(f"{output}: appeared while recovering; not overwriting")
    os.replace(tmp, output)
    return report


def _checked(records: Iterable[ScanRecord], scan: SalvageScan) -> Iterator[ScanRecord]:
    """``records`` without the attachments that failed their CRC (the scan lists them)."""
    seen = 0
    for record in records:
        failed = len(scan.problems) > seen
        seen = len(scan.problems)
        if failed and isinstance(record, Attachment):
            continue
        yield record


class _Rewriter:
    """Copies scanned records into ``writer``, renumbering schemas and channels as it goes."""

    def __init__(self, writer: Writer, report: RecoveryReport) -> None:
        self.writer = writer
        self.report = report
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.topics: dict[int, str] = {}
        self.pending: dict[int, Channel] = {}

    def schema(self, record: Schema) -> None:
        if record.id not in self.schema_ids:
            self.schema_ids[record.id] = self.writer.register_schema(
                record.name, record.encoding, record.data
            )

    def message(self, record: ChunkMessage) -> None:
        cid = self.channel_ids.get(record.channel_id)
        if cid is None:
            channel = self.pending.get(record.channel_id)
            if channel is None:
                return  # a message of a channel never seen: cannot be decoded
            cid = self.writer.register_channel(
                channel.topic,
                channel.message_encoding,
                self.schema_ids.get(channel.schema_id, 0),
                dict(channel.metadata),
            )
            self.channel_ids[record.channel_id] = cid
            self.topics[record.channel_id] = channel.topic
        self.writer.add_message(
            channel_id=cid,
            log_time=record.log_time_ns,
            publish_time=record.publish_time_ns,
            data=record.data,
            sequence=record.sequence,
        )
        report = self.report
        topic = self.topics[record.channel_id]
        report.per_topic[topic] = report.per_topic.get(topic, 0) + 1
        report.messages += 1
        t = record.log_time_ns
        if report.first_log_time_ns is None or t < report.first_log_time_ns:
            report.first_log_time_ns = t
        if report.last_log_time_ns is None or t > report.last_log_time_ns:
            report.last_log_time_ns = t

    def record(self, record: ScanRecord) -> None:
        if isinstance(record, Schema):
            self.schema(record)
        elif isinstance(record, Channel):
            self.pending[record.id] = record
        elif isinstance(record, WholeChunk):
            for inner in record.records:
                if isinstance(inner, ChunkMessage):
                    self.message(inner)
                else:
                    self.record(inner)
        elif isinstance(record, LooseMessage):
            self.message(record.message)
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, dict(record.metadata))
            self.report.metadata += 1
        elif isinstance(record, Attachment):
            self.writer.add_attachment(
                create_time=record.create_time,
                log_time=record.log_time,
                name=record.name,
                media_type=record.media_type,
                data=record.data,
            )
            self.report.attachments += 1


def _rewrite(
    header: Header,
    records: Iterable[ScanRecord],
    tmp: Path,
    report: RecoveryReport,
    chunk_size_bytes: int,
) -> None:
    try:
        out = open(tmp, "xb")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise SessionWriteError(
            f"{tmp}: cannot create: {exc.strerror} ({free_space(tmp)})"
        ) from exc
    failure: OSError | None = None
    try:
        writer = Writer(out, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile or PROFILE, library=header.library)
        rewriter = _Rewriter(writer, report)
        for record in records:
            rewriter.record(record)
        writer.finish()  # type: ignore[no-untyped-call]
    except OSError as exc:
        failure = exc
    finally:
        try:
            out.close()  # flushes the buffer: a full disk can fail here too
        except OSError as exc:
            failure = failure or exc
    if failure is not None:
        why = failure.strerror or str(failure)
        raise SessionWriteError(
            f"{tmp}: writing failed: {why} ({free_space(tmp)}); the source is unchanged"
        ) from failure
