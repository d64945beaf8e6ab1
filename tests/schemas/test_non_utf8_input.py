"""Binary files given where text is expected: one line naming the file, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.app import app
from schemas.dataset import load_dataset_info
from schemas.errors import SchemaError
from schemas.manifest import load_manifest
from schemas.rig import RigConfigError, load_rig_config

BINARY = b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x01 not text \xc3\x28"


@pytest.fixture
def binary(tmp_path: Path) -> Path:
    path = tmp_path / "blob.bin"
    path.write_bytes(BINARY)
    return path


def test_a_binary_manifest_is_one_error_naming_the_file(binary: Path) -> None:
    with pytest.raises(SchemaError, match=r"blob\.bin: manifest is not UTF-8"):
        load_manifest(binary)


def test_a_binary_info_json_is_one_error_naming_the_file(binary: Path) -> None:
    with pytest.raises(SchemaError, match=r"blob\.bin: dataset info is not UTF-8"):
        load_dataset_info(binary)


def test_a_binary_rig_toml_is_one_error_naming_the_file(binary: Path) -> None:
    with pytest.raises(RigConfigError, match=r"blob\.bin: rig configuration is not UTF-8"):
        load_rig_config(binary)


def test_acq_curate_with_a_binary_manifest_exits_with_one_line(
    binary: Path, tmp_path: Path
) -> None:
    result = CliRunner().invoke(
        app, ["curate", "--manifest", str(binary), "--out", str(tmp_path / "out")]
    )
    assert result.exit_code == 4, result.output  # curate's code for a bad manifest
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and str(binary) in errors[0] and "UTF-8" in errors[0]
    assert "Traceback" not in result.output


def test_acq_record_with_a_binary_rig_exits_with_one_line(binary: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app,
        [
            "record",
            "--rig",
            str(binary),
            "--out",
            str(tmp_path),
            "--clip",
            "C_M1_T1_01",
            "--duration",
            "1",
        ],
    )
    assert result.exit_code == 2, result.output
    assert str(binary) in result.output and "UTF-8" in result.output
    assert "Traceback" not in result.output
