"""Reading session files (contract 1): metadata, topics, messages, and salvage of damaged files.

``SessionReader`` opens a file in two ways:

* an intact file (footer and summary readable): metadata, attachments and per-topic counts and
  time spans come from the summary, the metadata/attachment indexes and the message indexes,
  without decompressing a single chunk, so opening is fast (``acq manifest`` relies on it);
* a truncated or damaged file (no readable summary): records are read sequentially from the
  start and every whole chunk is kept; reading stops at the first record that is incomplete, does
  not decompress, or fails its CRC. A warning says how much was kept (``salvage``);
  ``strict=True`` raises ``SessionDamagedError`` instead.

A chunk that turns out damaged only when messages are read (its bytes changed, the summary is
intact) is handled the same way at that moment: a warning and ``salvage`` set, or an error when
``strict``.

Times: ``log_time_ns`` is the MCAP log time, the host receive time in UNIX ns; ``device_time_s``
is the device's own clock, unaligned (NaN where a message has none).
"""

from __future__ import annotations

import heapq
import json
import mmap
import struct
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from operator import itemgetter
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple, Self

import numpy as np
import numpy.typing as npt
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Metadata, Schema
from pydantic import ValidationError

from dataset.errors import (
    MissingTopicError,
    NotMcapError,
    SessionDamagedError,
    SessionFormatError,
    SessionMetadataError,
    SessionReadError,
    UnknownSchemaError,
)
from schemas import topics as tp
from schemas.messages import COMPRESSED_IMAGE_SCHEMA, MESSAGE_TYPES, Message
from schemas.session import SessionInfo, SimulationTruth

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
BoolArr = npt.NDArray[np.bool_]

MAGIC = b"\x89MCAP0\r\n"
_REC = struct.Struct("<BQ")  # opcode, record length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")
_MSG_INDEX = struct.Struct("<HI")  # channel id, records byte length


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


# -- arrays -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class WrenchArrays:
    """A wrench topic: force N and torque N·m in the message's frame (sensor or body).

    ``rdt_sequence``, ``ft_sequence`` and ``status`` are -1 where the message has none.
    """

    log_time_ns: I64
    device_time_s: F64
    force_n: F64  # (n, 3)
    torque_nm: F64  # (n, 3)
    rdt_sequence: I64
    ft_sequence: I64
    status: I64
    frame_id: str = ""


@dataclass(frozen=True)
class JointArrays:
    """A joint-state topic: (n, k) positions (rad or m), velocities, efforts; NaN where empty."""

    log_time_ns: I64
    device_time_s: F64
    position: F64
    velocity: F64
    effort: F64
    valid: BoolArr
    names: tuple[str, ...] = ()


@dataclass(frozen=True)
class PoseArrays:
    """Tool-tip pose, PSM base frame: position m (n, 3), quaternion x y z w (n, 4)."""

    log_time_ns: I64
    device_time_s: F64
    position_m: F64
    orientation_xyzw: F64
    valid: BoolArr


@dataclass(frozen=True)
class TwistArrays:
    """Body-frame twist: linear m/s (n, 3), angular rad/s (n, 3)."""

    log_time_ns: I64
    device_time_s: F64
    linear_mps: F64
    angular_radps: F64
    valid: BoolArr


@dataclass(frozen=True)
class JacobianArrays:
    """Body Jacobians (n, 6, 6), linear rows first."""

    log_time_ns: I64
    device_time_s: F64
    data: F64
    valid: BoolArr


@dataclass(frozen=True)
class CameraArrays:
    """Camera frames in log-time order, with their ``FrameInfo`` bookkeeping.

    ``images`` holds each frame's encoded bytes as recorded (PNG or JPEG, see ``formats``), or
    is empty when read with ``images=False``. Frames without a ``FrameInfo`` get their MCAP
    sequence as ``frame_index``, NaN ``device_time_s``, and -1 ``width``/``height``.
    """

    log_time_ns: I64
    frame_index: I64
    device_time_s: F64
    dropped_before: I64
    formats: list[str]
    images: list[bytes]
    width: I64
    height: I64


