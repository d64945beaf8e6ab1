"""Curating a damaged source: refused unless ``--salvage``, which curates its intact chunks and
records in ``info.json`` what was lost."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from dataset.curate import curate_dataset
from dataset.errors import CurationError
from schemas.dataset import CurationParameters, load_dataset_info
from schemas.manifest import Split
from tests.dataset import fixtures_curation as fx

ASSIGNMENT = {Split.TRAIN: ["C_M1_T1_01"], Split.VAL: ["L2_M1_T1_01"]}
PARAMS = CurationParameters(size=32, max_shard_rows=100)
DAMAGED = "L2_M1_T1_01"


def _damage_one_chunk(path: Path) -> None:
    """Flip a bit in the middle of the file's last chunk (its summary stays intact)."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 2
    ci = summary.chunk_indexes[-1]
    data = bytearray(path.read_bytes())
    data[ci.chunk_start_offset + ci.chunk_length // 2] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sessions")
    for clips in ASSIGNMENT.values():
        for clip in clips:
            fx.write_clip(root, clip)
    _damage_one_chunk(root / f"{DAMAGED}.mcap")
    return fx.write_manifest(root, ASSIGNMENT, root.parent / "manifest.json")


def test_a_damaged_source_is_refused_without_salvage(manifest: Path, tmp_path: Path) -> None:
    with pytest.raises(CurationError, match=rf"{DAMAGED}\.mcap: .*skipped bytes.*--salvage"):
        curate_dataset(manifest, tmp_path / "out", PARAMS)
    assert not (tmp_path / "out" / "info.json").exists()


def test_salvage_curates_the_intact_chunks_and_records_the_loss(
    manifest: Path, tmp_path: Path
) -> None:
    info = curate_dataset(manifest, tmp_path / "out", PARAMS, salvage=True)
    by_clip = {str(s.clip): s for s in info.sources}
    damaged = by_clip[DAMAGED]
    assert damaged.salvaged is not None and "skipped" in damaged.salvaged
    assert damaged.rows > 0
    assert by_clip["C_M1_T1_01"].salvaged is None
    again = load_dataset_info(tmp_path / "out" / "info.json")
    assert {s.clip: s.salvaged for s in again.sources} == {s.clip: s.salvaged for s in info.sources}


def test_cli_refuses_with_one_line_and_salvages_with_the_option(
    manifest: Path, tmp_path: Path
) -> None:
    from cli.app import app  # the whole app: it installs the log handler the lines go through

    runner = CliRunner()
    args = ["curate", "--manifest", str(manifest), "--size", "32"]
    refused = runner.invoke(app, [*args, "--out", str(tmp_path / "a")])
    assert refused.exit_code == 4, refused.output
    assert "--salvage" in refused.output and "Traceback" not in refused.output
    done = runner.invoke(app, [*args, "--out", str(tmp_path / "b"), "--salvage"])
    assert done.exit_code == 0, done.output
    assert "SALVAGED" in done.output
