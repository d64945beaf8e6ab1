"""The importer's and exporter's only contact with session files: the one writer and reader.

Everything the importers write goes through ``SessionWriter`` (``session_out``); an import that
fails removes its ``.partial`` file, so nothing half-written stays in the output folder.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from schemas.session import SessionInfo
from schemas.version import software_version
from sessions.files import partial_path
from sessions.reader import SessionReader
from sessions.writer import SessionWriter

__all__ = [
    "SessionReader",
    "SessionWriter",
    "session_out",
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