@dataclass(frozen=True)
class SessionArrays:
    """Every stream curation needs, as numpy arrays, each in log-time order."""

    force: WrenchArrays
    contact: WrenchArrays | None
    psm_wrench: WrenchArrays
    measured_js: JointArrays
    setpoint_js: JointArrays
    jaw_measured_js: JointArrays
    jaw_setpoint_js: JointArrays
    pose: PoseArrays
    twist: TwistArrays
    jacobian: JacobianArrays
    camera: CameraArrays

    @property
    def message_count(self) -> int:
        """Messages these arrays were built from (frames counted once per channel)."""
        n = 0
        for arr in (
            self.force,
            self.contact,
            self.psm_wrench,
            self.measured_js,
            self.setpoint_js,
            self.jaw_measured_js,
            self.jaw_setpoint_js,
            self.pose,
            self.twist,
            self.jacobian,
        ):
            if arr is not None:
                n += len(arr.log_time_ns)
        return n + 2 * len(self.camera.log_time_ns)


# -- internal file structure ------------------------------------------------------------------


@dataclass(frozen=True)
class _Ref:
    """A chunk (or a message outside any chunk) at ``offset``, spanning these log times."""

    offset: int
    start_ns: int
    end_ns: int
    loose: bool = False


@dataclass
class _TopicCount:
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, first_ns: int, last_ns: int, n: int) -> None:
        self.count += n
        self.first_ns = first_ns if self.first_ns is None else min(self.first_ns, first_ns)
        self.last_ns = last_ns if self.last_ns is None else max(self.last_ns, last_ns)


class _DamageError(Exception):
    """Internal: a record at ``offset`` is incomplete or corrupt."""

    def __init__(self, offset: int, why: str) -> None:
        super().__init__(f"at byte {offset}: {why}")
        self.offset = offset
        self.why = why


@dataclass
class _Structure:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    refs: list[_Ref] = field(default_factory=list)
    counts: dict[int, _TopicCount] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    salvage: SalvageReport | None = None
    damage: str = ""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        out: bytes = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        return out
    if compression == "lz4":
        try:
            import lz4.frame  # type: ignore[import-not-found,import-untyped,unused-ignore]
        except ImportError as exc:
            raise _DamageError(0, "lz4 compression, but the lz4 package is not installed") from exc
        out_lz4: bytes = lz4.frame.decompress(data)
        return out_lz4
    raise _DamageError(0, f"unknown chunk compression {compression!r}")


def _read_chunk(buf: mmap.mmap | bytes, offset: int, end_limit: int) -> tuple[bytes, int]:
    """Decompress the chunk record at ``offset``; return (records, end offset of the record)."""
    if offset + 9 > end_limit:
        raise _DamageError(offset, "chunk record header cut off")
    opcode, length = _REC.unpack_from(buf, offset)
    if opcode != Opcode.CHUNK:
        raise _DamageError(offset, f"expected a chunk record, found opcode {opcode:#x}")
    body = offset + 9
    end = body + length
    if end > end_limit:
        raise _DamageError(offset, f"chunk record of {length} bytes cut off at the end of the file")
    try:
        _start, _end, usize, crc, clen = _CHUNK.unpack_from(buf, body)
        pos = body + _CHUNK.size
        compression = bytes(buf[pos : pos + clen]).decode("utf-8")
        pos += clen
        (dlen,) = _U64.unpack_from(buf, pos)
        pos += 8
        if pos + dlen > end:
            raise _DamageError(offset, "chunk data longer than its record")
        data = _decompress(compression, bytes(buf[pos : pos + dlen]), usize)
    except _DamageError as exc:
        raise _DamageError(offset, exc.why) from exc
    except (struct.error, UnicodeDecodeError, ValueError, RuntimeError) as exc:
        raise _DamageError(offset, f"chunk does not decompress: {exc}") from exc
    except Exception as exc:  # zstandard.ZstdError derives from Exception only
        raise _DamageError(offset, f"chunk does not decompress: {exc}") from exc
    if len(data) != usize:
        raise _DamageError(offset, f"chunk decompressed to {len(data)} bytes, expected {usize}")
    if crc != 0 and zlib.crc32(data) != crc:
        raise _DamageError(offset, "chunk CRC mismatch")
    return data, end


