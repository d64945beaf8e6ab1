"""``acq verify`` through the CLI."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.app import app
from cli.errors import EXIT_DATASET
from tests.dataset import fixtures_datasets as fd

WIDE = {"COLUMNS": "200"}


def test_verify_ok_and_problems(tmp_path: Path) -> None:
    ds = fd.make_dataset(tmp_path / "ds")
    runner = CliRunner()
    ok = runner.invoke(app, ["verify", str(ds)], env=WIDE)
    assert ok.exit_code == 0, ok.stderr
    assert "ok (3 shards, 9 rows)" in ok.stdout
    (ds / "data" / "train" / "shard-00001.parquet").unlink()
    (ds / "data" / "train" / ".shard-00002.parquet.tmp").write_bytes(b"")
    bad = runner.invoke(app, ["verify", str(ds)], env=WIDE)
    assert bad.exit_code == EXIT_DATASET
    lines = bad.stderr.splitlines()
    assert f"error: {ds}/data/train/shard-00001.parquet: listed in info.json but missing" in lines
    assert any(".shard-00002.parquet.tmp: leftover temporary file" in line for line in lines)
    assert lines[-1] == f"2 problem(s) in {ds}"


def test_help_has_an_example() -> None:
    result = CliRunner().invoke(app, ["verify", "--help"], env=WIDE)
    assert result.exit_code == 0
    assert "Example: acq verify" in result.stdout
