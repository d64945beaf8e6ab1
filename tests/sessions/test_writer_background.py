"""Background chunk writes give the same file as writing in the caller's thread, and a failure
there is raised, as the same one-line error, by a later call."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from schemas import topics
from sessions.errors import SessionWriteError
from sessions.files import partial_path
from sessions.writer import SessionWriter
from tests.dataset import fixtures_sessions as fx
from tests.sessions.test_writer import _FullDisk
from tests.sessions.writer_inputs import wrench

CLIP = "C_M1_T1_03"
T0 = fx.START_NS


def _write(path: Path, background: bool, compression: str) -> bytes:
    frame = b"\xff\xd8" + bytes(range(256)) * 400  # large enough to be kept by reference
    with SessionWriter(
        path, fx.session_info(CLIP), compression=compression, background_writes=background
    ) as w:
        for i in range(2500):
            t = T0 + i * 1_000_000
            w.write(topics.FORCE, wrench(i), t, sequence=i)
            if i % 33 == 0:
                w.write_image(topics.CAMERA_IMAGE, memoryview(frame), "jpeg", t, sequence=i)
            if i == 1200:
                w.add_attachment("rig.toml", b"name='x'\n", "application/toml", time_ns=T0)
                w.add_metadata("note", {"at": str(i)})
        w.finish()
    return path.read_bytes()


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_background_writes_give_the_same_file(tmp_path: Path, compression: str) -> None:
    here = _write(tmp_path / "a" / f"{CLIP}.mcap", False, compression)
    there = _write(tmp_path / "b" / f"{CLIP}.mcap", True, compression)
    assert len(here) > 100_000
    assert here == there
    assert not [t for t in threading.enumerate() if t.name.startswith("session-chunks")]


def test_a_failed_background_write_is_raised_by_a_later_call(tmp_path: Path) -> None:
    path = tmp_path / f"{CLIP}.mcap"
    w = SessionWriter(path, fx.session_info(CLIP), background_writes=True)
    w._writer._Writer__stream = _FullDisk(w._stream, limit=20_000)  # type: ignore[attr-defined]
    with pytest.raises(SessionWriteError, match="No space left") as err:
        for i in range(100_000):
            w.write(topics.FORCE, wrench(i), T0 + i * 1_000_000)
    assert "\n" not in str(err.value)
    with pytest.raises(SessionWriteError):
        w.close()
    assert partial_path(path).stat().st_size <= 20_000
    assert not [t for t in threading.enumerate() if t.name.startswith("session-chunks")]
