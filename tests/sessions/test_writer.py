from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from schemas import topics
from schemas.messages import WrenchSample
from sessions.errors import SessionExistsError, SessionWriteError
from sessions.files import partial_path
from sessions.writer import SessionWriter
from tests.dataset import fixtures_sessions as fx
from tests.sessions.writer_inputs import wrench

CLIP = "C_M1_T1_03"
#: The session's start (the header's), ns; sample ``i`` is stamped ``T0 + i`` ms.
T0 = fx.START_NS


def _write(path: Path, seconds: float = 3.0) -> Path:
    with SessionWriter(path, fx.session_info(CLIP)) as w:
        for i in range(int(seconds * 1000)):
            w.write(topics.FORCE, wrench(i), T0 + i * 1_000_000, sequence=i)
        w.write_image(
            topics.CAMERA_IMAGE, b"\x89PNG fake", "png", T0 + int(seconds * 1e9), sequence=0
        )
        w.add_attachment("rig.toml", b"name='x'\n", "application/toml", time_ns=T0)
        return w.finish()


def test_written_file_reads_in_a_conformant_reader(tmp_path: Path) -> None:
    path = _write(tmp_path / "C_M1_T1_03.mcap")
    assert path.exists()
    assert not partial_path(path).exists()
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics.message_count == 3001
        schemas = {s.name: s.encoding for s in summary.schemas.values()}
        assert schemas == {
            "forcekit.WrenchSample": "jsonschema",
            "foxglove.CompressedImage": "protobuf",
        }
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["session"]["clip"] == "C_M1_T1_03"
        assert json.loads(meta["session"]["json"])["operator"] == "tester"
        assert [a.name for a in reader.iter_attachments()] == ["rig.toml"]
        first = next(reader.iter_messages(topics=[topics.FORCE]))
        assert WrenchSample.model_validate_json(first[2].data).ft_sequence == 0
        assert first[2].log_time == T0


def test_a_chunk_closes_every_second_of_log_time(tmp_path: Path) -> None:
    path = _write(tmp_path / "C_M1_T1_03.mcap", seconds=3.0)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in summary.chunk_indexes]
    assert len(spans) >= 3
    assert max(spans) <= 1.0


def test_refuses_to_overwrite_a_session_or_its_partial(tmp_path: Path) -> None:
    path = _write(tmp_path / "C_M1_T1_03.mcap")
    with pytest.raises(SessionExistsError, match="not overwriting"):
        SessionWriter(path, fx.session_info(CLIP))
    other = tmp_path / "C_M1_T1_04.mcap"
    partial_path(other).write_bytes(b"")
    with pytest.raises(SessionExistsError):
        SessionWriter(other, fx.session_info(CLIP))


def test_an_exception_leaves_a_readable_partial(tmp_path: Path) -> None:
    path = tmp_path / "C_M1_T1_03.mcap"
    with pytest.raises(RuntimeError), SessionWriter(path, fx.session_info(CLIP)) as w:
        for i in range(1500):
            w.write(topics.FORCE, wrench(i), T0 + i * 1_000_000)
        raise RuntimeError("operator pulled the plug")
    assert not path.exists()
    with partial_path(path).open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        assert summary.statistics.message_count == 1500


def test_flushed_chunks_survive_truncation(tmp_path: Path) -> None:
    """What a SIGKILL leaves: the file ends mid-way; every flushed chunk is still whole."""
    path = tmp_path / "C_M1_T1_03.mcap"
    w = SessionWriter(path, fx.session_info(CLIP))
    for i in range(2500):
        w.write(topics.FORCE, wrench(i), T0 + i * 1_000_000)
    # No finish(): read what is on disk as a crash would leave it.
    data = partial_path(path).read_bytes()
    count = 0
    with pytest.raises(Exception):  # noqa: B017 - the stream ends without a footer
        for record in StreamReader(__import__("io").BytesIO(data)).records:
            count += type(record).__name__ == "Message"
    assert count >= 2000
    w.close()


class _FullDisk:
    """A stream that fails with ENOSPC once ``limit`` bytes were written."""

    def __init__(self, inner: object, limit: int) -> None:
        self.inner = inner
        self.limit = limit
        self.written = 0

    def write(self, data: bytes) -> int:
        import errno

        if self.written + len(data) > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.written += len(data)
        return self.inner.write(data)  # type: ignore[attr-defined, no-any-return]

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


def test_disk_full_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "C_M1_T1_03.mcap"
    w = SessionWriter(path, fx.session_info(CLIP))
    full = _FullDisk(w._stream, limit=20_000)
    w._writer._Writer__stream = full  # type: ignore[attr-defined]
    with pytest.raises(SessionWriteError, match="No space left"):
        for i in range(100_000):
            w.write(topics.FORCE, wrench(i), T0 + i * 1_000_000)
    with pytest.raises(SessionWriteError):
        w.close()
    assert partial_path(path).stat().st_size <= 20_000
