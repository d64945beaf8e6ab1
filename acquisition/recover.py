"""``acq recover``: make a finished session file out of a truncated one.

A recorder killed with SIGKILL (or a full disk, or a power cut) leaves ``NAME.mcap.partial``:
the header, the metadata and attachments written at the start, and every chunk flushed so far,
then perhaps half a chunk. Recovery reads the records in order with the MCAP library's stream
reader until the first one that does not parse (the truncation; a chunk is only taken when it
is whole and its CRC matches) and writes everything before it through a fresh writer, with the
original schemas, channels, metadata and attachments, and a new summary. What it kept is
reported as the log-time span of the messages and their count per topic.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from acquisition.errors import AcquisitionError, SessionExistsError, SessionWriteError
from acquisition.writer import PARTIAL_SUFFIX, PROFILE


class RecoveryError(AcquisitionError):
    """A file that cannot be recovered (not MCAP at all, or nothing readable in it)."""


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
    """The source had its footer: nothing was lost."""
    stopped_at: str = ""
    """Why reading stopped before the footer (the truncation), if it did."""
    bytes_read: int = 0
    bytes_total: int = 0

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
    stem = source.name[:-5] if source.name.endswith(".mcap") else source.name
    return source.with_name(f"{stem}.recovered.mcap")


class _CountingReader:
    """A read-only stream that counts bytes consumed (to say where reading stopped)."""

    def __init__(self, raw: IO[bytes]) -> None:
        self._raw = raw
        self.count = 0

    def read(self, n: int = -1) -> bytes:
        data = self._raw.read(n)
        self.count += len(data)
        return data


def _records(stream: Any, report: RecoveryReport) -> Iterator[Any]:
    reader = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 31)
    iterator = iter(reader.records)
    while True:
        try:
            record = next(iterator)
        except StopIteration:
            return
        except (McapError, struct.error, EOFError, ValueError, zlib.error, MemoryError) as exc:
            report.stopped_at = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            return
        except Exception as exc:  # zstandard raises its own error type
            report.stopped_at = f"{type(exc).__name__}: {exc}"
            return
        yield record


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
        counting = _CountingReader(src)
        records = _records(counting, report)
        try:
            first = next(records)
        except StopIteration:
            raise RecoveryError(
                f"{source}: not a readable MCAP file ({report.stopped_at or 'empty'})"
            ) from None
        if not isinstance(first, Header):
            raise RecoveryError(f"{source}: no MCAP header")
        _rewrite(first, records, tmp, report, chunk_size_bytes)
        report.bytes_read = counting.count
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


def _rewrite(
    header: Header,
    records: Iterator[Any],
    tmp: Path,
    report: RecoveryReport,
    chunk_size_bytes: int,
) -> None:
    try:
        out = open(tmp, "xb")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise SessionWriteError(f"{tmp}: cannot create: {exc.strerror}") from exc
    try:
        writer = Writer(out, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile or PROFILE, library=header.library)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        topics: dict[int, str] = {}
        pending: dict[int, Channel] = {}
        for record in records:
            if isinstance(record, Schema):
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data
                    )
            elif isinstance(record, Channel):
                pending[record.id] = record
            elif isinstance(record, Message):
                cid = channel_ids.get(record.channel_id)
                if cid is None:
                    channel = pending.get(record.channel_id)
                    if channel is None:
                        continue  # a message of a channel never seen: cannot be decoded
                    cid = writer.register_channel(
                        channel.topic,
                        channel.message_encoding,
                        schema_ids.get(channel.schema_id, 0),
                        dict(channel.metadata),
                    )
                    channel_ids[record.channel_id] = cid
                    topics[record.channel_id] = channel.topic
                writer.add_message(
                    channel_id=cid,
                    log_time=record.log_time,
                    publish_time=record.publish_time,
                    data=record.data,
                    sequence=record.sequence,
                )
                topic = topics[record.channel_id]
                report.per_topic[topic] = report.per_topic.get(topic, 0) + 1
                report.messages += 1
                t = record.log_time
                if report.first_log_time_ns is None or t < report.first_log_time_ns:
                    report.first_log_time_ns = t
                if report.last_log_time_ns is None or t > report.last_log_time_ns:
                    report.last_log_time_ns = t
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                report.metadata += 1
            elif isinstance(record, Attachment):
                writer.add_attachment(
                    create_time=record.create_time,
                    log_time=record.log_time,
                    name=record.name,
                    media_type=record.media_type,
                    data=record.data,
                )
                report.attachments += 1
            elif isinstance(record, Footer):
                report.complete = True
        writer.finish()  # type: ignore[no-untyped-call]
    except OSError as exc:
        raise SessionWriteError(f"{tmp}: writing failed: {exc.strerror}") from exc
    finally:
        out.close()
