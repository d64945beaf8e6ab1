"""File helpers every stage shares: a file's sha256, and writes that appear whole or not at all.

Stdlib only, so that every package (``schemas`` included) may import it.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

#: Bytes read at a time while hashing (bounded memory for files of any size).
HASH_BLOCK_BYTES = 1 << 20
#: Suffix of the temporary file an atomic write fills before its rename.
TEMP_SUFFIX = ".tmp"


class HashStoppedError(Exception):
    """A ``sha256_file`` whose ``stop`` said to stop before the file's end."""


def sha256_file(path: Path, *, stop: Callable[[], bool] | None = None) -> str:
    """Hex sha256 of a file's bytes; ``OSError`` propagates (callers name what the file is).

    ``stop`` is asked before each block (``HASH_BLOCK_BYTES``); ``HashStoppedError`` is raised once
    it says True, so that a hash nobody waits for any more ends within a block.
    """
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(HASH_BLOCK_BYTES):
            if stop is not None and stop():
                raise HashStoppedError(str(path))
            digest.update(block)
    return digest.hexdigest()


@contextmanager
def atomic_path(path: Path, *, fsync: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` (``.{name}.XXXX.tmp``, same folder, so the rename is
    atomic) for the caller to fill; renamed onto ``path`` when the block ends, removed when it
    raises. Readers therefore see the old file or the whole new one, never a part.

    ``fsync`` flushes the file to disk before the rename (for files a crash must not leave
    empty, such as a manifest written by hand once). The parent folder is created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: Path, data: bytes, *, fsync: bool = False) -> None:
    """Write ``data`` to ``path`` through ``atomic_path``."""
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data)
