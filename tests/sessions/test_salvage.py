"""The one salvage scan: the reader and ``acq recover`` keep the same records of a cut file."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from sessions.reader import SessionReader
from sessions.recover import recover_session
from sessions.salvage import SalvageScan
from tests.dataset import fixtures_sessions as fx


@pytest.mark.parametrize("fraction", [0.35, 0.8])
def test_reader_and_recovery_keep_the_same(tmp_path: Path, fraction: float) -> None:
    whole = fx.write_session(tmp_path / "whole", seconds=2.0)
    data = whole.read_bytes()
    cut = tmp_path / "C_M1_T1_01.mcap.partial"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with SessionReader(cut) as r:
            salvage = r.salvage
            per_topic = {t: s.count for t, s in r.topics.items() if s.count}
    report = recover_session(cut)
    assert salvage is not None and not report.complete
    assert report.messages == salvage.kept_messages
    assert report.bytes_read == salvage.kept_bytes
    assert report.kept_s == pytest.approx(salvage.kept_seconds)
    assert report.per_topic == per_topic
    with SessionReader(report.output, strict=True) as again:
        assert again.salvage is None
        assert {t: s.count for t, s in again.topics.items() if s.count} == per_topic


def test_whole_file_scans_to_its_data_end(tmp_path: Path) -> None:
    path = fx.write_session(tmp_path, seconds=0.5)
    data = path.read_bytes()
    scan = SalvageScan(data, len(data))
    kinds = {type(r).__name__ for r in scan}
    assert scan.data_end and scan.damage is None
    assert {"Header", "Metadata", "Attachment", "WholeChunk"} <= kinds


def test_foreign_bytes_are_damage_at_byte_zero() -> None:
    scan = SalvageScan(b"PK\x03\x04 not mcap", 15)
    assert list(scan) == [] and scan.damage is not None and scan.damage.offset == 0
