"""The importer's and exporter's only contact with session files: the one writer and reader.

Everything the importers write goes through ``SessionWriter``, in this process (``session_out``)
or in a child process (``session_out_pipelined``, ``pipe_writer``); an import that fails removes
its ``.partial`` file, so nothing half-written stays in the output folder.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Iterator
from pathlib import Path

from acquisition.importers.pipe_writer import PipeWriter, SessionSink
from schemas.session import SessionInfo
from schemas.version import software_version
from sessions.files import partial_path
from sessions.reader import SessionReader
from sessions.writer import SessionWriter

__all__ = [
    "SessionReader",
    "SessionSink",
    "SessionWriter",
    "session_out",
    "session_out_pipelined",
    "software_version",
]


@contextlib.contextmanager
def session_out(
    path: Path, info: SessionInfo, *, compression: str = "zstd", background_writes: bool = False
) -> Iterator[SessionWriter]:
    """A writer for ``path`` that renames it into place on success and leaves nothing on error.

    ``compression`` and ``background_writes``: as ``SessionWriter`` takes them.
    """
    writer = SessionWriter(path, info, compression=compression, background_writes=background_writes)
    try:
        yield writer
    except BaseException:
        with contextlib.suppress(Exception):
            writer.close()
        partial_path(path).unlink(missing_ok=True)
        raise
    writer.finish()


@contextlib.contextmanager
def session_out_pipelined(
    path: Path, info: SessionInfo, *, compression: str = "zstd"
) -> Iterator[SessionSink]:
    """``session_out`` with the writer in a child process (``PipeWriter``), so that writing
    overlaps reading. Where this process may not have children (it is itself a daemonic
    worker) or cannot fork, the writer stays in-process."""
    if (
        multiprocessing.current_process().daemon
        or "fork" not in multiprocessing.get_all_start_methods()
    ):
        with session_out(path, info, compression=compression) as inline:
            yield inline
        return
    writer = PipeWriter(path, info, compression=compression)
    try:
        yield writer
    except BaseException:
        writer.abort()
        partial_path(path).unlink(missing_ok=True)
        raise
    writer.finish()