def _chunk_records(data: bytes, offset: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of each record inside a decompressed chunk."""
    pos = 0
    n = len(data)
    while pos < n:
        if pos + 9 > n:
            raise _DamageError(offset, "record header cut off inside a chunk")
        opcode, length = _REC.unpack_from(data, pos)
        body = pos + 9
        end = body + length
        if end > n:
            raise _DamageError(offset, "record cut off inside a chunk")
        yield opcode, body, end
        pos = end


def _chunk_messages(
    data: bytes, offset: int, wanted: set[int] | None, payload: set[int] | None
) -> list[tuple[int, int, int, bytes]]:
    """(log_time_ns, channel_id, sequence, data) of the chunk's messages, sorted by log time.

    ``payload``: channels whose bytes are sliced (None: all); others get ``b""``.
    """
    out: list[tuple[int, int, int, bytes]] = []
    unpack_msg = _MSG.unpack_from
    for opcode, body, end in _chunk_records(data, offset):
        if opcode != Opcode.MESSAGE:
            continue
        if end - body < _MSG.size:
            raise _DamageError(offset, "message record too short inside a chunk")
        cid, seq, log_ns, _pub = unpack_msg(data, body)
        if wanted is not None and cid not in wanted:
            continue
        if payload is None or cid in payload:
            out.append((log_ns, cid, seq, data[body + _MSG.size : end]))
        else:
            out.append((log_ns, cid, seq, b""))
    out.sort(key=itemgetter(0))
    return out


def _parse_record(cls: Any, buf: mmap.mmap | bytes, body: int, end: int) -> Any:
    """Parse one record body with the MCAP library's record codec."""
    return cls.read(ReadDataStream(BytesIO(bytes(buf[body:end]))))


class SessionReader:
    """A session file opened for reading. Context manager; ``close()`` is idempotent.

    Raises ``SessionReadError`` (cannot open), ``NotMcapError`` (foreign file),
    ``SessionDamagedError`` (damaged and ``strict``), ``SessionMetadataError`` (no or invalid
    ``session`` metadata), ``UnknownSchemaError`` (a channel's schema is not contract 1's).
    """

    def __init__(self, path: Path, *, strict: bool = False) -> None:
        self.path = Path(path)
        self.strict = strict
        self._file: Any = None
        self._mm: mmap.mmap | None = None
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
            struc = self._from_summary()
            if struc is None:
                struc = self._scan()
            self._struct = struc
            self.salvage: SalvageReport | None = struc.salvage
            if struc.salvage is not None:
                self._report_damage(struc.damage, struc.salvage)
            self.metadata: dict[str, dict[str, str]] = struc.metadata
            self.attachments: dict[str, bytes] = struc.attachments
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
    def _from_summary(self) -> _Structure | None:
        """The file's structure from its summary, or None if it has no usable one."""
        try:
            self._file.seek(0)
            summary = SeekingReader(self._file).get_summary()
        except (McapError, struct.error, ValueError, OSError, UnicodeDecodeError, KeyError):
            return None
        if summary is None or (not summary.chunk_indexes and summary.statistics is None):
            return None
        buf = self._buf
        s = _Structure(schemas=dict(summary.schemas), channels=dict(summary.channels))
        try:
            for ci in summary.chunk_indexes:
                if ci.chunk_start_offset + ci.chunk_length > self._size:
                    return None
                s.refs.append(
                    _Ref(ci.chunk_start_offset, ci.message_start_time, ci.message_end_time)
                )
                if ci.message_index_offsets and not self._count_index(ci, s):
                    return None
            if summary.chunk_indexes and not any(
                ci.message_index_offsets for ci in summary.chunk_indexes
            ):
                # No message indexes: count by reading the chunks once.
                for ref in s.refs:
                    data, _ = _read_chunk(buf, ref.offset, self._size)
                    self._count_chunk(data, ref.offset, s)
            for mi in summary.metadata_indexes:
                op, length = _REC.unpack_from(buf, mi.offset)
                if op != Opcode.METADATA:
                    return None
                md = _parse_record(Metadata, buf, mi.offset + 9, mi.offset + 9 + length)
                s.metadata[md.name] = dict(md.metadata)
            for ai in summary.attachment_indexes:
                op, length = _REC.unpack_from(buf, ai.offset)
                if op != Opcode.ATTACHMENT:
                    return None
                at = _parse_record(Attachment, buf, ai.offset + 9, ai.offset + 9 + length)
                s.attachments[at.name] = bytes(at.data)
        except (_DamageError, McapError, struct.error, ValueError, UnicodeDecodeError):
            return None
        stats = summary.statistics
        if stats is not None and stats.message_count != sum(c.count for c in s.counts.values()):
            return None  # messages outside chunks, or indexes that disagree: read it all
        return s

    def _count_index(self, ci: Any, s: _Structure) -> bool:
        """Add a chunk's message-index records to the per-channel counts."""
        buf = self._buf
        start = ci.chunk_start_offset + ci.chunk_length
        end = start + ci.message_index_length
        if end > self._size:
            return False
        pos = start
        while pos < end:
            op, length = _REC.unpack_from(buf, pos)
            body = pos + 9
            if op == Opcode.MESSAGE_INDEX:
                cid, rlen = _MSG_INDEX.unpack_from(buf, body)
                n = rlen // 16
                if n:
                    raw = bytes(buf[body + 6 : body + 6 + 16 * n])
                    times = np.frombuffer(raw, dtype="<u8")[0::2]
                    s.counts.setdefault(cid, _TopicCount()).add(
                        int(times.min()), int(times.max()), n
                    )
            pos = body + length
        return True

    @staticmethod
    def _count_chunk(data: bytes, offset: int, s: _Structure) -> tuple[int, int | None, int | None]:
        """Register a decompressed chunk's schemas/channels and count its messages."""
        n = 0
        first: int | None = None
        last: int | None = None
        for opcode, body, end in _chunk_records(data, offset):
            if opcode == Opcode.MESSAGE:
                if end - body < _MSG.size:
                    raise _DamageError(offset, "message record too short inside a chunk")
                cid, _seq, log_ns, _pub = _MSG.unpack_from(data, body)
                s.counts.setdefault(cid, _TopicCount()).add(log_ns, log_ns, 1)
                n += 1
                first = log_ns if first is None else min(first, log_ns)
                last = log_ns if last is None else max(last, log_ns)
            elif opcode == Opcode.SCHEMA:
                sc = _parse_record(Schema, data, body, end)
                s.schemas[sc.id] = sc
            elif opcode == Opcode.CHANNEL:
                ch = _parse_record(Channel, data, body, end)
                s.channels[ch.id] = ch
        return n, first, last

    def _scan(self) -> _Structure:
        """Read records from the start; keep every whole one; stop at the first damaged."""
        buf = self._buf
        s = _Structure()
        pos = len(MAGIC)
        kept_end = pos
        chunks = 0
        messages = 0
        first: int | None = None
        last: int | None = None
        clean = False
        damage = ""
        while True:
            try:
                if pos + 9 > self._size:
                    raise _DamageError(pos, "file ends inside a record header")
                opcode, length = _REC.unpack_from(buf, pos)
                body = pos + 9
                end = body + length
                if end > self._size:
                    raise _DamageError(pos, f"record of {length} bytes cut off at the file's end")
                if opcode == Opcode.CHUNK:
                    data, end = _read_chunk(buf, pos, self._size)
                    trial = _Structure(schemas=s.schemas, channels=s.channels)
                    n, f, la = self._count_chunk(data, pos, trial)
                    for cid, c in trial.counts.items():
                        if c.first_ns is not None and c.last_ns is not None:
                            s.counts.setdefault(cid, _TopicCount()).add(
                                c.first_ns, c.last_ns, c.count
                            )
                    if n:
                        s.refs.append(_Ref(pos, f or 0, la or 0))
                        first = f if first is None else min(first, f or 0)
                        last = la if last is None else max(last, la or 0)
                    chunks += 1
                    messages += n
                elif opcode == Opcode.MESSAGE:
                    cid, _seq, log_ns, _pub = _MSG.unpack_from(buf, body)
                    s.refs.append(_Ref(pos, log_ns, log_ns, loose=True))
                    s.counts.setdefault(cid, _TopicCount()).add(log_ns, log_ns, 1)
                    messages += 1
                    first = log_ns if first is None else min(first, log_ns)
                    last = log_ns if last is None else max(last, log_ns)
                elif opcode == Opcode.SCHEMA:
                    sc = _parse_record(Schema, buf, body, end)
                    s.schemas[sc.id] = sc
                elif opcode == Opcode.CHANNEL:
                    ch = _parse_record(Channel, buf, body, end)
                    s.channels[ch.id] = ch
                elif opcode == Opcode.METADATA:
                    md = _parse_record(Metadata, buf, body, end)
                    s.metadata[md.name] = dict(md.metadata)
                elif opcode == Opcode.ATTACHMENT:
                    at = _parse_record(Attachment, buf, body, end)
                    s.attachments[at.name] = bytes(at.data)
                elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    clean = True
                    kept_end = end
                    break
                pos = end
                kept_end = end
            except _DamageError as exc:
                damage = str(exc)
                break
            except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
                damage = f"at byte {pos}: {exc}"
                break
        if not clean:
            span = 0.0 if first is None or last is None else (last - first) / 1e9
            s.salvage = SalvageReport(chunks, messages, span, self._size, kept_end)
            s.damage = damage
        return s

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

    def _check_channels(self) -> None:
        for cid, ch in sorted(self._struct.channels.items()):
            schema = self._struct.schemas.get(ch.schema_id)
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
            c = self._struct.counts.get(cid, _TopicCount())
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
                f"{self.path}: invalid {tp.SESSION_METADATA!r} metadata: {_first_errors(exc)}"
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
                f"{self.path}: invalid {tp.SIMULATION_METADATA!r} metadata: {_first_errors(exc)}"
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

    def _chunk_failed(
        self,
        exc: _DamageError,
        kept_chunks: int,
        kept_messages: int,
        span_ns: tuple[int, int] | None,
    ) -> None:
        seconds = 0.0 if span_ns is None else (span_ns[1] - span_ns[0]) / 1e9
        report = SalvageReport(
            kept_chunks, kept_messages, seconds, self._size, max(exc.offset, len(MAGIC))
        )
        self.salvage = report
        self._report_damage(str(exc), report)

    def _iter_chunks(
        self, wanted: set[int] | None, payload: set[int] | None = None
    ) -> Iterator[tuple[_Ref, list[tuple[int, int, int, bytes]]]]:
        """Each chunk (in start-time order) with its messages sorted by log time.

        Stops at the first damaged chunk (a warning and ``salvage``, or an error if strict).
        """
        buf = self._buf
        refs = sorted(self._struct.refs, key=lambda r: (r.start_ns, r.offset))
        kept_chunks = 0
        kept_messages = 0
        span: tuple[int, int] | None = None
        for ref in refs:
            try:
                if ref.loose:
                    msgs = self._loose_message(ref, wanted)
                else:
                    data, _ = _read_chunk(buf, ref.offset, self._size)
                    msgs = _chunk_messages(data, ref.offset, wanted, payload)
            except _DamageError as exc:
                self._chunk_failed(exc, kept_chunks, kept_messages, span)
                return
            kept_chunks += 0 if ref.loose else 1
            kept_messages += len(msgs)
            if msgs:
                lo, hi = msgs[0][0], msgs[-1][0]
                span = (lo, hi) if span is None else (min(span[0], lo), max(span[1], hi))
            yield ref, msgs

    def _iter_tuples(
        self, wanted: set[int] | None, payload: set[int] | None = None
    ) -> Iterator[tuple[int, int, int, bytes]]:
        """(log_time_ns, channel_id, sequence, data) in log-time order, across chunks.

        Chunks are taken in start-time order; where they overlap in time, a heap merges them
        (a message is released once no later chunk can hold an earlier one).
        """
        heap: list[tuple[int, int, int, int, bytes]] = []
        counter = 0
        pending: list[tuple[int, int, int, bytes]] | None = None
        for ref, msgs in self._iter_chunks(wanted, payload):
            next_start = ref.start_ns
            # Release what the previous chunk left, now that this chunk's start is known.
            if pending is not None:
                if not heap and (not pending or pending[-1][0] <= next_start):
                    yield from pending
                else:
                    for log_ns, cid, seq, data_ in pending:
                        heapq.heappush(heap, (log_ns, counter, cid, seq, data_))
                        counter += 1
                while heap and heap[0][0] <= next_start:
                    log_ns, _c, cid, seq, data_ = heapq.heappop(heap)
                    yield log_ns, cid, seq, data_
            pending = msgs
        if pending is not None:
            if not heap:
                yield from pending
            else:
                for log_ns, cid, seq, data_ in pending:
                    heapq.heappush(heap, (log_ns, counter, cid, seq, data_))
                    counter += 1
        while heap:
            log_ns, _c, cid, seq, data_ = heapq.heappop(heap)
            yield log_ns, cid, seq, data_

    def _loose_message(
        self, ref: _Ref, wanted: set[int] | None
    ) -> list[tuple[int, int, int, bytes]]:
        buf = self._buf
        _op, length = _REC.unpack_from(buf, ref.offset)
        body = ref.offset + 9
        cid, seq, log_ns, _pub = _MSG.unpack_from(buf, body)
        if wanted is not None and cid not in wanted:
            return []
        return [(log_ns, cid, seq, bytes(buf[body + _MSG.size : body + length]))]

    def iter_raw(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Every message of ``topics`` (all if None), undecoded, in log-time order."""
        topic_of, schema_of = self._topic_of, self._schema_of
        for log_ns, cid, seq, data in self._iter_tuples(self._channel_ids(topics)):
            yield RawMessage(topic_of[cid], schema_of[cid], log_ns, seq, data)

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
        for raw in self.iter_raw([topic]):
            try:
                yield raw.log_time_ns, model.model_validate_json(raw.data)
            except ValidationError as exc:
                raise SessionFormatError(
                    f"{self.path}: topic {topic}, message at log time {raw.log_time_ns} ns: "
                    f"{_first_errors(exc)}"
                ) from exc

    def read_arrays(self, *, images: bool = True) -> SessionArrays:
        """Every stream curation needs, in one pass, as numpy arrays (see ``SessionArrays``).

        Raises ``MissingTopicError`` if a required topic is absent.
        """
        self.require()
        by_topic: dict[str, list[tuple[int, int, int, bytes]]] = {}
        cid_topic = self._topic_of
        image_cids = {c for c, t in cid_topic.items() if t == tp.CAMERA_IMAGE}
        wanted = {c for c, t in cid_topic.items() if t != tp.DIAGNOSTICS}
        payload = None if images else (wanted - image_cids)
        per_cid: dict[int, list[tuple[int, int, int, bytes]]] = {c: [] for c in wanted}
        for _ref, msgs in self._iter_chunks(wanted, payload):
            for item in msgs:
                per_cid[item[1]].append(item)
        for cid, items in per_cid.items():
            by_topic.setdefault(cid_topic[cid], []).extend(items)
        for items in by_topic.values():
            items.sort(key=itemgetter(0))
        arrays = _Assembler(self.path, by_topic)
        contact = (
            arrays.wrench(tp.SIM_CONTACT)
            if self.topics.get(tp.SIM_CONTACT, None) is not None and by_topic.get(tp.SIM_CONTACT)
            else None
        )
        return SessionArrays(
            force=arrays.wrench(tp.FORCE),
            contact=contact,
            psm_wrench=arrays.wrench(tp.PSM_MEASURED_CF),
            measured_js=arrays.joints(tp.PSM_MEASURED_JS),
            setpoint_js=arrays.joints(tp.PSM_SETPOINT_JS),
            jaw_measured_js=arrays.joints(tp.JAW_MEASURED_JS),
            jaw_setpoint_js=arrays.joints(tp.JAW_SETPOINT_JS),
            pose=arrays.pose(tp.PSM_MEASURED_CP),
            twist=arrays.twist(tp.PSM_MEASURED_CV),
            jacobian=arrays.jacobian(tp.PSM_JACOBIAN),
            camera=arrays.camera(images=images),
        )


def decode_image(data: bytes) -> tuple[str, bytes, int]:
    """A ``foxglove.CompressedImage`` payload's (format, encoded image bytes, timestamp ns)."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    msg = CompressedImage.FromString(data)
    return str(msg.format), bytes(msg.data), int(msg.timestamp.ToNanoseconds())


def _first_errors(exc: ValidationError, limit: int = 3) -> str:
    parts = [
        f"{'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
        for e in exc.errors()[:limit]
    ]
    return "; ".join(parts)


def _nan_if_none(values: Sequence[Any]) -> F64:
    return np.array(values, dtype=np.float64)  # None becomes NaN


def _int_or(values: Iterable[Any], default: int = -1) -> I64:
    return np.array([default if v is None else v for v in values], dtype=np.int64)


class _Assembler:
    """Builds the arrays of each topic from its (log, cid, seq, data) tuples."""

    def __init__(self, path: Path, by_topic: dict[str, list[tuple[int, int, int, bytes]]]):
        self.path = path
        self.by_topic = by_topic

    def _decode(self, topic: str) -> tuple[I64, list[dict[str, Any]]]:
        items = self.by_topic.get(topic, [])
        times = np.fromiter((it[0] for it in items), dtype=np.int64, count=len(items))
        try:
            decoded = json.loads(b"[" + b",".join(it[3] for it in items) + b"]")
        except (json.JSONDecodeError, UnicodeDecodeError):
            for it in items:
                try:
                    json.loads(it[3])
                except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                    raise SessionFormatError(
                        f"{self.path}: topic {topic}, message at log time {it[0]} ns: "
                        f"not valid JSON: {exc}"
                    ) from exc
            raise SessionFormatError(f"{self.path}: topic {topic}: not valid JSON") from None
        if not isinstance(decoded, list) or not all(isinstance(d, dict) for d in decoded):
            raise SessionFormatError(f"{self.path}: topic {topic}: messages are not JSON objects")
        return times, decoded

    def _guard(self, topic: str, build: Callable[[], Any]) -> Any:
        try:
            return build()
        except (KeyError, TypeError, ValueError) as exc:
            raise SessionFormatError(
                f"{self.path}: topic {topic}: a message lacks or mistypes a field ({exc!r})"
            ) from exc

    def _vec(self, msgs: list[dict[str, Any]], key: str, width: int) -> F64:
        arr = np.array([m[key] for m in msgs], dtype=np.float64)
        return arr.reshape(len(msgs), width)

    def wrench(self, topic: str) -> WrenchArrays:
        times, msgs = self._decode(topic)

        def build() -> WrenchArrays:
            return WrenchArrays(
                log_time_ns=times,
                device_time_s=_nan_if_none([m.get("device_time_s") for m in msgs]),
                force_n=self._vec(msgs, "force_n", 3),
                torque_nm=self._vec(msgs, "torque_nm", 3),
                rdt_sequence=_int_or(m.get("rdt_sequence") for m in msgs),
                ft_sequence=_int_or(m.get("ft_sequence") for m in msgs),
                status=_int_or(m.get("status") for m in msgs),
                frame_id=str(msgs[0].get("frame_id", "")) if msgs else "",
            )

        result: WrenchArrays = self._guard(topic, build)
        return result

    def joints(self, topic: str) -> JointArrays:
        times, msgs = self._decode(topic)

        def build() -> JointArrays:
            width = max((len(m["position"]) for m in msgs), default=0)
            return JointArrays(
                log_time_ns=times,
                device_time_s=_nan_if_none([m.get("device_time_s") for m in msgs]),
                position=_ragged([m["position"] for m in msgs], width),
                velocity=_ragged([m.get("velocity") or [] for m in msgs], width),
                effort=_ragged([m.get("effort") or [] for m in msgs], width),
                valid=np.array([m.get("valid", True) for m in msgs], dtype=np.bool_),
                names=tuple(msgs[0].get("name", ())) if msgs else (),
            )

        result: JointArrays = self._guard(topic, build)
        return result

    def pose(self, topic: str) -> PoseArrays:
        times, msgs = self._decode(topic)

        def build() -> PoseArrays:
            return PoseArrays(
                log_time_ns=times,
                device_time_s=_nan_if_none([m.get("device_time_s") for m in msgs]),
                position_m=self._vec(msgs, "position_m", 3),
                orientation_xyzw=self._vec(msgs, "orientation_xyzw", 4),
                valid=np.array([m.get("valid", True) for m in msgs], dtype=np.bool_),
            )

        result: PoseArrays = self._guard(topic, build)
        return result

    def twist(self, topic: str) -> TwistArrays:
        times, msgs = self._decode(topic)

        def build() -> TwistArrays:
            return TwistArrays(
                log_time_ns=times,
                device_time_s=_nan_if_none([m.get("device_time_s") for m in msgs]),
                linear_mps=self._vec(msgs, "linear_mps", 3),
                angular_radps=self._vec(msgs, "angular_radps", 3),
                valid=np.array([m.get("valid", True) for m in msgs], dtype=np.bool_),
            )

        result: TwistArrays = self._guard(topic, build)
        return result

    def jacobian(self, topic: str) -> JacobianArrays:
        times, msgs = self._decode(topic)

        def build() -> JacobianArrays:
            for m in msgs:
                if m.get("rows", 6) != 6 or m.get("cols", 6) != 6 or len(m["data"]) != 36:
                    raise ValueError("Jacobian is not 6x6 (36 values)")
            return JacobianArrays(
                log_time_ns=times,
                device_time_s=_nan_if_none([m.get("device_time_s") for m in msgs]),
                data=self._vec(msgs, "data", 36).reshape(len(msgs), 6, 6),
                valid=np.array([m.get("valid", True) for m in msgs], dtype=np.bool_),
            )

        result: JacobianArrays = self._guard(topic, build)
        return result

    def camera(self, *, images: bool) -> CameraArrays:
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

        items = self.by_topic.get(tp.CAMERA_IMAGE, [])
        info_times, infos = self._decode(tp.CAMERA_FRAME_INFO)
        info_items = self.by_topic.get(tp.CAMERA_FRAME_INFO, [])
        by_key: dict[tuple[int, int], dict[str, Any]] = {}
        by_seq: dict[int, dict[str, Any]] = {}
        for it, fi in zip(info_items, infos, strict=True):
            by_key[(it[0], it[2])] = fi
            by_seq.setdefault(it[2], fi)
        n = len(items)
        frame_index = np.empty(n, dtype=np.int64)
        device_time = np.full(n, np.nan)
        dropped = np.zeros(n, dtype=np.int64)
        width = np.full(n, -1, dtype=np.int64)
        height = np.full(n, -1, dtype=np.int64)
        formats: list[str] = []
        frames: list[bytes] = []
        for i, (log_ns, _cid, seq, data) in enumerate(items):
            info: dict[str, Any] | None = by_key.get((log_ns, seq))
            if info is None:
                info = by_seq.get(seq)
            if info is None:
                frame_index[i] = seq
            else:
                try:
                    frame_index[i] = int(info["frame_index"])
                    dt = info.get("device_time_s")
                    device_time[i] = np.nan if dt is None else float(dt)
                    dropped[i] = int(info.get("dropped_before", 0))
                    width[i] = int(info["width"])
                    height[i] = int(info["height"])
                except (KeyError, TypeError, ValueError) as exc:
                    raise SessionFormatError(
                        f"{self.path}: topic {tp.CAMERA_FRAME_INFO}, frame {seq}: bad field "
                        f"({exc!r})"
                    ) from exc
                if not images:
                    formats.append(str(info.get("encoding", "")))
            if images:
                try:
                    msg = CompressedImage.FromString(data)
                except Exception as exc:  # protobuf's DecodeError derives from Exception
                    raise SessionFormatError(
                        f"{self.path}: topic {tp.CAMERA_IMAGE}, message at log time {log_ns} ns: "
                        f"not a foxglove.CompressedImage ({exc})"
                    ) from exc
                formats.append(str(msg.format))
                frames.append(bytes(msg.data))
            elif info is None:
                formats.append("")
        del info_times
        return CameraArrays(
            log_time_ns=np.fromiter((it[0] for it in items), dtype=np.int64, count=n),
            frame_index=frame_index,
            device_time_s=device_time,
            dropped_before=dropped,
            formats=formats,
            images=frames,
            width=width,
            height=height,
        )


def _ragged(rows: list[list[float]], width: int) -> F64:
    """(n, width) float array; rows shorter than ``width`` (e.g. empty) are NaN-padded."""
    n = len(rows)
    if all(len(r) == width for r in rows):
        return np.array(rows, dtype=np.float64).reshape(n, width)
    out = np.full((n, width), np.nan)
    for i, r in enumerate(rows):
        if r:
            out[i, : len(r)] = r
    return out
