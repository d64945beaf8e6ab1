"""Reading session files (``docs/session-file.md``): metadata, topics, messages, arrays.

``SessionReader`` opens a file in two ways:

* an intact file (footer and summary readable): metadata, attachments and per-topic counts and
  time spans come from the summary and the indexes (``sessions.index``), without decompressing a
  single chunk, so opening is fast (``acq manifest`` relies on it);
* a truncated or damaged file (no usable summary): the salvage scan (``sessions.salvage``) keeps
  every whole record, skipping damaged ones and going on at the next valid record. A warning
  says how much was kept and what was skipped (``salvage``); ``strict=True`` raises
  ``SessionDamagedError`` instead.

A chunk that turns out damaged only when messages are read (its bytes changed, the summary is
intact) is handled the same way at that moment: skipped, with a warning and ``salvage`` set, or
an error when ``strict``; the chunks after it are read. A whole chunk's CRC is checked on its
first read; later reads of the same reader trust it, skip the chunks without a wanted topic, and
take the camera frames a read of the timing left out from where they lie (``ChunkMemo``), so
curation's two reads (timing, then frames) cost one. Metadata records and attachments are
checked against their checksums (``sessions.checksums``; a file written before they had one is
not checked): one that is damaged or fails is listed in ``problems``, with a warning, or an
error when ``strict``.

Times: ``log_time_ns`` is the MCAP log time, the host receive time in UNIX ns.
"""

from __future__ import annotations

import mmap
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, NamedTuple, Self

from pydantic import ValidationError

from schemas import topics as tp
from schemas.messages import COMPRESSED_IMAGE_SCHEMA, MESSAGE_TYPES, Message
from schemas.session import SessionInfo, SimulationTruth
from sessions.arrays import SessionArrays
from sessions.assemble import Assembler
from sessions.checksums import METADATA_CRC_KEY
from sessions.chunks import ChunkLoader, ChunkMemo, in_log_time_order, start_order
from sessions.decode import decode_message, first_errors
from sessions.errors import (
    MissingTopicError,
    NotMcapError,
    SessionDamagedError,
    SessionMetadataError,
    SessionReadError,
    UnknownSchemaError,
)
from sessions.index import ChannelCount, FileIndex, index_from_scan, index_from_summary
from sessions.records import MAGIC, ChunkMessage, RecordDamageError, log_time_of
from sessions.salvage import SalvageReport


@dataclass(frozen=True)
class TopicSummary:
    """One topic as the file holds it (for a salvaged file: what was kept)."""

    topic: str
    schema_name: str
    count: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None


class RawMessage(NamedTuple):
    """One message, undecoded: ``data`` is the JSON or protobuf payload as stored."""

    topic: str
    schema_name: str
    log_time_ns: int
    sequence: int
    data: bytes


