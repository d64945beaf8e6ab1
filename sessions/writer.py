"""The session writer: the one place that produces session files (``docs/session-file.md``).

Both ``acq simulate`` and the live recorder write through ``SessionWriter``. It writes to
``NAME.mcap.partial`` and renames to ``NAME.mcap`` on ``finish()``, never overwrites a session,
and closes a zstd chunk whenever the chunk's messages span ``chunk_span_s`` of log time or
``chunk_span_s`` of wall time has passed, flushing it to the OS, so a crash loses at most that.

Messages are JSON (schemas generated from ``schemas.messages``) except camera images, which are
``foxglove.CompressedImage`` protobuf so that Foxglove shows them.

Compression is chosen per chunk (MCAP records it in each chunk): zstd, unless most of the
chunk's bytes are camera images, which are PNG or JPEG already (zstd on them buys nothing, a
ratio of 1.000, for ~0.4 ms a 960×540 frame); such a chunk is stored uncompressed. Each chunk
carries one CRC (MCAP's ``uncompressed_crc``, which the salvage scan checks); the optional
data-section CRC, a second pass over the same bytes, stays off.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import IO, Self

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from schemas import topics
from schemas.jsonschema import message_schema_bytes
from schemas.messages import COMPRESSED_IMAGE_SCHEMA, Message, message_json
from schemas.session import SessionInfo, SimulationTruth
from schemas.version import software_version
from sessions.checksums import with_crc
from sessions.chunk_out import ChunkOut, PlannedChunk, plan_chunk, take_registered, write_chunk
from sessions.errors import SessionExistsError, SessionWriteError
from sessions.files import PROFILE, free_space, partial_path

#: Chunk compression by name.
CHUNK_COMPRESSION = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}


class SessionWriter:
    """Writes one session file. Use as a context manager; ``finish()`` makes it final.

    Leaving the ``with`` block without ``finish()`` (an exception) still writes a valid, finished
    MCAP file, but leaves it under the ``.partial`` name so it is never taken for a complete
    session; ``acq recover`` or a rename makes it one.
    """

    def __init__(
        self,
        path: Path,
        info: SessionInfo,
        *,
        chunk_span_s: float = 1.0,
        chunk_size_bytes: int = 4 * 1024 * 1024,
        fsync: bool = False,
        compression: str = "zstd",
        background_writes: bool = False,
    ) -> None:
        """``compression``: ``zstd`` (the default) or ``none``, for every chunk that is not
        mostly images (those are always stored uncompressed); ``none`` suits writers that care
        for speed over size.

        ``background_writes``: a closed chunk's CRC and its write to the OS (GIL-free work,
        about 1 ms a MB) run on a thread while the caller goes on; one chunk at most is in
        flight, and its failure is raised by the next ``flush``, ``add_metadata``,
        ``add_attachment``, ``finish`` or ``close``. For bulk writers (imports)."""
        if compression not in CHUNK_COMPRESSION:
            raise ValueError(f"chunk compression {compression!r}: expected one of zstd, none")
        self.path = Path(path)
        self.partial = partial_path(self.path)
        for p in (self.path, self.partial):
            if p.exists():
                raise SessionExistsError(f"{p}: a session file is already there; not overwriting")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._stream: IO[bytes] = open(self.partial, "xb")  # noqa: SIM115 (closed in close())
        except FileExistsError as exc:
            raise SessionExistsError(f"{self.partial}: a session file is already there") from exc
        self._chunk_span_ns = int(chunk_span_s * 1e9)
        self._chunk_size = chunk_size_bytes
        self._compression = CHUNK_COMPRESSION[compression]
        self._fsync = fsync
        self._pool = (
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="session-chunks")
            if background_writes
            else None
        )
        self._pending: Future[None] | None = None
        self._broken: OSError | None = None
        """The first failed write: the file's end is unknown after it."""
        # The size limit is applied here (``_add``), so that the chunk's compression can be
        # chosen before it is closed; the library's own limit is never reached.
        self._writer = Writer(
            self._stream,
            chunk_size=_NEVER,
            compression=CHUNK_COMPRESSION[compression],
            enable_data_crcs=False,
        )
        self._chunk = ChunkOut()
        self._chunk_bytes = 0
        self._chunk_image_bytes = 0
        self._writer.start(profile=PROFILE, library=f"forcekit {software_version()}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._chunk_first_ns: int | None = None
        self._last_flush_wall = time.monotonic()
        self._good_end = 0
        """Bytes of the file up to the end of the last successful flush."""
        self._closed = False
        self._finished = False
        self.messages_written = 0
        self.info = info
        self.add_metadata(topics.SESSION_METADATA, session_metadata(info))

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- channels --------------------------------------------------------------------------
    def _schema_id(self, schema_name: str) -> int:
        sid = self._schemas.get(schema_name)
        if sid is None:
            if schema_name == COMPRESSED_IMAGE_SCHEMA:
                data = build_file_descriptor_set(CompressedImage).SerializeToString()
                sid = self._writer.register_schema(schema_name, "protobuf", data)
            else:
                data = message_schema_bytes(schema_name)
                sid = self._writer.register_schema(schema_name, "jsonschema", data)
            take_registered(self._writer, self._chunk)
            self._schemas[schema_name] = sid
        return sid

    def channel(self, topic: str, schema_name: str | None = None) -> int:
        """The channel id of ``topic``, registering it (with its contract-1 schema) if new."""
        cid = self._channels.get(topic)
        if cid is None:
            if schema_name is None:
                schema_name = topics.TOPIC_SPECS[topic].schema_name
            encoding = "protobuf" if schema_name == COMPRESSED_IMAGE_SCHEMA else "json"
            cid = self._writer.register_channel(topic, encoding, self._schema_id(schema_name))
            take_registered(self._writer, self._chunk)
            self._channels[topic] = cid
        return cid

    # -- writing ---------------------------------------------------------------------------
    def write(self, topic: str, message: Message, log_time_ns: int, sequence: int = 0) -> None:
        """Write one JSON message; ``log_time_ns`` is the host receive time (UNIX ns)."""
        self.write_json(topic, message_json(message), log_time_ns, sequence)

    def write_json(self, topic: str, data: bytes, log_time_ns: int, sequence: int = 0) -> None:
        """Write an already-serialised JSON message (fast path for bulk writers).

        The bytes must validate against the topic's schema; the caller guarantees it.
        """
        cid = self._channels.get(topic)
        self._add(self.channel(topic) if cid is None else cid, data, log_time_ns, sequence)

    def write_image(
        self,
        topic: str,
        data: bytes | memoryview,
        image_format: str,
        log_time_ns: int,
        *,
        frame_id: str = "camera_left",
        sequence: int = 0,
    ) -> None:
        """Write one encoded camera frame (``png`` or ``jpeg``) as foxglove.CompressedImage.

        ``bytes`` or a read-only ``memoryview`` is written from where it is, when its chunk is
        (it must stay valid until then); other buffers are copied."""
        if self._closed:
            raise SessionWriteError(f"{self.partial}: the session writer is closed")
        head, tail = image_wrapping(frame_id, len(data), image_format, log_time_ns)
        cid = self.channel(topic, COMPRESSED_IMAGE_SCHEMA)
        self._chunk.add_message(cid, sequence & 0xFFFFFFFF, log_time_ns, head, data, tail)
        self._counted(len(head) + len(data) + len(tail), log_time_ns, image=True)

    def _add(self, channel_id: int, data: bytes, log_time_ns: int, sequence: int) -> None:
        if self._closed:
            raise SessionWriteError(f"{self.partial}: the session writer is closed")
        self._chunk.add_small(channel_id, sequence & 0xFFFFFFFF, log_time_ns, data)
        # as ``_counted`` (inline: once a message)
        self.messages_written += 1
        self._chunk_bytes += len(data)
        first = self._chunk_first_ns
        if first is None:
            first = self._chunk_first_ns = log_time_ns
        if log_time_ns - first >= self._chunk_span_ns or self._chunk_bytes > self._chunk_size:
            self.flush()

    def _counted(self, size: int, log_time_ns: int, image: bool = False) -> None:
        """Account for one message of ``size`` bytes; close the chunk when it is full."""
        self.messages_written += 1
        self._chunk_bytes += size
        if image:
            self._chunk_image_bytes += size
        if self._chunk_first_ns is None:
            self._chunk_first_ns = log_time_ns
        if (
            log_time_ns - self._chunk_first_ns >= self._chunk_span_ns
            or self._chunk_bytes > self._chunk_size
        ):
            self.flush()

    def tick(self) -> None:
        """Flush if ``chunk_span_s`` of wall time passed since the last flush (live use)."""
        if time.monotonic() - self._last_flush_wall >= self._chunk_span_ns / 1e9:
            self.flush()

    def _chunk_compression(self) -> CompressionType:
        """The chunk in progress's compression: none when images are most of its bytes
        (PNG and JPEG do not shrink further), else the writer's own."""
        images = 2 * self._chunk_image_bytes > self._chunk_bytes
        return CompressionType.NONE if images else self._compression

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (and the disk, with ``fsync``);
        with ``background_writes``, start handing it over."""
        try:
            self._settle()
            planned = plan_chunk(self._writer, self._chunk, self._chunk_compression())
            if planned is not None:
                self._chunk = ChunkOut()
            if self._pool is not None:
                self._pending = self._pool.submit(self._write_out, planned)
            else:
                self._write_out(planned)
        except OSError as exc:
            raise self._failed("writing", exc) from exc
        self._chunk_first_ns = None
        self._chunk_bytes = self._chunk_image_bytes = 0
        self._last_flush_wall = time.monotonic()

    def _write_out(self, planned: PlannedChunk | None) -> None:
        """Write a settled chunk (if any) and flush the stream (as the library's ``flush``
        does: nothing else is ever left in its record builder)."""
        stream: IO[bytes] = getattr(self._writer, "_Writer__stream")  # noqa: B009
        if planned is not None:
            planned.write(stream)
        stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._good_end = stream.tell()

    def _settle(self) -> None:
        """Wait for the chunk being written in the background; raise what failed there."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Write a metadata record (string → string) with its ``crc32`` key
        (``sessions.checksums``).

        MCAP gives metadata no CRC of its own; the key lets a reader tell a damaged record.
        """
        try:
            self._settle()
            self._writer.add_metadata(name, with_crc(values))
        except OSError as exc:
            raise self._failed("writing", exc) from exc

    def add_simulation_truth(self, truth: SimulationTruth) -> None:
        """Write the ``simulation`` metadata record of a simulated session."""
        self.add_metadata(
            topics.SIMULATION_METADATA,
            {"json": truth.model_dump_json(), "seed": str(truth.seed)},
        )

    def add_attachment(
        self,
        name: str,
        data: bytes,
        media_type: str = "application/octet-stream",
        time_ns: int | None = None,
    ) -> None:
        """Attach a file (the rig config, a device's calibration); ``time_ns`` defaults to now."""
        now = time.time_ns() if time_ns is None else time_ns
        try:  # the MCAP library writes the attachment's CRC, which the reader checks
            self._settle()
            self._writer.add_attachment(
                create_time=now, log_time=now, name=name, media_type=media_type, data=data
            )
        except OSError as exc:
            raise self._failed("writing", exc) from exc

    @property
    def bytes_written(self) -> int:
        """Bytes on disk so far (flushed chunks and records)."""
        try:
            return self._stream.tell()
        except (OSError, ValueError):
            return 0

    # -- ending ----------------------------------------------------------------------------
    def finish(self) -> Path:
        """Write the summary, close the file and rename it to its final name."""
        self._close_stream()
        if self.path.exists():
            raise SessionExistsError(f"{self.path}: appeared while recording; kept {self.partial}")
        os.replace(self.partial, self.path)
        self._finished = True
        return self.path

    def close(self) -> None:
        """Idempotent: finish the MCAP structure but keep the ``.partial`` name."""
        self._close_stream()

    def _close_stream(self) -> None:
        if self._closed:
            return
        self._closed = True
        failure: OSError | None = self._broken
        try:
            if failure is not None:  # the stream's end is unknown: write nothing more
                raise failure
            self._settle()
            self._chunk = write_chunk(self._writer, self._chunk, self._chunk_compression())
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._stream.flush()
            if self._fsync:
                os.fsync(self._stream.fileno())
        except OSError as exc:
            failure = exc
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
        try:
            self._stream.close()  # flushes what is buffered: a full disk can fail here too
        except OSError as exc:
            failure = failure or exc
        if failure is not None:
            self._cut_back()
            raise self._failed("finishing", failure) from failure

    def _cut_back(self) -> None:
        """After a failed write, cut the ``.partial`` back to its last whole flushed chunk.

        The tail written since then may hold half a record; without it the file ends on a
        record boundary (the salvage scan reads it the same either way) and gives back space.
        """
        try:
            if 0 < self._good_end < self.partial.stat().st_size:
                os.truncate(self.partial, self._good_end)
        except OSError:
            pass  # the file keeps its tail; still readable by the salvage scan

    def _failed(self, action: str, exc: OSError) -> SessionWriteError:
        """One line naming the file, the error and the free space left on its disk. The
        writer writes nothing more but the cut back to its last whole chunk, on closing."""
        self._broken = self._broken or exc
        why = exc.strerror or str(exc) or type(exc).__name__
        return SessionWriteError(
            f"{self.partial}: {action} failed: {why} ({free_space(self.partial)})"
        )


_NEVER = 1 << 62
"""A chunk size the mcap library never reaches (``SessionWriter`` closes chunks itself)."""


def _varint(value: int) -> bytes:
    """A protobuf base-128 varint of a non-negative ``value``."""
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _field(tag: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field (omitted when empty, as proto3 writes it)."""
    return bytes([tag]) + _varint(len(payload)) + payload if payload else b""


def image_wrapping(
    frame_id: str, data_size: int, image_format: str, log_time_ns: int
) -> tuple[bytes, bytes]:
    """The bytes before and after an image's ``data_size`` bytes of data in its
    ``foxglove.CompressedImage`` message, as ``SerializeToString`` orders them (by field
    number: timestamp 1, data 2, format 3, frame_id 4), so the frame is copied once, into the
    chunk. A test checks them against the protobuf library."""
    seconds, nanos = divmod(log_time_ns, 1_000_000_000)
    stamp = (b"\x08" + _varint(seconds) if seconds else b"") + (
        b"\x10" + _varint(nanos) if nanos else b""
    )
    head = b"\x0a" + _varint(len(stamp)) + stamp
    if data_size:
        head += b"\x12" + _varint(data_size)
    tail = _field(0x1A, image_format.encode()) + _field(0x22, frame_id.encode())
    return head, tail


def session_metadata(info: SessionInfo) -> dict[str, str]:
    """The ``session`` metadata record: the whole info as JSON plus a few flat keys for tools."""
    return {
        "json": info.model_dump_json(),
        "clip": info.clip.name,
        "configuration": str(info.clip.configuration),
        "material": str(info.clip.material),
        "tool": str(info.clip.tool),
        "index": str(info.clip.index),
        "operator": info.operator,
        "software_version": info.software_version,
    }
