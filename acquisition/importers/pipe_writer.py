"""The session writer in a second process, so that reading a bag and writing its session overlap.

An import is three costs of about the same size, all Python-bound (so threads would take turns
on one core): reading and deserialising the bag, converting its messages to contract-1 JSON, and
the MCAP library building the session's records. ``PipeWriter`` moves the last to a child
process: the importer's calls are batched and sent over a pipe, and the child replays them, in
order, on an ordinary ``SessionWriter``. The file is the same as one written in-process.

Errors: a failure in the child (a full disk, say) is raised in the importer as the
``SessionWriteError`` it was, at the next batch sent or at ``finish()``; the child keeps
draining the pipe meanwhile so that the importer never blocks on a child that stopped reading.
An importer that fails calls ``abort()``: the child closes the file and removes the ``.partial``.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Protocol

from schemas.session import SessionInfo
from sessions.errors import SessionError, SessionWriteError
from sessions.files import partial_path
from sessions.writer import CHUNK_COMPRESSION, SessionWriter

#: Bytes of payload gathered before a batch goes to the child (bounds the memory in flight:
#: at most this in the importer's batch plus what the pipe and the child hold).
BATCH_BYTES = 4 * 1024 * 1024
#: Calls gathered before a batch goes to the child (small messages: bounds latency).
BATCH_CALLS = 4096

_JSON, _IMAGE, _METADATA = 0, 1, 2
_FINISH, _ABORT = "finish", "abort"


class SessionSink(Protocol):
    """What an importer writes through: ``SessionWriter`` or ``PipeWriter``."""

    def write_json(self, topic: str, data: bytes, log_time_ns: int, sequence: int = 0) -> None:
        """Write an already-serialised JSON message."""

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
        """Write one encoded camera frame."""

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Write a metadata record."""


def _apply(writer: SessionWriter, call: tuple[Any, ...]) -> None:
    kind = call[0]
    if kind == _JSON:
        writer.write_json(call[1], call[2], call[3], call[4])
    elif kind == _IMAGE:
        writer.write_image(call[1], call[2], call[3], call[4], frame_id=call[5], sequence=call[6])
    else:
        writer.add_metadata(call[1], call[2])


def _child(conn: Connection, path: Path, info: SessionInfo, compression: str) -> None:
    """The child's side. It answers twice: once the writer is open (None or the error), then
    once more, with the first error as soon as it happens or, at the end, None or the error of
    finishing. After an error it keeps reading (and dropping) batches until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the importer decides; it sends _ABORT
    try:
        writer = SessionWriter(path, info, compression=compression)
    except BaseException as exc:  # sent to the importer
        conn.send(exc)
        return
    conn.send(None)
    error: BaseException | None = None
    while True:
        msg = conn.recv()
        if msg in (_FINISH, _ABORT):
            break
        if error is None:
            try:
                for call in msg:
                    _apply(writer, call)
            except BaseException as exc:  # sent to the importer
                error = exc
                conn.send(error)
    try:
        if msg == _FINISH and error is None:
            writer.finish()
        else:
            writer.close()
            partial_path(path).unlink(missing_ok=True)
    except BaseException as exc:  # sent to the importer
        if error is None:
            error = exc
            conn.send(error)
            return
    if error is None:
        conn.send(None)


class PipeWriter:
    """``SessionWriter``'s writing calls (``write_json``, ``write_image``, ``add_metadata``),
    carried out by a child process. Use through ``session_out_pipelined``.

    Raises what ``SessionWriter`` raises (``SessionExistsError`` at once, when opening).
    """

    def __init__(self, path: Path, info: SessionInfo, *, compression: str = "zstd") -> None:
        if compression not in CHUNK_COMPRESSION:
            raise ValueError(f"chunk compression {compression!r}: expected one of zstd, none")
        self.path = Path(path)
        self.info = info
        ctx = multiprocessing.get_context("fork")  # the child needs nothing re-imported
        self._conn, child_conn = ctx.Pipe()
        self._proc = ctx.Process(
            target=_child,
            args=(child_conn, self.path, info, compression),
            name=f"session-writer {self.path.name}",
            daemon=True,
        )
        self._proc.start()
        child_conn.close()
        self._batch: list[tuple[Any, ...]] = []
        self._batch_bytes = 0
        self._done = False
        self.messages_written = 0
        opened = self._recv()
        if opened is not None:
            self._end_child()
            raise opened

    def write_json(self, topic: str, data: bytes, log_time_ns: int, sequence: int = 0) -> None:
        """As ``SessionWriter.write_json``."""
        self._queue((_JSON, topic, data, log_time_ns, sequence), len(data))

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
        """As ``SessionWriter.write_image`` (the data is copied: it crosses a pipe)."""
        self._queue(
            (_IMAGE, topic, bytes(data), image_format, log_time_ns, frame_id, sequence), len(data)
        )

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """As ``SessionWriter.add_metadata``."""
        self._queue((_METADATA, name, values), 0)

    def _queue(self, call: tuple[Any, ...], size: int) -> None:
        if self._done:
            raise SessionWriteError(f"{self.path}: the session writer is closed")
        self._batch.append(call)
        self._batch_bytes += size
        self.messages_written += 1
        if self._batch_bytes >= BATCH_BYTES or len(self._batch) >= BATCH_CALLS:
            self._send_batch()

    def _send_batch(self) -> None:
        if self._conn.poll():  # the child failed: stop it, raise its error
            error = self._recv()
            self._stop(_ABORT)
            if error is not None:
                raise error
        batch, self._batch, self._batch_bytes = self._batch, [], 0
        self._send(batch)

    def _send(self, msg: object) -> None:
        try:
            self._conn.send(msg)
        except OSError as exc:
            self._end_child()
            raise SessionWriteError(f"{self.path}: the writer process stopped ({exc})") from exc

    def _recv(self) -> BaseException | None:
        try:
            answer: BaseException | None = self._conn.recv()
        except (EOFError, OSError):
            self._end_child()
            return SessionWriteError(
                f"{self.path}: the writer process ended without finishing the session "
                f"(exit code {self._proc.exitcode})"
            )
        if answer is None or isinstance(answer, SessionError):
            return answer
        return SessionWriteError(f"{self.path}: writing failed: {answer}")

    def _stop(self, how: str) -> None:
        """Tell the child to finish or abort (no answer awaited), then wait for it."""
        with contextlib.suppress(OSError):
            self._conn.send(how)
        self._end_child()

    def _end_child(self) -> None:
        if self._done:
            return
        self._done = True
        self._proc.join()
        self._conn.close()

    def finish(self) -> Path:
        """Send what is left, let the child finish the file; raises what failed there."""
        self._send_batch()
        self._send(_FINISH)
        error = self._recv()
        self._end_child()
        if error is not None:
            raise error
        return self.path

    def abort(self) -> None:
        """Drop what is queued; the child closes the file and removes its ``.partial``."""
        if self._done:
            return
        self._batch = []
        self._stop(_ABORT)