class SessionReader:
    """A session file opened for reading. Context manager; ``close()`` is idempotent.

    Raises ``SessionReadError`` (cannot open), ``NotMcapError`` (foreign file),
    ``SessionDamagedError`` (damaged and ``strict``), ``SessionMetadataError`` (no or invalid
    ``session`` metadata), ``UnknownSchemaError`` (a channel's schema is not contract 1's).
    """

    def __init__(self, path: Path, *, strict: bool = False) -> None:
        self.path = Path(path)
        self.strict = strict
        self._file: IO[bytes] | None = None
        self._mm: mmap.mmap | None = None
        self._memo = ChunkMemo()
        """What reading learnt of the chunks: each one's CRC is checked on its first read only."""
        self._closed = False
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 (closed in close())
            size = self.path.stat().st_size
        except OSError as exc:
            raise SessionReadError(
                f"{self.path}: cannot open session file: {exc.strerror or exc}"
            ) from exc
        try:
            self._size = size
            if size < len(MAGIC) or self._file.read(len(MAGIC)) != MAGIC:
                raise NotMcapError(f"{self.path}: not an MCAP file (wrong magic bytes)")
            self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
            index = index_from_summary(self._file, self._mm, size)
            if index is None:
                index = index_from_scan(self._mm, size)
            self._index: FileIndex = index
            self.salvage: SalvageReport | None = index.salvage
            if index.salvage is not None:
                self._report_damage(index.damage, index.salvage)
            self.problems: list[str] = list(index.problems)
            """Metadata records and attachments that are damaged or fail their checksum."""
            if self.problems:
                self._report_problems()
            self.metadata: dict[str, dict[str, str]] = {
                name: {k: v for k, v in values.items() if k != METADATA_CRC_KEY}
                for name, values in index.metadata.items()
            }
            """Each metadata record as written (its ``crc32`` integrity key, checked on
            opening, left out)."""
            self.attachments: dict[str, bytes] = index.attachments
            self._topic_of: dict[int, str] = {}
            self._schema_of: dict[int, str] = {}
            self._check_channels()
            self.topics: dict[str, TopicSummary] = self._topic_summaries()
            self.info: SessionInfo = self._session_info()
            self.simulation: SimulationTruth | None = self._simulation_truth()
        except BaseException:
            self.close()
            raise

    # -- context manager ---------------------------------------------------------------------
    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Release the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._mm is not None:
            self._mm.close()
            self._mm = None
        if self._file is not None:
            self._file.close()
            self._file = None

    @property
    def _buf(self) -> mmap.mmap:
        if self._mm is None:
            raise SessionReadError(f"{self.path}: the session reader is closed")
        return self._mm

    # -- opening -----------------------------------------------------------------------------
    def _report_damage(self, damage: str, report: SalvageReport) -> None:
        if self.strict:
            raise SessionDamagedError(
                f"{self.path}: damaged or truncated ({damage}); salvage would have "
                f"{report.describe()}"
            )
        warnings.warn(
            f"{self.path}: damaged or truncated ({damage}); salvaged: {report.describe()}",
            stacklevel=3,
        )

    def _report_problems(self) -> None:
        line = "; ".join(self.problems)
        if self.strict:
            raise SessionDamagedError(f"{self.path}: {line}")
        warnings.warn(f"{self.path}: {line}", stacklevel=3)

    @property
    def damaged(self) -> bool:
        """Something was skipped or failed a checksum (so far: chunks are checked as read)."""
        return self.salvage is not None or bool(self.problems)

    def damage_summary(self) -> str:
        """One line saying what was lost or failed (empty if nothing)."""
        parts = [] if self.salvage is None else [self.salvage.describe()]
        return "; ".join(parts + self.problems)

    def _check_channels(self) -> None:
        for cid, ch in sorted(self._index.channels.items()):
            schema = self._index.schemas.get(ch.schema_id)
            if schema is None:
                raise UnknownSchemaError(
                    f"{self.path}: topic {ch.topic}: channel has no schema (schema id "
                    f"{ch.schema_id})"
                )
            if schema.name in MESSAGE_TYPES:
                expected = "json"
            elif schema.name == COMPRESSED_IMAGE_SCHEMA:
                expected = "protobuf"
            else:
                raise UnknownSchemaError(
                    f"{self.path}: topic {ch.topic}: unknown schema {schema.name!r} "
                    f"(contract 1 knows {', '.join(sorted(MESSAGE_TYPES))}, "
                    f"{COMPRESSED_IMAGE_SCHEMA})"
                )
            if ch.message_encoding != expected:
                raise UnknownSchemaError(
                    f"{self.path}: topic {ch.topic}: schema {schema.name} with message "
                    f"encoding {ch.message_encoding!r}, expected {expected!r}"
                )
            self._topic_of[cid] = ch.topic
            self._schema_of[cid] = schema.name

    def _topic_summaries(self) -> dict[str, TopicSummary]:
        out: dict[str, TopicSummary] = {}
        for cid, topic in self._topic_of.items():
            c = self._index.counts.get(cid, ChannelCount())
            prev = out.get(topic)
            if prev is not None:  # two channels on one topic: merge
                firsts = [t for t in (prev.first_log_time_ns, c.first_ns) if t is not None]
                lasts = [t for t in (prev.last_log_time_ns, c.last_ns) if t is not None]
                out[topic] = TopicSummary(
                    topic,
                    prev.schema_name,
                    prev.count + c.count,
                    min(firsts) if firsts else None,
                    max(lasts) if lasts else None,
                )
            else:
                out[topic] = TopicSummary(
                    topic, self._schema_of[cid], c.count, c.first_ns, c.last_ns
                )
        return dict(sorted(out.items()))

    def _session_info(self) -> SessionInfo:
        record = self.metadata.get(tp.SESSION_METADATA)
        if record is None or "json" not in record:
            raise SessionMetadataError(
                f"{self.path}: no {tp.SESSION_METADATA!r} metadata record with a 'json' key"
            )
        try:
            return SessionInfo.model_validate_json(record["json"])
        except ValidationError as exc:
            raise SessionMetadataError(
                f"{self.path}: invalid {tp.SESSION_METADATA!r} metadata: {first_errors(exc)}"
            ) from exc

    def _simulation_truth(self) -> SimulationTruth | None:
        record = self.metadata.get(tp.SIMULATION_METADATA)
        if record is None:
            return None
        if "json" not in record:
            raise SessionMetadataError(
                f"{self.path}: {tp.SIMULATION_METADATA!r} metadata has no 'json' key"
            )
        try:
            return SimulationTruth.model_validate_json(record["json"])
        except ValidationError as exc:
            raise SessionMetadataError(
                f"{self.path}: invalid {tp.SIMULATION_METADATA!r} metadata: {first_errors(exc)}"
            ) from exc

    # -- queries -----------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        """Log-time span of all messages, s (0 when there are none)."""
        firsts = [t.first_log_time_ns for t in self.topics.values() if t.first_log_time_ns]
        lasts = [t.last_log_time_ns for t in self.topics.values() if t.last_log_time_ns]
        if not firsts or not lasts:
            return 0.0
        return (max(lasts) - min(firsts)) / 1e9

    def require(self, topics: Iterable[str] = tp.REQUIRED_TOPICS) -> None:
        """Raise ``MissingTopicError`` for the first topic that is absent or has no messages,
        and ``UnknownSchemaError`` for a contract-1 topic carrying the wrong schema."""
        for topic in topics:
            summary = self.topics.get(topic)
            if summary is None:
                raise MissingTopicError(f"{self.path}: required topic {topic} is missing")
            if summary.count == 0:
                raise MissingTopicError(f"{self.path}: required topic {topic} has no messages")
            spec = tp.TOPIC_SPECS.get(topic)
            if spec is not None and spec.schema_name != summary.schema_name:
                raise UnknownSchemaError(
                    f"{self.path}: topic {topic} has schema {summary.schema_name}, "
                    f"contract 1 says {spec.schema_name}"
                )

    def _channel_ids(self, topics: Iterable[str] | None) -> set[int] | None:
        if topics is None:
            return None
        wanted = set(topics)
        return {cid for cid, t in self._topic_of.items() if t in wanted}

    def _chunk_failed(self, damage: RecordDamageError | None, report: SalvageReport) -> None:
        """A chunk was skipped (``damage``), or a read that skipped some ended (None)."""
        earlier = self._index.salvage
        if earlier is not None:  # a salvaged file whose chunk fails on reading: add it
            report = SalvageReport(
                earlier.kept_chunks,
                earlier.kept_messages,
                earlier.kept_seconds,
                earlier.file_bytes,
                earlier.kept_bytes,
                earlier.skipped + report.skipped,
            )
        self.salvage = report
        if damage is not None:
            skipped = report.skipped[-1].describe() if report.skipped else str(damage)
            self._report_damage(f"skipped {skipped}", report)

    def _messages(
        self, wanted: set[int] | None, payload: set[int] | None = None
    ) -> Iterator[ChunkMessage]:
        """The messages of channels ``wanted`` (None: all) in log-time order, across chunks.

        Skips a damaged chunk (a warning and ``salvage``, or an error if strict).
        """
        loader = ChunkLoader(self._buf, self._size, self._chunk_failed, wanted, payload, self._memo)
        yield from in_log_time_order(start_order(self._index.refs), loader.load)
        self._settle(loader)

    def _settle(self, loader: ChunkLoader) -> None:
        """After a full read that skipped chunks: ``salvage`` counts every chunk kept."""
        if loader.skipped:
            self._chunk_failed(None, loader.report())

    def iter_raw(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Every message of ``topics`` (all if None), undecoded, in log-time order."""
        topic_of, schema_of = self._topic_of, self._schema_of
        for m in self._messages(self._channel_ids(topics)):
            cid = m.channel_id
            yield RawMessage(topic_of[cid], schema_of[cid], m.log_time_ns, m.sequence, m.data)

    def iter_decoded(self, topic: str) -> Iterator[tuple[int, Message]]:
        """(log_time_ns, message) of one JSON topic, validated into its pydantic model.

        The camera image topic is protobuf, not a model: use ``iter_raw`` with
        ``decode_image`` for it.
        """
        summary = self.topics.get(topic)
        if summary is None:
            raise MissingTopicError(f"{self.path}: topic {topic} is missing")
        model = MESSAGE_TYPES.get(summary.schema_name)
        if model is None:
            raise UnknownSchemaError(
                f"{self.path}: topic {topic} has schema {summary.schema_name}, which is not a "
                "JSON message model; use iter_raw and decode_image"
            )
        for m in self._messages(self._channel_ids([topic])):
            yield m.log_time_ns, decode_message(self.path, topic, model, m)

    def read_arrays(self, *, images: bool = True, contact: bool = True) -> SessionArrays:
        """Every stream curation needs, in one pass, as numpy arrays (see ``SessionArrays``).

        ``images=False`` reads the frames' timing without their bytes; ``contact=False`` leaves
        out a simulated session's true contact wrench (``contact`` is None), a 1 kHz stream
        that only tests of the simulation read, not curation.

        Raises ``MissingTopicError`` if a required topic is absent.
        """
        self.require()
        topic_of = self._topic_of
        image_cids = {c for c, t in topic_of.items() if t == tp.CAMERA_IMAGE}
        skip = {tp.DIAGNOSTICS} if contact else {tp.DIAGNOSTICS, tp.SIM_CONTACT}
        wanted = {c for c, t in topic_of.items() if t not in skip}
        payload = None if images else (wanted - image_cids)
        by_topic: dict[str, list[ChunkMessage]] = {topic_of[c]: [] for c in wanted}
        by_cid = {c: by_topic[topic_of[c]] for c in wanted}
        loader = ChunkLoader(self._buf, self._size, self._chunk_failed, wanted, payload, self._memo)
        for ref in start_order(self._index.refs):  # every message is kept: no merge needed
            for m in loader.load(ref):
                by_cid[m.channel_id].append(m)
        self._settle(loader)
        for items in by_topic.values():
            items.sort(key=log_time_of)  # stable: equal times keep chunk order
        return Assembler(self.path, by_topic).session(images=images)
