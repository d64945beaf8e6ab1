"""Damage costs only what it touched: a flipped bit, a flipped length field or a damaged
attachment loses that record, and every intact chunk after it is still read and recovered.

Each test flips bytes of a whole session file (``tests.dataset.fixtures_sessions``, 2 s in
chunks of 0.25 s) at a place found through the MCAP library's summary.
"""

from __future__ import annotations

import random
import struct
import warnings
from pathlib import Path

import pytest
from mcap.reader import make_reader

from sessions.checksums import METADATA_CRC_KEY, metadata_crc
from sessions.errors import SessionDamagedError
from sessions.reader import SessionReader
from sessions.recover import recover_session
from sessions.salvage import SalvageScan
from tests.dataset import fixtures_sessions as fx

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "sessions"


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fx.write_session(tmp_path_factory.mktemp("s"), seconds=2.0)


def _summary(path: Path) -> object:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return summary


def _chunks(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record."""
    s = _summary(path)
    return [(ci.chunk_start_offset, ci.chunk_length) for ci in s.chunk_indexes]  # type: ignore[attr-defined]


def _flipped(src: Path, dst: Path, at: int, bit: int = 0) -> Path:
    data = bytearray(src.read_bytes())
    data[at] ^= 1 << bit
    dst.write_bytes(bytes(data))
    return dst


def _quiet_reader(path: Path) -> SessionReader:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return SessionReader(path)


def _total(path: Path) -> int:
    with SessionReader(path, strict=True) as r:
        return sum(t.count for t in r.topics.values())


def test_flipped_bit_in_one_chunk_loses_only_that_chunk(tmp_path: Path, session: Path) -> None:
    chunks = _chunks(session)
    offset, length = chunks[2]
    bad = _flipped(session, tmp_path / "C_M1_T1_01.mcap", offset + length // 2, 3)
    total = _total(session)
    with SessionReader(session) as whole:
        force_whole = whole.read_arrays(images=False).force.log_time_ns.size
    with SessionReader(bad) as r, pytest.warns(UserWarning, match=r"skipped bytes"):
        arrays = r.read_arrays(images=False)
    assert r.salvage is not None and r.salvage.kept_chunks == len(chunks) - 1
    (skipped,) = r.salvage.skipped
    assert (skipped.start, skipped.end) == (offset, offset + length)
    assert skipped.messages is not None and skipped.first_ns is not None
    with _quiet_reader(bad) as again:
        kept = sum(1 for _ in again.iter_raw())
        assert again.salvage is not None and again.salvage.kept_messages == kept
    assert kept + skipped.messages == total
    lost_force = arrays.force.log_time_ns
    assert 0 < force_whole - lost_force.size < force_whole // 2  # one chunk's worth, not half
    assert not ((lost_force >= skipped.first_ns) & (lost_force <= (skipped.last_ns or 0))).any()
    report = recover_session(bad, tmp_path / "R.mcap")
    assert not report.complete and len(report.skipped) == 1
    assert report.messages == kept
    assert _total(report.output) == report.messages


def test_flipped_chunk_length_skips_one_chunk_not_half_the_file(
    tmp_path: Path, session: Path
) -> None:
    chunks = _chunks(session)
    offset, _length = chunks[1]
    bad = _flipped(session, tmp_path / "C_M1_T1_01.mcap", offset + 1 + 5, 4)  # length byte 5
    total = _total(session)
    report = recover_session(bad, tmp_path / "R.mcap")
    assert len(report.skipped) == 1 and report.skipped[0].start == offset
    assert report.skipped[0].messages is not None
    assert report.messages + report.skipped[0].messages == total
    with SessionReader(report.output, strict=True) as r:
        r.require()
        assert sum(t.count for t in r.topics.values()) == report.messages
    with _quiet_reader(bad) as r:  # the summary is intact: the chunk fails on reading
        kept = sum(1 for _ in r.iter_raw())
        assert r.salvage is not None and r.salvage.kept_chunks == len(chunks) - 1
    assert kept == report.messages


def _attachment_offset(path: Path) -> int:
    s = _summary(path)
    (ai,) = s.attachment_indexes  # type: ignore[attr-defined]
    return int(ai.offset)


@pytest.mark.parametrize("summary", [True, False])
def test_flipped_attachment_length_costs_only_the_attachment(
    tmp_path: Path, session: Path, summary: bool
) -> None:
    at = _attachment_offset(session)
    # the attachment's data length (after log time, create time, name and media type)
    data = session.read_bytes()
    name_len = struct.unpack_from("<I", data, at + 9 + 16)[0]
    media_at = at + 9 + 16 + 4 + name_len
    media_len = struct.unpack_from("<I", data, media_at)[0]
    length_at = media_at + 4 + media_len
    bad = _flipped(session, tmp_path / "C_M1_T1_01.mcap", length_at + 6, 2)
    if not summary:
        bad.write_bytes(bad.read_bytes()[:-200])  # no footer either: the scan reads it
    total = _total(session)
    with pytest.warns(UserWarning, match=r"attachment .rig\.toml.|attachment record"):
        r = SessionReader(bad)
    with r:
        r.require()  # every topic is there
        assert "rig.toml" not in r.attachments
        assert r.damaged
        assert sum(1 for _ in r.iter_raw()) == total
    report = recover_session(bad, tmp_path / "R.mcap")
    assert report.messages == total and report.attachments == 0


def test_metadata_checksum_names_the_record(tmp_path: Path, session: Path) -> None:
    data = session.read_bytes()
    text = b'"operator":"'
    where = data.index(text)  # inside the session metadata's json value
    bad = bytearray(data)
    bad[where + len(text)] ^= 0x01
    path = tmp_path / "C_M1_T1_01.mcap"
    path.write_bytes(bytes(bad))
    with pytest.raises(SessionDamagedError, match=r"metadata record 'session': crc32"):
        SessionReader(path, strict=True)
    with pytest.warns(UserWarning, match=r"metadata record 'session'"), SessionReader(path) as r:
        assert r.damaged and any("'session'" in p for p in r.problems)


def test_attachment_crc_names_the_attachment(tmp_path: Path, session: Path) -> None:
    data = session.read_bytes()
    where = data.index(b"name = 'test'")
    bad = bytearray(data)
    bad[where] ^= 0x20
    path = tmp_path / "C_M1_T1_01.mcap"
    path.write_bytes(bytes(bad))
    with pytest.raises(SessionDamagedError, match=r"attachment 'rig\.toml': CRC"):
        SessionReader(path, strict=True)
    report = recover_session(path, tmp_path / "R.mcap")
    assert report.attachments == 0 and any("rig.toml" in p for p in report.problems)


def test_metadata_crc_key_is_written_and_checks() -> None:
    values = {"json": "{}", "clip": "C_M1_T1_01"}
    assert metadata_crc(values) == metadata_crc({**values, METADATA_CRC_KEY: "whatever"})
    assert metadata_crc(values) != metadata_crc({**values, "clip": "C_M1_T1_02"})


@pytest.mark.parametrize("name", sorted(p.name for p in FIXTURES.glob("*.mcap")))
def test_older_files_without_checksums_read_as_not_checked(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with SessionReader(FIXTURES / name, strict=True) as r:
            assert r.problems == [] and not r.damaged


def test_random_bit_flips_keep_every_untouched_chunk(tmp_path: Path, session: Path) -> None:
    """Whatever byte of the data section flips, every chunk it did not touch is kept."""
    chunks = _chunks(session)
    data_start, data_end = chunks[0][0], chunks[-1][0] + chunks[-1][1]
    rng = random.Random(7)
    original = session.read_bytes()[:-300]  # no summary: the scan has to resynchronise
    for trial in range(12):
        at = rng.randrange(data_start, data_end)
        bad = bytearray(original)
        bad[at] ^= 1 << rng.randrange(8)
        touched = sum(o <= at < o + n for o, n in chunks)
        scan = SalvageScan(bytes(bad), len(bad), payloads=False)
        kept = {r.offset for r in scan if type(r).__name__ == "WholeChunk"}
        intact = {o for o, n in chunks if not o <= at < o + n}
        assert intact <= kept, (trial, at)
        assert len(kept) >= len(chunks) - touched


def test_truncation_still_keeps_exactly_the_whole_chunks_before_the_cut(
    tmp_path: Path, session: Path
) -> None:
    chunks = _chunks(session)
    data = session.read_bytes()
    for offset, length in chunks[1:-1]:
        cut = offset + length // 3
        scan = SalvageScan(data[:cut], cut, payloads=False)
        kept = [r.offset for r in scan if type(r).__name__ == "WholeChunk"]
        assert kept == [o for o, n in chunks if o + n <= cut]
        assert scan.skipped and scan.skipped[-1].end == cut
