"""A reader checks each chunk's CRC once: later reads trust the chunks that passed, skip those
without a wanted topic, and take the frames a timing read left out from where they lie."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from schemas import topics as tp
from sessions import records
from sessions.reader import RawMessage, SessionReader
from tests.dataset import fixtures_sessions as fx


@pytest.fixture(scope="module", params=["zstd", "none"])
def session(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A session whose chunks are zstd (decompressed on reading) or stored (read in place)."""
    return fx.write_session(tmp_path_factory.mktemp("m"), seconds=1.0, compression=request.param)


class _CrcCount:
    """The chunk CRC as ``sessions.records`` calls it (ISA-L's ``crc32``), counting the bytes it
    checks."""

    def __init__(self) -> None:
        self.bytes = 0

    def __call__(self, data: bytes | memoryview, value: int = 0) -> int:
        self.bytes += len(data)
        return zlib.crc32(data, value)


@pytest.fixture
def crc(monkeypatch: pytest.MonkeyPatch) -> _CrcCount:
    count = _CrcCount()

    class _IsalZlib:
        crc32 = count

    monkeypatch.setattr(records, "isal_zlib", _IsalZlib)
    return count


def _chunk_bytes(path: Path) -> int:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sum(ci.uncompressed_size for ci in summary.chunk_indexes)


def _frames(path: Path) -> list[RawMessage]:
    with SessionReader(path) as r:
        return list(r.iter_raw([tp.CAMERA_IMAGE]))


def test_frames_after_the_timing_cost_no_second_crc(session: Path, crc: _CrcCount) -> None:
    expected = _frames(session)  # a reader of its own: every chunk checked
    assert crc.bytes == _chunk_bytes(session)
    crc.bytes = 0
    with SessionReader(session) as r:
        lean = r.read_arrays(images=False)
        assert crc.bytes == _chunk_bytes(session)  # the timing read checks every chunk once
        frames = list(r.iter_raw([tp.CAMERA_IMAGE]))
        again = list(r.iter_raw([tp.CAMERA_IMAGE]))
    assert crc.bytes == _chunk_bytes(session)  # and the frames after it check none again
    assert frames == again == expected
    assert [type(m.data) for m in frames] == [bytes] * len(frames)
    np.testing.assert_array_equal(lean.camera.log_time_ns, [m.log_time_ns for m in frames])


def test_every_topic_after_a_lean_read_is_as_a_fresh_reader_reads_it(session: Path) -> None:
    with SessionReader(session) as fresh:
        expected = list(fresh.iter_raw())
    with SessionReader(session) as r:
        r.read_arrays(images=False)
        assert list(r.iter_raw()) == expected
        assert r.read_arrays().camera.images == [fx.frame_png(i) for i in range(30)]


def test_a_damaged_chunk_is_checked_and_reported_on_every_read(
    tmp_path: Path, session: Path
) -> None:
    data = bytearray(session.read_bytes())
    with session.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[1]
    mid = ci.chunk_start_offset + ci.chunk_length // 2
    data[mid : mid + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with SessionReader(bad) as r:
        with pytest.warns(UserWarning, match="skipped bytes"):
            lean = r.read_arrays(images=False)
        with pytest.warns(UserWarning, match="skipped bytes"):
            frames = list(r.iter_raw([tp.CAMERA_IMAGE]))
    np.testing.assert_array_equal(lean.camera.log_time_ns, [m.log_time_ns for m in frames])
    assert len(frames) < 30


def test_arrays_without_the_contact_truth(session: Path) -> None:
    with SessionReader(session) as r:
        full = r.read_arrays(images=False)
        lean = r.read_arrays(images=False, contact=False)
    assert full.contact is not None and full.contact.log_time_ns.size == 1000
    assert lean.contact is None
    np.testing.assert_array_equal(lean.force.force_n, full.force.force_n)
