from __future__ import annotations

import re

from typer.testing import CliRunner

from cli.app import app

EXPECTED = {
    "simulate",
    "inspect",
    "record",
    "fake",
    "recover",
    "manifest",
    "curate",
    "verify",
    "train",
    "score",
    "explain",
    "bench",
    "export",
    "report",
    "demo",
}


def test_help_lists_every_command_with_a_purpose() -> None:
    result = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    listed = dict(re.findall(r"│ (\w[\w-]*)\s+(\S.*?)\s*│", result.output))
    missing = EXPECTED - set(listed)
    assert not missing, f"commands missing from acq --help: {sorted(missing)}"
    for name in EXPECTED:
        assert len(listed[name]) > 10, name


def test_every_command_has_help_with_an_example() -> None:
    runner = CliRunner()
    for name in EXPECTED - {"bench", "export"}:  # groups: their commands carry the examples
        result = runner.invoke(app, [name, "--help"], env={"COLUMNS": "200"})
        assert result.exit_code == 0, name
        assert "Example" in result.output, name
