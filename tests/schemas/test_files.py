"""The shared file helpers: a file's sha256 and writes that appear whole or not at all."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from schemas.files import (
    HASH_BLOCK_BYTES,
    HashStoppedError,
    atomic_path,
    sha256_file,
    write_bytes_atomic,
)


def test_sha256_of_a_file_spanning_several_blocks(tmp_path: Path) -> None:
    data = bytes(range(256)) * (HASH_BLOCK_BYTES // 256 * 2 + 3)
    path = tmp_path / "f.bin"
    path.write_bytes(data)
    assert sha256_file(path) == hashlib.sha256(data).hexdigest()


def test_an_atomic_write_replaces_the_file_and_leaves_nothing_else(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "info.json"
    write_bytes_atomic(path, b"old")
    write_bytes_atomic(path, b"new", fsync=True)
    assert path.read_bytes() == b"new"
    assert [p.name for p in path.parent.iterdir()] == ["info.json"]


class _BoomError(Exception):
    pass


def test_a_failed_atomic_write_keeps_the_old_file_and_removes_the_temporary(
    tmp_path: Path,
) -> None:
    path = tmp_path / "manifest.json"
    path.write_bytes(b"whole")
    with pytest.raises(_BoomError), atomic_path(path) as tmp:
        tmp.write_bytes(b"ha")
        raise _BoomError
    assert path.read_bytes() == b"whole"
    assert [p.name for p in tmp_path.iterdir()] == ["manifest.json"]


def test_sha256_file_stops_within_a_block_once_told(tmp_path: Path) -> None:
    path = tmp_path / "big.bin"
    path.write_bytes(bytes(3 * HASH_BLOCK_BYTES))
    asked: list[int] = []

    def stop() -> bool:
        asked.append(1)
        return len(asked) >= 2

    with pytest.raises(HashStoppedError, match=r"big\.bin"):
        sha256_file(path, stop=stop)
    assert len(asked) == 2  # asked before each block; the second answer stopped it
    assert (
        sha256_file(path, stop=lambda: False)
        == hashlib.sha256(bytes(3 * HASH_BLOCK_BYTES)).hexdigest()
    )
