"""``acq manifest`` through the CLI."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.app import app
from cli.errors import EXIT_DATASET, EXIT_INPUT
from schemas.manifest import Split, load_manifest
from tests.dataset import fixtures_sessions as fx

WIDE = {"COLUMNS": "200"}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sessions")
    for name in fx.paper_clip_names():
        fx.write_stub(root, name)
    return root


def _manifest(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, ["manifest", *args], env=WIDE)
    return result.exit_code, result.stdout, result.stderr


def test_manifest_paper_preset_writes_and_prints_counts(tmp_path: Path, sessions: Path) -> None:
    out = tmp_path / "manifest.json"
    code, stdout, stderr = _manifest(
        "--sessions", str(sessions), "--preset", "paper", "--seed", "3", "-o", str(out)
    )
    assert code == 0, stderr
    m = load_manifest(out)
    assert m.preset == "paper" and m.seed == 3
    assert {s: len(v) for s, v in m.splits.items()} == {
        Split.TRAIN: 14,
        Split.VAL: 7,
        Split.TEST_SEEN: 7,
        Split.TEST_UNSEEN: 14,
    }
    lines = {line.split("│")[1].strip(): line for line in stdout.splitlines() if "│" in line}
    assert lines["train"].split("│")[2].strip() == "14"
    assert lines["test_unseen"].split("│")[2].strip() == "14"
    assert "42 clips in splits; 0 unused" in stdout


def test_manifest_needs_exactly_one_of_preset_and_rules(tmp_path: Path, sessions: Path) -> None:
    out = str(tmp_path / "m.json")
    code, _o, err = _manifest("--sessions", str(sessions), "-o", out)
    assert code == EXIT_INPUT and "exactly one of --preset" in err
    rules = tmp_path / "r.json"
    rules.write_text("{}")
    code, _o, err = _manifest(
        "--sessions", str(sessions), "--preset", "paper", "--rules", str(rules), "-o", out
    )
    assert code == EXIT_INPUT


def test_manifest_refuses_to_overwrite_without_force(tmp_path: Path, sessions: Path) -> None:
    out = tmp_path / "m.json"
    out.write_text("hand edited")
    args = ["--sessions", str(sessions), "--preset", "paper", "-o", str(out)]
    code, _o, err = _manifest(*args)
    assert code == EXIT_DATASET and "already exists" in err
    assert out.read_text() == "hand edited"
    code, _o, err = _manifest(*args, "--force")
    assert code == 0, err


def test_manifest_errors_exit_4_with_one_line(tmp_path: Path, sessions: Path) -> None:
    out = str(tmp_path / "m.json")
    code, _o, err = _manifest("--sessions", str(sessions), "--preset", "nope", "-o", out)
    assert code == EXIT_DATASET and err.startswith("error: preset 'nope': unknown")
    rules = tmp_path / "rules.json"
    rules.write_text(json.dumps({"splits": {"val": [{"configuration": "R3", "count": 5}]}}))
    code, _o, err = _manifest("--sessions", str(sessions), "--rules", str(rules), "-o", out)
    assert code == EXIT_DATASET
    assert "val rule 1" in err and "needs 5 clips, found 2" in err
    rules.write_text("{")
    code, _o, err = _manifest("--sessions", str(sessions), "--rules", str(rules), "-o", out)
    assert code == EXIT_DATASET and str(rules) in err
    assert not Path(out).exists()


def test_manifest_refuses_a_foreign_file_and_a_link_outside(tmp_path: Path) -> None:
    root = tmp_path / "s"
    root.mkdir()
    fx.write_stub(root, "C_M1_T1_00")
    (root / "notes.mcap").write_text("not a session")
    out = str(tmp_path / "m.json")
    code, _o, err = _manifest("--sessions", str(root), "--preset", "paper", "-o", out)
    assert code == EXIT_DATASET and "notes.mcap: not an MCAP file" in err
    (root / "notes.mcap").unlink()
    os.symlink(fx.write_stub(tmp_path, "C_M1_T1_01"), root / "C_M1_T1_01.mcap")
    code, _o, err = _manifest("--sessions", str(root), "--preset", "paper", "-o", out)
    assert code == EXIT_DATASET and "outside the sessions root" in err


def test_manifest_warns_about_a_salvaged_session_and_strict_refuses(tmp_path: Path) -> None:
    root = tmp_path / "s"
    root.mkdir()
    path = fx.write_session(root, "Z1_M1_T1_00", seconds=1.0)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    rules = tmp_path / "rules.toml"
    rules.write_text('[[splits.train]]\nconfiguration = "Z1"\n')
    out = tmp_path / "m.json"
    code, _o, err = _manifest("--sessions", str(root), "--rules", str(rules), "-o", str(out))
    assert code == 0, err
    assert "warning:" in err and "Z1_M1_T1_00.mcap: damaged or truncated" in err
    code, _o, err = _manifest(
        "--sessions", str(root), "--rules", str(rules), "-o", str(out), "--force", "--strict"
    )
    assert code == EXIT_DATASET and "Z1_M1_T1_00.mcap" in err


def test_help_has_an_example() -> None:
    result = CliRunner().invoke(app, ["manifest", "--help"], env=WIDE)
    assert result.exit_code == 0
    assert "Example: acq manifest" in result.stdout
